import numpy as np
import pytest
import torch

from models import geometry
from scenes import camera


def random_poses(rng, count):
    return np.stack([camera.world_T_cam_from_pose(rng.normal(size=3), rng.uniform(-80, 80),
                                                  rng.uniform(-180, 180), "z")
                     for _ in range(count)])


def test_intrinsics_and_inverse_match_numpy():
    rng = np.random.default_rng(0)
    np.testing.assert_allclose(geometry.intrinsics(36, 64, 60.0).numpy(),
                               camera.intrinsics(36, 64, 60.0), rtol=1e-6)
    assert geometry.intrinsics(9, 16, batch_shape=(2, 5)).shape == (2, 5, 3, 3)
    poses = random_poses(rng, 6)
    ours = geometry.invert_rigid(torch.tensor(poses)).numpy()
    np.testing.assert_allclose(ours, camera.invert_rigid(poses), atol=1e-12)
    np.testing.assert_allclose(ours @ poses, np.broadcast_to(np.eye(4), poses.shape), atol=1e-12)


def test_project_and_back_project_match_numpy():
    rng = np.random.default_rng(1)
    height, width = 30, 50
    K = camera.intrinsics(height, width)
    poses = random_poses(rng, 3)
    points = rng.normal(size=(3, 40, 3)) * 3
    uv, depth = geometry.project(torch.tensor(points), torch.tensor(poses), torch.tensor(K))
    for c in range(3):
        ref_uv, ref_depth = camera.project(points[c], poses[c], K)
        front = ref_depth > 1e-6
        np.testing.assert_allclose(depth[c].numpy(), ref_depth, atol=1e-10)
        np.testing.assert_allclose(uv[c].numpy()[front], ref_uv[front], rtol=1e-9, atol=1e-9)
    depth_map = rng.uniform(0.5, 3.0, size=(height, width))
    ours = geometry.back_project(torch.tensor(depth_map), torch.tensor(poses[0]),
                                 torch.tensor(K)).reshape(-1, 3).numpy()
    np.testing.assert_allclose(ours, camera.back_project(depth_map, poses[0], K), atol=1e-10)


def test_warp_grid_identity_hits_pixel_centres_and_round_trips():
    height, width = 12, 20
    K = geometry.intrinsics(height, width, dtype=torch.float64)
    pose = torch.tensor(camera.world_T_cam_from_pose([0, 0, 0], 10.0, 30.0, "z"))
    depth = torch.full((height, width), 2.0, dtype=torch.float64)
    grid, valid = geometry.warp_grid(depth, pose, pose, K)
    assert valid.all()
    # grid_sample with the identity warp returns the image unchanged (pixel centres).
    image = torch.rand(1, 1, height, width, dtype=torch.float64)
    resampled = torch.nn.functional.grid_sample(image, grid[None], align_corners=False)
    torch.testing.assert_close(resampled, image)
    # A point back-projected in the target lands where numpy projects it in the source.
    source = torch.tensor(camera.world_T_cam_from_pose([0.3, -0.2, 0.1], 0.0, 40.0, "z"))
    grid, valid = geometry.warp_grid(depth, pose, source, K)
    world = camera.back_project(depth.numpy(), pose.numpy(), K.numpy())
    uv, _ = camera.project(world, source.numpy(), K.numpy())
    expected = np.stack([uv[:, 0] * 2 / width - 1, uv[:, 1] * 2 / height - 1], -1)
    np.testing.assert_allclose(grid.reshape(-1, 2).numpy(), expected, atol=1e-9)
    inside = (np.abs(expected) <= 1).all(-1)
    np.testing.assert_array_equal(valid.reshape(-1).numpy(), inside)


def test_plane_sweep_grids_shape_and_plane_consistency():
    batch, sources, planes, h, w = 2, 3, 5, 6, 8
    K = geometry.intrinsics(h, w, batch_shape=(batch,), dtype=torch.float64)
    target = torch.eye(4, dtype=torch.float64).expand(batch, 4, 4)
    rng = np.random.default_rng(2)
    src = torch.tensor(np.stack([random_poses(rng, sources) * 0.1 for _ in range(batch)]))
    src[..., :3, :3] = torch.eye(3, dtype=torch.float64)
    src[..., 3, 3] = 1.0
    depths = torch.linspace(0.5, 2.0, planes, dtype=torch.float64)
    grid, valid = geometry.plane_sweep_grids(depths, target, src, K, h, w)
    assert grid.shape == (batch, sources, planes, h, w, 2)
    assert valid.shape == (batch, sources, planes, h, w)
    for b in range(batch):
        for s in range(sources):
            for d in range(planes):
                single, _ = geometry.warp_grid(torch.full((h, w), float(depths[d]),
                                               dtype=torch.float64), target[b], src[b, s], K[b])
                torch.testing.assert_close(grid[b, s, d], single)


def test_intrinsics_rejects_bad_size():
    with pytest.raises(ValueError, match="image size"):
        geometry.intrinsics(0, 10)
