"""A damaged memory in a run: task=replay refuses a memory whose commit table is truncated
before Ray starts, naming the file; the learner replays around damaged items, never on them,
and reports them in its summary (no Ray: the explorer and learner services run in this
process)."""

import csv
import json
import time
from dataclasses import replace
from pathlib import Path

from omegaconf import OmegaConf

from macarons_launch.tasks import EXIT_BAD_CONFIG, dispatch
from macarons_launch.config import plain_config
from macarons_launch.memory import open_memory
from macarons_launch.plan import plan_of

from system_config import LocalLink, compose_config


def plan_for(run_dir, *overrides, task="train"):
    cfg = compose_config("preset=tiny", f"run_dir={run_dir}", *overrides)
    return plan_of(plain_config(cfg), run_dir, False, task), plain_config(cfg)


def test_replay_of_a_memory_with_a_truncated_commit_table_stops_before_ray_naming_the_file(tmp_path, capsys):
    import ray

    from memory_store import MemoryWriter

    plan, _ = plan_for(tmp_path / "flown")
    MemoryWriter(open_memory(plan, "train"), 0).close()     # explorer 0's commit table, nothing flown
    table = Path(plan.memory_url) / "explorer_000" / "_commit" / "c" / "0" / "0"
    table.write_bytes(table.read_bytes()[:40])
    cfg = compose_config("preset=tiny", "task=replay", f"memory.url={plan.memory_url}",
                         f"run_dir={tmp_path / 'replay'}")
    assert dispatch(cfg) == EXIT_BAD_CONFIG
    err = capsys.readouterr().err
    assert str(table) in err and "checksum" in err and "Traceback" not in err
    assert not ray.is_initialized()


