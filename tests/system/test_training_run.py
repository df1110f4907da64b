"""End-to-end runs of launch.py's train task on the tiny preset with a real local Ray: a smoke
run with 2 explorers, its resume, a sweep, and an explorer killed mid-run."""

import csv
import json
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from macarons_launch.tasks import dispatch
from memory_store import MemoryStore
from memory_store.check import check_store

from system_config import ROOT, compose_config, run_command

TINY_NO_BUDGET = ("preset=tiny", "train.progress=false", "budget.minutes=null")
TINY = (*TINY_NO_BUDGET, "budget.trajectories=1")
STEPS = 5


@pytest.fixture(scope="module")
def smoke_run(ray_session, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("smoke")
    assert run_command(*TINY, "workers=2", f"explorer.steps={STEPS}", "replay=light",
                       "learner.publish_every=2", "learner.checkpoint_every=4", f"run_dir={run_dir}") == 0
    return run_dir, json.loads((run_dir / "summary.json").read_text())


def test_both_explorers_commit_and_the_learner_replays_per_insert(smoke_run):
    run_dir, summary = smoke_run
    store = MemoryStore.open(run_dir / "memory.zarr", read_only=True)
    stats = store.stats()
    assert sorted(stats) == [0, 1]
    assert all(s.inserted_steps == STEPS for s in stats.values())
    inserts = summary["inserted_steps"]
    assert inserts == 2 * STEPS
    # replay=light: one update of each network per inserted step; drained at the end.
    assert summary["learner"]["updates"] == {"depth": inserts, "occupancy": inserts, "coverage": inserts}
    rows = list(csv.DictReader(open(run_dir / "metrics" / "learner.csv")))
    assert len(rows) == 3 * inserts
    # While running, the learner never got ahead of the data: update u of a network came
    # after at least u inserts.
    assert all(int(r["update"]) <= int(r["inserts"]) for r in rows)
    assert check_store(str(run_dir / "memory.zarr")).ok


def test_weights_versions_advance_and_reach_every_explorer(smoke_run):
    run_dir, summary = smoke_run
    assert summary["learner"]["version"] == (3 * summary["inserted_steps"]) // 2     # publish_every=2
    for explorer in (0, 1):
        versions = set()
        for t in summary["trajectories"]:
            if t["explorer"] == explorer:
                versions |= set(t["weights_versions"])
        assert len(versions) >= 2, (explorer, versions)
    store = MemoryStore.open(run_dir / "memory.zarr", read_only=True)
    from macarons_contracts.step_record import read_step
    for explorer in (0, 1):
        recorded = [read_step(store, explorer, 0, s).weights_version for s in range(STEPS)]
        assert recorded == sorted(recorded) and recorded[-1] > 0


def test_checkpoint_reloads_to_identical_weights(smoke_run):
    from learner.checkpoint import load_checkpoint
    from learner.config import LearnerConfig
    from learner.learner import Learner
    from learner.replay import replay_settings
    from models.config import ModelsConfig
    from scenes.config import CameraConfig
    from workers.config import ExplorerConfig
    from models.networks import Networks
    from omegaconf import OmegaConf

    run_dir, summary = smoke_run
    path = run_dir / "checkpoints" / "latest.pt"
    state = load_checkpoint(path)
    assert state["version"] == summary["learner"]["version"]
    assert state["updates"] == summary["learner"]["updates"]
    plain = OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml"))
    models = ModelsConfig.from_cfg(plain)
    settings = replay_settings(ExplorerConfig.from_cfg(plain), models, CameraConfig.from_dict(plain["camera"]), None)
    learner = Learner(LearnerConfig.from_cfg(plain), settings, None, seed=99)
    learner.restore(path)
    evaluated = Networks.load(path, models)          # what task=evaluate would load
    for name in ("depth", "occupancy", "coverage"):
        for mine, theirs in ((learner.weights()[name], state["models"][name]),
                             (getattr(evaluated, name).state_dict(), state["models"][name])):
            assert mine.keys() == theirs.keys() and all(torch.equal(mine[k], theirs[k]) for k in mine)
    fresh = Networks.fresh(models, 0).occupancy.state_dict()
    assert any(not torch.equal(fresh[k], state["models"]["occupancy"][k]) for k in fresh)


def test_training_trajectories_log_a_ground_truth_coverage_curve(smoke_run):
    run_dir, summary = smoke_run
    files = sorted((run_dir / "metrics" / "coverage").glob("*.json"))
    assert len(files) == 2
    for f in files:
        curve = np.array(json.loads(f.read_text())["coverage"])
        assert curve.shape == (STEPS + 1,)
        assert np.all(np.diff(curve) >= 0) and 0 < curve[-1] <= 1
        assert json.loads(f.read_text())["auc"] == pytest.approx(curve.mean())


def test_training_trajectories_log_their_learning_diagnostics(smoke_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from evaluation.learning_diagnostics import DIAGNOSTIC_KEYS

    run_dir, summary = smoke_run
    rows = list(csv.DictReader(open(run_dir / "metrics" / "trajectories.csv")))
    assert len(rows) == 2 and all(key in rows[0] for key in DIAGNOSTIC_KEYS)
    for row in rows:
        assert float(row["depth_abs_rel"]) >= 0 and 0 <= float(row["depth_delta1"]) <= 1
        assert 0 <= float(row["occupancy_accuracy"]) <= 1
        line = next(t for t in summary["trajectories"] if t["explorer"] == int(row["explorer"]))
        assert line["depth_abs_rel"] == pytest.approx(float(row["depth_abs_rel"]))
    for f in sorted((run_dir / "metrics" / "coverage").glob("*.json")):
        logged = json.loads(f.read_text())
        diagnostics = logged["diagnostics"]
        assert [d["step"] for d in diagnostics["decisions"]] == [0, 4]      # tiny: every 4 steps and the last
        # Every frame the explorer perceived with geometry in range is scored: the start frame and
        # 2 frames per step (tiny), rendered again here; a training start is drawn anywhere in the
        # grid, so a frame may see no geometry within the sensor range.
        assert diagnostics["depth_frames"] == _frames_with_geometry(run_dir, logged)
    means = summary["diagnostics"]
    assert set(means) == set(DIAGNOSTIC_KEYS)
    assert means["depth_abs_rel"] == pytest.approx(np.mean([float(r["depth_abs_rel"]) for r in rows]))
    board = EventAccumulator(str(run_dir / "tensorboard" / "explorers"))
    board.Reload()
    tags = set(board.Tags()["scalars"])
    assert {f"{key}/explorer{i}" for key in ("depth_abs_rel", "occupancy_accuracy") for i in (0, 1)} <= tags


def _frames_with_geometry(run_dir, logged) -> int:
    """Frames of a logged training trajectory whose render hits geometry within the sensor range."""
    import yaml

    from scenes.config import ScenesConfig
    from scenes.scene import build_scene, scene_mesh_for

    plain = yaml.safe_load((run_dir / "config.yaml").read_text())
    scenes = ScenesConfig.from_cfg(plain)
    config = scenes.scenes[logged["scene_index"]]
    scene = build_scene(scene_mesh_for(config), config, scenes.camera, config.name)
    poses = logged["pose_indices"]
    frames = [scene.render_pose(poses[0])]
    for a, b in zip(poses[:-1], poses[1:]):
        frames += [scene.render(pose) for pose in scene.fly(a, b, plain["explorer"]["frames_per_step"])]
    assert len(frames) == 1 + STEPS * plain["explorer"]["frames_per_step"]
    reach = plain["explorer"]["sensor_range"] * scene.box.diagonal
    return sum(bool((frame.mask & (frame.depth > 0) & (frame.depth <= reach)).any()) for frame in frames)


def test_the_display_shows_the_memory_size_and_rereads_it_only_when_due(smoke_run, monkeypatch):
    from macarons_launch.display import MemorySize, learner_caption

    run_dir, summary = smoke_run
    store = MemoryStore.open(run_dir / "memory.zarr", read_only=True)
    stats = store.stats().values()
    size = MemorySize(str(run_dir / "memory.zarr"), counts_every_s=2.0, bytes_every_s=30.0)
    walks = []
    original = MemoryStore.stored_bytes
    monkeypatch.setattr(MemoryStore, "stored_bytes",
                        lambda self, prefix="": walks.append(prefix) or original(self, prefix))
    value = size.get(now=100.0)
    assert value == {"committed_steps": sum(s.committed_steps for s in stats),
                     "trajectories": sum(s.trajectories for s in stats),
                     "inserted_steps": summary["inserted_steps"], "bytes": original(store)}
    assert value["committed_steps"] == 2 * STEPS and value["trajectories"] == 2 and value["bytes"] > 0
    for now in (100.5, 110.0, 129.9):
        assert size.get(now=now) == value
    assert walks == [""]                   # one walk of the store in 30 s of refreshes
    size.get(now=130.0)
    assert len(walks) == 2
    assert summary["memory"] == value      # the summary's, taken at the end of the run
    caption = learner_caption(summary["learner"], value)
    mib = f"{value['bytes'] / 2**20:.1f} MiB"
    assert f"{2 * STEPS} steps in 2 kept trajectories" in caption and mib in caption
    assert "samples/insert {'depth': '1.00', 'occupancy': '1.00', 'coverage': '1.00'}" in caption


def test_resume_continues_counters_and_memory(smoke_run):
    run_dir, before = smoke_run
    # The budget counts the run's trajectories: 2 per explorer, 1 already flown, so 1 more each.
    assert run_command(*TINY_NO_BUDGET, "budget.trajectories=2", f"resume={run_dir}", "workers=2") == 0
    after = json.loads((run_dir / "summary.json").read_text())
    assert after["finished_trajectories"] == {"0": 2, "1": 2}
    assert after["inserted_steps_before"] == before["inserted_steps"]
    assert after["inserted_steps"] == 2 * before["inserted_steps"]
    assert after["learner"]["updates"] == {n: after["inserted_steps"] for n in ("depth", "occupancy", "coverage")}
    assert after["learner"]["version"] > before["learner"]["version"]
    assert sorted((t["explorer"], t["trajectory"]) for t in after["trajectories"]) == [(0, 1), (1, 1)]
    rows = list(csv.DictReader(open(run_dir / "metrics" / "learner.csv")))
    depth = [int(r["update"]) for r in rows if r["network"] == "depth"]
    assert depth == list(range(1, after["inserted_steps"] + 1))
    assert check_store(str(run_dir / "memory.zarr")).ok


def test_resuming_a_finished_run_stops_at_once_with_its_summary(smoke_run, capsys):
    from macarons_launch.training import train_task

    run_dir, _ = smoke_run
    kept = {name: (run_dir / name).read_bytes() for name in ("summary.json", "config.yaml", "run_state.json")}
    before = json.loads(kept["summary.json"])
    state = json.loads((run_dir / "run_state.json").read_text())
    assert state["finished_trajectories"] == {"0": 2, "1": 2}
    began = time.monotonic()
    line = (*TINY_NO_BUDGET, "budget.trajectories=2", f"resume={run_dir}", "workers=2")
    after = train_task(compose_config(*line), list(line))
    assert time.monotonic() - began < 20            # no explorer, no learner was started
    # Nothing written: the run's summary and config stay the last session's (issue 26, item 7).
    assert {name: (run_dir / name).read_bytes() for name in kept} == kept
    assert after["reason"] == "budget already reached"
    assert after["inserted_steps"] == after["inserted_steps_before"] == before["inserted_steps"]
    assert after["learner"]["updates"] == before["learner"]["updates"]
    assert after["learner"]["version"] == before["learner"]["version"]
    assert len(after["trajectories"]) == 4              # the run's, from metrics/trajectories.csv
    assert after["objective"] == pytest.approx(np.mean([t["auc"] for t in after["trajectories"]][-2:]))
    assert "budget already reached" in capsys.readouterr().out
    rows = list(csv.DictReader(open(run_dir / "metrics" / "learner.csv")))
    assert len(rows) == 3 * before["inserted_steps"]


def test_a_killed_explorer_is_restarted_and_the_store_checks_clean(ray_session, tmp_path):
    cfg = compose_config(*TINY, "workers=2", "explorer.steps=4", "replay=frozen", "train.log_coverage=false",
                         "fault={explorer: 1, after_steps: 2}", f"run_dir={tmp_path}")
    assert dispatch(cfg) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["restarts"]["explorers"] == {"0": 0, "1": 1}
    assert (tmp_path / ".fault_explorer_1").exists()
    report = check_store(str(tmp_path / "memory.zarr"))
    assert report.ok, report
    store = MemoryStore.open(tmp_path / "memory.zarr", read_only=True)
    table = store.read_commit_table(1)
    from memory_store import layout
    slots = {int(row[layout.TRAJECTORY]): row for row in table[:-1] if row[layout.TRAJECTORY] >= 0}
    assert 1 <= slots[0][layout.COMMITTED] <= 2 and not slots[0][layout.COMPLETE]   # cut, readable
    assert slots[1][layout.COMMITTED] == 4 and slots[1][layout.COMPLETE]            # the next one, whole
    assert sorted((t["explorer"], t["trajectory"]) for t in summary["trajectories"]) == [(0, 0), (1, 1)]


def test_a_two_job_sweep_runs_both(tmp_path):
    run = subprocess.run([sys.executable, "launch.py", "-m", "preset=tiny", "workers=1", "explorer.steps=2",
                          "train.progress=false", "train.log_coverage=false", "budget.trajectories=1",
                          "replay.depth=0,1", "replay.occupancy=0", "replay.coverage=0", "ray.num_cpus=2",
                          f"hydra.sweep.dir={tmp_path}"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    # Actor specs go by value: Ray has no reference argument to warn about (ray-project/ray#53727).
    assert "constructor arguments in the object store" not in run.stdout + run.stderr
    # stdout is not a terminal: the heartbeat says where the run is before any trajectory ends.
    assert "[0:00 elapsed, ETA " in run.stdout and "step 0/2" in run.stdout and "weights version" in run.stdout
    # Ray's own lines go to each job's logs/ray.log, not to the console.
    assert "Started a local Ray instance" not in run.stdout + run.stderr
    # Job folders say their overrides; the sweep's table has a row per job.
    jobs = {job: next(tmp_path.glob(f"{job}_*")) for job in (0, 1)}
    assert "replay.depth=0" in jobs[0].name and "replay.depth=1" in jobs[1].name
    for job in (0, 1):
        assert "INFO ray" in (jobs[job] / "logs" / "ray.log").read_text()
    summaries = {json.loads((jobs[job] / "summary.json").read_text())["learner"]["updates"]["depth"]
                 for job in (0, 1)}
    assert summaries == {0, 2}
    with open(tmp_path / "results.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [row["job"] for row in rows] == [jobs[0].name, jobs[1].name]
    assert "replay.depth=1" in rows[1]["overrides"] and rows[1]["reason"] == "budget"
    assert (tmp_path / "results.md").read_text().count("\n| ") == 4       # header, rule, 2 jobs


def test_replay_task_trains_the_learner_alone_on_an_existing_memory(smoke_run, tmp_path):
    run_dir, _ = smoke_run
    inserted = sum(s.inserted_steps for s in MemoryStore.open(run_dir / "memory.zarr", read_only=True).stats().values())
    cfg = compose_config("preset=tiny", "task=replay", "train.progress=false", "replay.depth=2",
                         f"memory.url={run_dir / 'memory.zarr'}", f"run_dir={tmp_path}")
    assert dispatch(cfg) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["reason"] == "memory replayed" and summary["trajectories"] == []
    assert summary["learner"]["updates"] == {"depth": 2 * inserted, "occupancy": inserted, "coverage": inserted}
    assert (tmp_path / "checkpoints" / "latest.pt").is_file()
    assert summary["inserted_steps"] == inserted        # nothing was written to the memory
