import numpy as np
import torch
from torch.nn import functional as F

from models.depth_loss import (depth_loss, photometric_error, reprojection_errors,
                               smoothness_loss, ssim)
from models.depth_net import DepthPrediction, depth_to_disparity, disparity_to_depth
from models.geometry import intrinsics
from models_synthetic import TexturedPlanes, look_pose

D_MIN, D_MAX = 0.5, 6.0


def scene_views(height=36, width=64):
    scene = TexturedPlanes([[1, 0, 0], [1, 0.6, 0]], [3.0, 2.4], seed=2, scale=5.0)
    poses = [look_pose([0, 0, 0], 0, 0), look_pose([0, -0.15, 0.02], 0, 0),
             look_pose([0, 0.15, -0.03], 0, 3.0)]
    frames = [scene.render(p, height, width) for p in poses]
    rgb = torch.stack([f[0] for f in frames])
    depth = torch.stack([f[1] for f in frames])
    return rgb, depth, torch.tensor(np.stack(poses), dtype=torch.float32)


def prediction_from_depth(depth):
    """Disparities at 4 scales (finest = full resolution) of a known depth (B, 1, H, W)."""
    disparity = depth_to_disparity(depth, D_MIN, D_MAX)
    scales = [disparity] + [F.interpolate(disparity, scale_factor=0.5 ** s, mode="bilinear",
                                          align_corners=False) for s in (1, 2, 3)]
    return DepthPrediction(disparities=tuple(scales), depth=depth, cost=torch.zeros(1))


def test_ssim_and_photometric_error_of_identical_images():
    image = torch.rand(2, 3, 10, 12)
    torch.testing.assert_close(ssim(image, image), torch.ones_like(image))
    assert photometric_error(image, image).abs().max() < 1e-6
    # Pure L1 weight: the error is the channel-mean absolute difference.
    other = torch.rand(2, 3, 10, 12)
    torch.testing.assert_close(photometric_error(image, other, ssim_weight=0.0),
                               (image - other).abs().mean(dim=1))


def test_disparity_depth_round_trip_and_range():
    disparity = torch.linspace(0, 1, 11)
    depth = disparity_to_depth(disparity, D_MIN, D_MAX)
    assert abs(depth[0].item() - D_MAX) < 1e-5 and abs(depth[-1].item() - D_MIN) < 1e-5
    torch.testing.assert_close(depth_to_disparity(depth, D_MIN, D_MAX), disparity)


def test_true_depth_reprojects_sources_onto_the_target():
    rgb, depth, poses = scene_views()
    K = intrinsics(36, 64, batch_shape=(1,))
    true = reprojection_errors(depth[:1, None], rgb[:1], rgb[None, 1:], poses[:1], poses[None, 1:], K)
    wrong = reprojection_errors(depth[:1, None] * 1.3, rgb[:1], rgb[None, 1:], poses[:1],
                                poses[None, 1:], K)
    true_median = true.min(dim=1).values.median()
    assert true_median < 0.005
    assert wrong.min(dim=1).values.median() > 4 * true_median


def test_depth_loss_prefers_the_true_depth_and_weights_smoothness_per_scale():
    rgb, depth, poses = scene_views()
    K = intrinsics(36, 64, batch_shape=(1,))
    args = (rgb[:1], rgb[None, 1:], poses[:1], poses[None, 1:], K, D_MIN, D_MAX)
    true = depth_loss(prediction_from_depth(depth[:1, None]), *args)
    flat = depth_loss(prediction_from_depth(torch.full_like(depth[:1, None], 2.0)), *args)
    assert true.total < flat.total
    assert true.photometric.shape == (4,) and true.smoothness.shape == (4,)
    # Constant disparity is perfectly smooth.
    assert flat.smoothness.abs().max() < 1e-9
    manual = torch.stack([0.001 / 2 ** s * smoothness_loss(d, F.interpolate(
        rgb[:1], size=d.shape[-2:], mode="bilinear", align_corners=False))
        for s, d in enumerate(prediction_from_depth(depth[:1, None]).disparities)])
    torch.testing.assert_close(true.smoothness, manual)
    torch.testing.assert_close(true.total, (true.photometric + true.smoothness).mean())


def test_smoothness_of_a_ramp_on_a_flat_image_is_its_normalised_slope():
    width = 20
    ramp = torch.arange(width, dtype=torch.float32).expand(1, 1, 6, width) * 0.1 + 1.0
    flat_image = torch.full((1, 3, 6, width), 0.5)
    expected = 0.1 / ramp.mean().item()
    assert abs(smoothness_loss(ramp, flat_image).item() - expected) < 1e-6