def test_the_learner_replays_around_a_damaged_step_and_reports_it(tmp_path):
    from learner.service import LearnerService
    from workers.service import ExplorerService

    # Perfect depth: no depth replay, so every update reads the step pack (the damaged chunk).
    plan, plain = plan_for(tmp_path, "track=perfect_depth", "explorer.steps=2")
    (tmp_path / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(plain)))
    open_memory(plan, "train")
    service = ExplorerService(plan.explorer, 0, LocalLink(plan.explorer.models))
    assert len(service.run(1)) == 1
    service.close()
    (Path(plan.memory_url) / "explorer_000" / "slot_00" / "_pack_step" / "c" / "1" / "0").unlink()  # step 1's row
    learner = LearnerService(replace(plan.learner, stop_when_caught_up=True))
    learner.start()
    deadline = time.monotonic() + 300
    while not learner.status()["caught_up"] and time.monotonic() < deadline:
        time.sleep(0.2)
    summary = learner.stop()
    assert summary["error"] is None
    assert summary["updates"] == {"depth": 0, "occupancy": 2, "coverage": 2}
    with open(tmp_path / "metrics" / "replay.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and {r["step"] for r in rows} == {"0"}       # every update trained on step 0 only
    refused = summary["memory_refused"]
    assert refused["items"] == 2 and refused["refusals"] >= 2           # step 1 as occupancy and as coverage item
    assert all("explorer 0 trajectory 0 step 1 " in line and "_pack_step" in line and "is missing" in line
               for line in refused["named"])


def _fly_one(folder, *overrides):
    """A memory of one perfect-depth trajectory (no depth replay: every update reads the step
    pack), flown in this process; returns its url."""
    from workers.service import ExplorerService

    plan, _ = plan_for(folder, "track=perfect_depth", *overrides)
    open_memory(plan, "train")
    service = ExplorerService(plan.explorer, 0, LocalLink(plan.explorer.models))
    assert len(service.run(1)) == 1
    service.close()
    return plan.memory_url


def _learner_in_process(plan, task):
    """The supervisor of a replay without Ray: the learner service until it has caught up."""
    from learner.service import LearnerService

    learner = LearnerService(plan.learner)
    learner.start()
    deadline = time.monotonic() + 300
    while not learner.status()["caught_up"] and time.monotonic() < deadline:
        time.sleep(0.2)
    return {"reason": "memory replayed", "seconds": 0.0, "task": task, "finished_trajectories": {},
            "learner": learner.stop(), "explorers": {}, "restarts": {"learner": 0, "explorers": {}},
            "trajectories": []}


def test_a_replay_that_refuses_most_of_the_memory_ends_non_zero_with_the_counts(tmp_path, capsys, monkeypatch):
    """The issue's probe: flipped bytes in the memory, and task=replay exited 0 with "run
    finished (memory replayed)" after almost none of its owed updates."""
    import macarons_launch.training as training
    from macarons_launch.tasks import EXIT_NOT_TRAINED

    url = _fly_one(tmp_path / "flown", "explorer.steps=2")
    for chunk in (Path(url) / "explorer_000" / "slot_00" / "_pack_step" / "c").rglob("*"):
        if chunk.is_file():                               # every step's row: 4 bytes flipped
            data = bytearray(chunk.read_bytes())
            data[len(data) // 2:len(data) // 2 + 4] = bytes(b ^ 0xFF for b in data[len(data) // 2:len(data) // 2 + 4])
            chunk.write_bytes(bytes(data))
    monkeypatch.setattr(training, "_supervised", _learner_in_process)
    line = ("preset=tiny", "track=perfect_depth", "task=replay", f"memory.url={url}", "memory.batch_timeout_s=1",
            "train.progress=false")
    assert dispatch(compose_config(*line, f"run_dir={tmp_path / 'replay'}")) == EXIT_NOT_TRAINED
    err = capsys.readouterr().err
    summary = json.loads((tmp_path / "replay" / "summary.json").read_text())
    refused = summary["memory_refused"]
    assert refused["exceeded"] and refused["limit"] == 0.1 and refused["accepted"] == 0
    assert refused["share"] == 1.0 and refused["refusals"] == summary["learner"]["memory_refused"]["refusals"] > 0
    # Both steps refused (as the items of the network the learner was stuck on), each named with why.
    assert {item.split(" step ")[1].split()[0] for item in refused["named"]} == {"0", "1"}
    assert refused["items"] == len(refused["named"])
    assert all("_pack_step" in item and "fails its crc32c checksum" in item for item in refused["named"])
    message = err.strip().splitlines()[-1]
    assert message.startswith(f"not trained as owed: the learner refused {refused['refusals']} of "
                              f"{refused['refusals']} item reads as damaged (100.0 %")
    assert "memory_store.check" in message and "Traceback" not in err
    # The same replay allowed to refuse everything ends 0, the counts still in its summary.
    assert dispatch(compose_config(*line, "learner.max_refused_share=1", f"run_dir={tmp_path / 'allowed'}")) == 0
    allowed = json.loads((tmp_path / "allowed" / "summary.json").read_text())["memory_refused"]
    assert allowed["share"] == 1.0 and not allowed["exceeded"] and allowed["message"] is None


def test_damaged_array_metadata_is_refused_before_ray_on_replay_and_resume(tmp_path, capsys):
    """`truncate -s 50 <memory>/explorer_000/slot_00/rgb/zarr.json`: the explorer committed new
    steps into the memory and the learner failed with a traceback 30 s after Ray started."""
    import ray

    run = tmp_path / "run"
    url = _fly_one(run, "explorer.steps=2")
    _, plain = plan_for(run, "track=perfect_depth", "explorer.steps=2")
    (run / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(plain)))
    damaged = Path(url) / "explorer_000" / "slot_00" / "rgb" / "zarr.json"
    damaged.write_bytes(damaged.read_bytes()[:50])
    tables = (Path(url) / "explorer_000" / "_commit" / "c" / "0" / "0").read_bytes()
    # fresh_on_resume: this folder has no learner checkpoint, which a resume refuses first.
    for line in ([f"resume={run}", "budget.trajectories=2", "learner.fresh_on_resume=true"],
                 ["preset=tiny", "track=perfect_depth", "task=replay", f"memory.url={url}",
                  f"run_dir={tmp_path / 'replay'}"]):
        assert dispatch(compose_config(*line), overrides=line) == EXIT_BAD_CONFIG
        err = capsys.readouterr().err
        assert f"the memory {url} is damaged" in err and str(damaged) in err, err
        assert "memory_store.check" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
        assert not ray.is_initialized()
    assert (Path(url) / "explorer_000" / "_commit" / "c" / "0" / "0").read_bytes() == tables   # nothing committed
    assert not (tmp_path / "replay").exists()
