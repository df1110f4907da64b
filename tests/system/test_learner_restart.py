"""The learner's process is killed (SIGKILL) mid-run: the supervisor gets it restarted from its
last checkpoint, its counters and weights version go on from there, and explorers keep pulling."""

import csv
import json
import os
import signal
import threading
import time

from macarons_launch.tasks import dispatch
from learner.checkpoint import load_checkpoint
from memory_store import MemoryStore
from memory_store.check import check_store

from system_config import compose_config

STEPS = 8


def _descendants(root: int) -> dict[int, str]:
    """Command lines of the processes below `root` (this test's own Ray, nobody else's)."""
    parents, commands = {}, {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                parents[int(name)] = int(open(f"/proc/{name}/stat").read().rsplit(")", 1)[1].split()[1])
                commands[int(name)] = open(f"/proc/{name}/cmdline").read().replace("\0", " ")
            except OSError:
                continue
    mine = {}
    for pid in commands:
        chain = pid
        while chain in parents and chain not in (0, 1, root):
            chain = parents[chain]
        if chain == root:
            mine[pid] = commands[pid]
    return mine


def _kill_learner_once_checkpointed(run_dir, min_updates: int, killed: dict, deadline_s: float = 120) -> None:
    """Waits for a checkpoint with >= min_updates updates, SIGKILLs this Ray's learner process,
    then reads the checkpoint the restarted learner must continue from."""
    path = run_dir / "checkpoints" / "latest.pt"
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        try:
            ready = path.is_file() and sum(load_checkpoint(path)["updates"].values()) >= min_updates
        except Exception:        # replaced while read: look again
            ready = False
        learners = [pid for pid, command in _descendants(os.getpid()).items()
                    if command.startswith("ray::LearnerActor")]
        if ready and len(learners) == 1:
            os.kill(learners[0], signal.SIGKILL)
            killed["at"] = time.time()
            killed["pid"] = learners[0]
            # Read at once: the restarted process needs seconds before it could write another.
            state = load_checkpoint(path)
            killed["updates"], killed["version"] = dict(state["updates"]), int(state["version"])
            return
        time.sleep(0.1)


def test_a_killed_learner_restarts_from_its_checkpoint(ray_session, tmp_path):
    cfg = compose_config("preset=tiny", "train.progress=false", "budget.trajectories=1", "budget.minutes=null",
                         "workers=2", f"explorer.steps={STEPS}", "replay=light", "train.log_coverage=false",
                         "learner.publish_every=2", "learner.checkpoint_every=4", f"run_dir={tmp_path}")
    killed: dict = {}
    killer = threading.Thread(target=_kill_learner_once_checkpointed, args=(tmp_path, 8, killed), daemon=True)
    killer.start()
    assert dispatch(cfg) == 0
    killer.join(timeout=5)
    assert "at" in killed, "the learner was never killed (the run ended before a second checkpoint)"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["restarts"]["learner"] == 1
    # The run still did exactly the replay it owed: one update per network per inserted step.
    inserts = summary["inserted_steps"]
    assert inserts == 2 * STEPS
    assert summary["learner"]["updates"] == {n: inserts for n in ("depth", "occupancy", "coverage")}
    # The restarted process went on from the checkpoint: its first update of each network is the
    # checkpoint's count + 1 (never 1 again), and its versions never go below the checkpoint's.
    rows = list(csv.DictReader(open(tmp_path / "metrics" / "learner.csv")))
    after = [r for r in rows if float(r["time"]) > killed["at"]]
    assert after, "no update after the restart"
    for network, count in killed["updates"].items():
        first = next(int(r["update"]) for r in after if r["network"] == network)
        assert count >= 1 and first == count + 1, (network, first, count)
    assert sum(killed["updates"].values()) >= 8
    assert min(int(r["version"]) for r in after) >= killed["version"] >= 1
    assert summary["learner"]["version"] > killed["version"]
    assert summary["learner"]["pid"] != killed["pid"]
    # Explorers went on pulling: each flew some step with weights newer than the checkpoint's.
    for explorer in (0, 1):
        versions = [v for t in summary["trajectories"] if t["explorer"] == explorer for v in t["weights_versions"]]
        assert max(versions) > killed["version"], (explorer, versions, killed)
    report = check_store(str(tmp_path / "memory.zarr"))
    assert report.ok, report
    stats = MemoryStore.open(tmp_path / "memory.zarr", read_only=True).stats()
    assert all(s.inserted_steps == STEPS for s in stats.values())
