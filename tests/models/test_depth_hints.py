import numpy as np
import pytest
import torch

from macarons_config.errors import ConfigError
from models.config import DepthNetConfig
from models.cost_volume import depth_to_position, photometric_cost, plane_depths, position_to_depth
from models.depth_hints import plane_sweep_hint
from models.depth_loss import depth_loss
from models.depth_net import DepthPrediction
from models.geometry import intrinsics
from models_synthetic import TexturedPlanes, look_pose


def test_plane_spacings_and_positions_round_trip():
    for spacing in ("linear", "inverse", "log"):
        depths = plane_depths(0.02, 2.0, 9, spacing=spacing)
        assert abs(depths[0] - 0.02) < 1e-6 and abs(depths[-1] - 2.0) < 1e-5
        assert (depths[1:] > depths[:-1]).all()
        position = torch.linspace(0, 1, 7)
        torch.testing.assert_close(depth_to_position(position_to_depth(position, 0.02, 2.0, spacing),
                                                     0.02, 2.0, spacing), position, atol=1e-5, rtol=0)
    ratios = plane_depths(0.02, 2.0, 9, spacing="log")
    torch.testing.assert_close(ratios[1:] / ratios[:-1], torch.full((8,), 100 ** (1 / 8)))
    torch.testing.assert_close(plane_depths(0.5, 3.0, 6), torch.linspace(0.5, 3.0, 6))


def fronto_parallel_views(depth=2.5, height=36, width=64):
    """A textured wall facing the camera at z = depth; the sources are moved sideways."""
    scene = TexturedPlanes([[1, 0, 0]], [depth], seed=3, scale=4.0)
    poses = [look_pose([0, 0, 0], 0, 0), look_pose([0, 0.12, 0], 0, 0), look_pose([0, -0.1, 0.05], 0, 0)]
    frames = [scene.render(p, height, width) for p in poses]
    rgb = torch.stack([f[0] for f in frames])
    return rgb, torch.stack([f[1] for f in frames]), torch.tensor(np.stack(poses), dtype=torch.float32)


def test_the_sweep_finds_a_wall_at_its_depth():
    rgb, depth, poses = fronto_parallel_views()
    truth = float(depth[0][depth[0] > 0].median())
    K = intrinsics(36, 64, batch_shape=(1,))
    planes = plane_depths(0.5, 8.0, 40, spacing="log")
    hint, error = plane_sweep_hint(rgb[:1], rgb[None, 1:], poses[:1], poses[None, 1:], K, planes)
    step = float(planes[1] / planes[0])
    inner = hint[0, 0, 6:-6, 12:-12]
    # Within one plane of the truth on (almost) every pixel away from the borders.
    assert ((inner / truth).log().abs() <= np.log(step) + 1e-6).float().mean() > 0.95
    assert error.shape == (1, 36, 64) and torch.isfinite(error).all()
    cost, seen = photometric_cost(rgb[:1], rgb[None, 1:], poses[:1], poses[None, 1:], K, (36, 64), planes, (9, 16))
    winner = planes[cost[0].masked_fill(~seen[0], 1e9).argmin(dim=0)]
    assert ((winner[2:-2, 3:-3] / truth).log().abs() <= np.log(step) * 2 + 1e-6).float().mean() > 0.9


def test_hints_pull_a_wrong_depth_only_where_they_reproject_better():
    rgb, depth, poses = fronto_parallel_views()
    K = intrinsics(36, 64, batch_shape=(1,))
    truth = depth[:1, None]
    wrong = truth * 1.6
    position = depth_to_position(wrong, 0.5, 8.0, "log")
    prediction = DepthPrediction(disparities=(position,) * 4, depth=wrong, cost=torch.zeros(1))
    args = (prediction, rgb[:1], rgb[None, 1:], poses[:1], poses[None, 1:], K, 0.5, 8.0)
    plain = depth_loss(*args, spacing="log", smoothness_weight=0.0)
    good_hint = depth_loss(*args, spacing="log", smoothness_weight=0.0,
                           hint=(truth, torch.zeros(1, 36, 64)))
    # A hint that reprojects worse than the prediction everywhere is never followed.
    bad_hint = depth_loss(*args, spacing="log", smoothness_weight=0.0,
                          hint=(truth * 3, torch.full((1, 36, 64), 10.0)))
    assert good_hint.hinted == 1.0 and bad_hint.hinted == 0.0
    torch.testing.assert_close(bad_hint.total, plain.total)
    expected = plain.photometric.mean() + float(np.log(1.6))
    torch.testing.assert_close(good_hint.total, expected, atol=2e-3, rtol=0)


