"""The training track: `rgb` by default; the `perfect_depth` ablation flies the renderer's depth,
leaves the depth network untrained and is named in every output (no Ray: the explorer and
learner services run in this process)."""

import time
from dataclasses import replace

import pytest
import torch
from omegaconf import OmegaConf

from macarons_config.errors import ConfigError
from macarons_launch.tasks import EXIT_BAD_CONFIG, dispatch
from macarons_launch.config import plain_config
from macarons_launch.recorder import RUN_STATE, write_run_state
from macarons_launch.memory import memory_depths, open_memory
from macarons_launch.plan import plan_of
from macarons_launch.display import track_line

from system_config import LocalLink, compose_config


def plan_for(tmp_path, *overrides, task="train"):
    cfg = compose_config("preset=tiny", f"run_dir={tmp_path}", *overrides)
    return plan_of(plain_config(cfg), tmp_path, False, task), plain_config(cfg)


def test_default_is_rgb_only(tmp_path):
    plan, plain = plan_for(tmp_path)
    assert plain["track"] == "rgb" and plan.track == "rgb"
    assert plan.explorer.explorer.depth == "network"
    assert plan.learner.config.track == "rgb" and plan.learner.config.replay.depth == 5
    assert track_line(plan, plain).startswith("track rgb:")


def test_perfect_depth_flies_ground_truth_and_skips_depth_replay(tmp_path):
    plan, plain = plan_for(tmp_path, "track=perfect_depth", "replay.occupancy=2")
    assert plan.track == "perfect_depth" and plan.explorer.explorer.depth == "ground_truth"
    replay = plan.learner.config.replay
    assert (replay.depth, replay.occupancy, replay.coverage) == (0, 2, 1)
    line = track_line(plan, plain)
    assert "perfect_depth" in line and "replay.depth 5 -> 0" in line and "renderer's depth" in line


def test_an_unknown_track_is_refused_before_ray(tmp_path, capsys):
    import ray

    assert dispatch(compose_config("preset=tiny", f"run_dir={tmp_path}", "track=lidar")) == EXIT_BAD_CONFIG
    assert "'track'" in capsys.readouterr().err and not ray.is_initialized()


def test_summary_config_and_console_name_the_track(tmp_path, capsys):
    # A run whose budget is spent finishes before Ray starts, with its summary.
    write_run_state(tmp_path, {0: 1})
    cfg = compose_config("preset=tiny", f"run_dir={tmp_path}", "track=perfect_depth", "budget.trajectories=1",
                         "train.progress=false")
    assert dispatch(cfg) == 0
    out = capsys.readouterr().out
    assert "track perfect_depth (ablation" in out and "track perfect_depth\n" in out
    # A run whose budget is spent writes nothing (issue 26, finding 7): its summary is printed only.
    assert not (tmp_path / "summary.json").exists() and not (tmp_path / "config.yaml").exists()
    assert (tmp_path / RUN_STATE).exists()


def test_a_checkpoint_of_another_track_is_refused_before_ray(tmp_path, capsys):
    import ray

    from learner.checkpoint import save_checkpoint

    save_checkpoint({"models": {}, "track": "rgb"}, tmp_path / "checkpoints" / "latest.pt")
    cfg = compose_config("preset=tiny", f"run_dir={tmp_path}", "track=perfect_depth")
    assert dispatch(cfg) == EXIT_BAD_CONFIG
    err = capsys.readouterr().err
    assert "'track'" in err and "latest.pt" in err and "'rgb'" in err
    assert not ray.is_initialized()


def test_perfect_depth_run_end_to_end_without_ray(tmp_path):
    from learner.export_weights import export
    from learner.service import LearnerService
    from workers.service import ExplorerService

    plan, plain = plan_for(tmp_path, "track=perfect_depth", "explorer.steps=2")
    (tmp_path / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(plain)))
    store = open_memory(plan, "train")
    service = ExplorerService(plan.explorer, 0, LocalLink(plan.explorer.models))
    assert service.explorer.depth_mode == "ground_truth"
    assert len(service.run(1)) == 1
    service.close()
    assert memory_depths(store) == {"ground_truth"}
    # The learner replays the two steps: occupancy and coverage once each, depth never.
    learner = LearnerService(replace(plan.learner, stop_when_caught_up=True))
    depth_before = {k: v.clone() for k, v in learner.learner.networks.depth.state_dict().items()}
    learner.start()
    deadline = time.monotonic() + 300
    while not learner.status()["caught_up"] and time.monotonic() < deadline:
        time.sleep(0.2)
    summary = learner.stop()
    assert summary["updates"] == {"depth": 0, "occupancy": 2, "coverage": 2}
    for key, tensor in learner.learner.networks.depth.state_dict().items():
        assert torch.equal(tensor, depth_before[key])
    checkpoint = tmp_path / "checkpoints" / "latest.pt"
    assert torch.load(checkpoint, weights_only=True)["track"] == "perfect_depth"
    exported = export(checkpoint, tmp_path / "w.pt")
    assert exported["metadata"]["track"] == "perfect_depth"
    assert exported["metadata"]["trained"]["updates"]["depth"] == 0
    # The memory is of the perfect-depth track: an RGB run refuses to replay or extend it.
    rgb, _ = plan_for(tmp_path, f"memory.url={plan.memory_url}", "explorer.steps=2")
    with pytest.raises(ConfigError, match="perfect_depth") as error:
        open_memory(rgb, "train")
    assert error.value.key == "track"
    with pytest.raises(ConfigError) as error:
        open_memory(plan_for(tmp_path, f"memory.url={plan.memory_url}", task="replay")[0], "replay")
    assert error.value.key == "track"
    assert open_memory(plan, "train") is not None          # its own track opens it
