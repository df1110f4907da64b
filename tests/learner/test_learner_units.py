"""Rate limiter, warm-up, augmentation consistency, atomic checkpoint round trip, config errors."""


import numpy as np
import pytest
import torch

from macarons_config.errors import ConfigError
from learner.augmentation import (colour_jitter, flip_images, jitter_factors, mirror_history_bins,
                                  mirror_points, mirror_world_T_cam)
from learner.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from learner.config import AugmentationConfig, BudgetConfig, LearnerConfig, ReplayConfig
from learner.rate_limiter import SamplesPerInsert
from learner.schedule import make_optimiser, warmup_factor
from models.camera_history import direction_bins
from scenes.camera import intrinsics, project, world_T_cam_from_pose


def test_rate_limiter_targets_and_waits():
    limiter = SamplesPerInsert({"depth": 5, "occupancy": 1, "coverage": 1}, tolerance=2)
    updates = {"depth": 0, "occupancy": 0, "coverage": 0}
    assert limiter.next_network(updates, 0) is None          # no data: learner waits
    assert limiter.explorers_may_insert(updates, 2)            # lag 2 <= tolerance
    assert not limiter.explorers_may_insert(updates, 3)        # lag 3 > tolerance: explorers wait
    # Drive the learner as the limiter says; it does exactly ratio * inserts updates.
    for inserts in range(1, 20):
        while (name := limiter.next_network(updates, inserts)) is not None:
            updates[name] += 1
        assert updates == {"depth": 5 * inserts, "occupancy": inserts, "coverage": inserts}
        assert limiter.lag(updates, inserts) == 0


def test_rate_limiter_interleaves_by_relative_lag():
    limiter = SamplesPerInsert({"depth": 5, "occupancy": 1, "coverage": 0}, tolerance=1)
    updates = {"depth": 0, "occupancy": 0, "coverage": 0}
    order = []
    while (name := limiter.next_network(updates, 1)) is not None:
        updates[name] += 1
        order.append(name)
    assert order.count("depth") == 5 and order.count("occupancy") == 1 and "coverage" not in order
    assert order.index("occupancy") < 4   # not starved behind all the depth updates


def test_frozen_replay_never_waits_nor_updates():
    limiter = SamplesPerInsert({"depth": 0, "occupancy": 0, "coverage": 0}, tolerance=1)
    assert limiter.frozen
    assert limiter.next_network({"depth": 0, "occupancy": 0, "coverage": 0}, 1000) is None
    assert limiter.explorers_may_insert({"depth": 0, "occupancy": 0, "coverage": 0}, 1000)


def test_warmup_is_linear_then_flat():
    assert [warmup_factor(u, 4) for u in range(6)] == [0.25, 0.5, 0.75, 1.0, 1.0, 1.0]
    assert warmup_factor(0, 0) == 1.0
    module = torch.nn.Linear(2, 1)
    optimiser, scheduler = make_optimiser(module, lr=1e-3, weight_decay=0.0, warmup_steps=10)
    seen = []
    for _ in range(12):
        seen.append(optimiser.param_groups[0]["lr"])
        module(torch.ones(1, 2)).sum().backward()
        optimiser.step()
        scheduler.step()
    assert seen[0] == pytest.approx(1e-4) and seen[4] == pytest.approx(5e-4)
    assert seen[9] == pytest.approx(1e-3) and seen[11] == pytest.approx(1e-3)