def test_automask_leaves_out_pixels_that_no_warp_explains_better_than_none():
    rgb, depth, poses = fronto_parallel_views()
    K = intrinsics(36, 64, batch_shape=(1,))
    truth = depth[:1, None]
    prediction = DepthPrediction(disparities=(depth_to_position(truth, 0.5, 8.0, "log"),) * 4, depth=truth,
                                 cost=torch.zeros(1))
    # Sources identical to the target (a camera that did not move): nothing to learn anywhere.
    still = depth_loss(prediction, rgb[:1], rgb[None, :1].expand(1, 2, 3, 36, 64), poses[:1],
                       poses[None, 1:], K, 0.5, 8.0, spacing="log", automask=True)
    assert still.kept == 0.0 and float(still.photometric.abs().max()) == 0.0
    moved = depth_loss(prediction, rgb[:1], rgb[None, 1:], poses[:1], poses[None, 1:], K, 0.5, 8.0,
                       spacing="log", automask=True)
    assert moved.kept > 0.8


def test_depth_recipe_keys_are_checked():
    with pytest.raises(ConfigError, match="plane_spacing"):
        DepthNetConfig.from_dict({"plane_spacing": "quadratic"})
    with pytest.raises(ConfigError, match="output_spacing"):
        DepthNetConfig.from_dict({"soft_argmin": True, "plane_spacing": "log", "output_spacing": "inverse"})
    with pytest.raises(ConfigError, match="hint_planes"):
        DepthNetConfig.from_dict({"hint_planes": 1})


def test_a_windowed_sweep_picks_the_plane_of_the_lowest_patch_error():
    from models.depth_loss import reprojection_errors

    rgb, _, poses = fronto_parallel_views()
    generator = torch.Generator().manual_seed(0)
    rgb = (rgb + 0.08 * torch.randn(rgb.shape, generator=generator)).clamp(0, 1)   # single pixels mislead
    K = intrinsics(36, 64, batch_shape=(1,))
    planes = plane_depths(0.5, 8.0, 12, spacing="log")
    args = (rgb[:1], rgb[None, 1:], poses[:1], poses[None, 1:], K)
    errors = torch.stack([reprojection_errors(torch.full((1, 1, 36, 64), float(d)), *args).min(dim=1).values[0]
                          for d in planes]).numpy()                                   # (D, H, W)
    winners = {}
    for window in (1, 5):
        half = window // 2
        score = np.empty_like(errors)
        for i in range(36):
            for j in range(64):
                patch = errors[:, max(i - half, 0):i + half + 1, max(j - half, 0):j + half + 1]
                score[:, i, j] = patch.reshape(len(planes), -1).mean(axis=1)
        winner = winners[window] = score.argmin(axis=0)
        depth, error = plane_sweep_hint(*args, planes, window=window)
        np.testing.assert_allclose(depth[0, 0].numpy(), planes.numpy()[winner], rtol=1e-6)
        np.testing.assert_allclose(error[0].numpy(), np.take_along_axis(errors, winner[None], 0)[0], rtol=1e-5,
                                   atol=1e-6)
    assert (winners[1] != winners[5]).mean() > 0.05          # the window changes what wins
    with pytest.raises(ValueError, match="odd"):
        plane_sweep_hint(*args, planes, window=4)
    with pytest.raises(ConfigError, match="hint_window"):
        DepthNetConfig(hint_planes=8, hint_window=2).validate()


def test_a_weights_file_from_before_a_key_fits_while_the_key_keeps_its_default():
    from models.weights_file import config_differences

    in_file = {"depth": {"hint_planes": 32}}
    defaults = {"depth": {"hint_planes": 0, "hint_window": 1}}
    assert config_differences(in_file, {"depth": {"hint_planes": 32, "hint_window": 1}}, defaults=defaults) == []
    assert config_differences(in_file, {"depth": {"hint_planes": 32, "hint_window": 5}}, defaults=defaults) == [
        "models.depth.hint_window: absent from the file, configured 5"]
    assert config_differences(in_file, {"depth": {"hint_planes": 32, "hint_window": 1}}) == [
        "models.depth.hint_window: absent from the file, configured 1"]
