import numpy as np
import torch

from models.depth_points import edge_filter_mask, sample_surface_points, smoothness_map
from models.geometry import back_project, intrinsics
from scenes.camera import world_T_cam_from_pose


def step_depth(height=30, width=40):
    depth = torch.full((height, width), 2.0)
    depth[:, width // 2:] = 4.0
    return depth


def test_filter_drops_the_depth_step_and_keeps_flat_regions():
    depth = step_depth()
    rgb = torch.full((1, 3, 30, 40), 0.5)
    values = smoothness_map(depth[None], rgb)[0]
    mask = edge_filter_mask(depth[None], rgb)[0]
    # Only the column just before the step has a non-zero forward difference.
    assert (values[:, 19] > 0).all() and values[:, :19].abs().max() == 0
    assert not mask[:, 19].any()
    assert mask[:, :19].all() and mask[:, 20:].all()


def test_filter_keeps_a_step_that_lies_on_an_image_edge_relative_to_one_that_does_not():
    depth = step_depth()
    rgb = torch.full((1, 3, 30, 40), 0.2)
    rgb[..., :15, 20:] = 1.0        # an image edge along the top half of the step only
    values = smoothness_map(depth[None], rgb)[0]
    assert (values[:15, 19] < values[15:, 19]).all()


def test_filter_ignores_pixels_without_depth():
    depth = step_depth()
    depth[:5] = 0.0
    mask = edge_filter_mask(depth[None], torch.rand(1, 3, 30, 40))[0]
    assert not mask[:5].any()


def test_sampled_points_are_seeded_counted_and_on_the_surface():
    height, width = 30, 40
    depth = step_depth(height, width)
    pose = torch.tensor(world_T_cam_from_pose(np.array([1.0, 2.0, 0.5]), 10.0, 30.0, "z"),
                        dtype=torch.float32)
    K = intrinsics(height, width)
    mask = edge_filter_mask(depth[None], torch.full((1, 3, height, width), 0.5))[0]
    points = sample_surface_points(depth, pose, K, mask, 0.05, torch.Generator().manual_seed(0))
    assert points.shape == (int(0.05 * height * width), 3)
    again = sample_surface_points(depth, pose, K, mask, 0.05, torch.Generator().manual_seed(0))
    other = sample_surface_points(depth, pose, K, mask, 0.05, torch.Generator().manual_seed(1))
    assert torch.equal(points, again) and not torch.equal(points, other)
    all_points = back_project(depth, pose, K)[mask]
    distances = torch.cdist(points, all_points,
                            compute_mode="donot_use_mm_for_euclid_dist").min(dim=1).values
    assert distances.max() < 1e-5
    # Asking for more than is kept returns every kept pixel once.
    everything = sample_surface_points(depth, pose, K, mask, 1.0)
    assert everything.shape[0] == int(mask.sum())