def test_mirror_is_consistent_with_flipped_images():
    height, width = 36, 64
    K = intrinsics(height, width, 60.0)
    rng = np.random.default_rng(0)
    world_T_cam = world_T_cam_from_pose([0.3, -0.2, 0.1], 20.0, 35.0, "z")
    points = world_T_cam[:3, :3] @ np.array([0.1, 0.05, 1.0]) + world_T_cam[:3, 3]
    points = points + rng.normal(scale=0.05, size=(50, 3))
    uv, z = project(points, world_T_cam, K)[:2]
    mirrored = mirror_world_T_cam(world_T_cam)
    assert np.linalg.det(mirrored[:3, :3]) == pytest.approx(1.0)
    uv_m, z_m = project(mirror_points(points), mirrored, K)[:2]
    np.testing.assert_allclose(uv_m[:, 0], width - uv[:, 0], atol=1e-9)
    np.testing.assert_allclose(uv_m[:, 1], uv[:, 1], atol=1e-9)
    np.testing.assert_allclose(z_m, z, atol=1e-12)
    image = rng.integers(0, 255, size=(height, width, 3), dtype=np.uint8)
    assert np.array_equal(flip_images(image)[:, 0], image[:, -1])
    depth = rng.random((2, height, width))
    assert np.array_equal(flip_images(depth)[:, :, 0], depth[:, :, -1])


def test_mirrored_history_bins_match_mirrored_directions():
    rng = np.random.default_rng(1)
    directions = rng.normal(size=(4000, 3))
    bins = direction_bins(torch.from_numpy(directions)).numpy()
    mirrored = direction_bins(torch.from_numpy(mirror_points(directions))).numpy()
    perm = mirror_history_bins(7, 14)
    inverse = np.argsort(perm)
    assert np.mean(inverse[bins] == mirrored) > 0.999   # all but directions on a sector edge
    assert sorted(perm) == list(range(98))
    with pytest.raises(ValueError, match="even"):
        mirror_history_bins(7, 13)


def test_colour_jitter_is_shared_by_an_items_frames():
    config = AugmentationConfig()
    generator = torch.Generator().manual_seed(3)
    frame = torch.rand(3, 8, 8)
    window = torch.stack([frame, frame, frame])
    out = colour_jitter(window, jitter_factors(config, generator))
    assert torch.equal(out[0], out[1]) and torch.equal(out[1], out[2])
    assert not torch.allclose(out[0], frame)
    assert out.min() >= 0 and out.max() <= 1
    identity = colour_jitter(window, torch.tensor([1.0, 1.0, 1.0, 0.0]))
    torch.testing.assert_close(identity, window, atol=1e-6, rtol=0)
    hue_only = colour_jitter(window * 0.5 + 0.25, torch.tensor([1.0, 1.0, 1.0, 0.1]))

    def grey(x):
        return (x * torch.tensor([0.299, 0.587, 0.114]).view(3, 1, 1)).sum(-3)

    torch.testing.assert_close(grey(hue_only), grey(window * 0.5 + 0.25), atol=1e-5, rtol=0)


def test_checkpoint_round_trip_and_atomicity(tmp_path):
    state = {"models": {"w": torch.arange(6.0)}, "version": 3}
    path = save_checkpoint(state, tmp_path / "ck" / "latest.pt")
    loaded = load_checkpoint(path)
    assert loaded["version"] == 3 and torch.equal(loaded["models"]["w"], torch.arange(6.0))
    assert [p.name for p in path.parent.iterdir()] == ["latest.pt"]     # no temporary left
    save_checkpoint({"models": {"w": torch.zeros(2)}, "version": 4}, path)
    assert load_checkpoint(path)["version"] == 4
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="bad.pt"):
        load_checkpoint(tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="replay.depth"):
        ReplayConfig.from_dict({"depth": -1})
    with pytest.raises(ConfigError, match="replay.speed"):
        ReplayConfig.from_dict({"speed": 1})
    with pytest.raises(ConfigError, match="learner.lr.depth"):
        LearnerConfig.from_dict({"lr": {"depth": 0}})
    with pytest.raises(ConfigError, match="learner.augmentation.hue"):
        LearnerConfig.from_dict({"augmentation": {"hue": 0.9}})
    with pytest.raises(ConfigError, match="budget.trajectories"):
        BudgetConfig.from_dict({"trajectories": 0})
    assert BudgetConfig.from_dict(None).unbounded
    assert ReplayConfig.from_dict({"depth": 0, "occupancy": 0, "coverage": 0}).frozen
    assert LearnerConfig.from_dict({}, {"depth": 5}).replay.depth == 5
