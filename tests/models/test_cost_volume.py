import numpy as np
import torch

from models.cost_volume import cost_volume, plane_depths
from models.geometry import intrinsics
from models_synthetic import TexturedPlanes, look_pose


def test_argmin_plane_is_the_true_depth_of_a_textured_plane():
    height, width = 48, 80
    scene = TexturedPlanes([[1.0, 0.0, 0.0]], [2.0], seed=3, scale=6.0)
    target_pose = look_pose([0, 0, 0], 0.0, 0.0)
    source_poses = [look_pose([0, 0.25, 0.05], 0.0, 0.0), look_pose([0.1, -0.2, -0.1], 0.0, 5.0)]
    target_rgb, target_depth = scene.render(target_pose, height, width)
    sources = torch.stack([scene.render(p, height, width)[0] for p in source_poses])
    assert torch.allclose(target_depth, torch.full_like(target_depth, 2.0), atol=1e-5)
    depths = plane_depths(1.0, 3.0, 21)
    true_index = 10
    assert abs(depths[true_index].item() - 2.0) < 1e-6
    K = intrinsics(height, width, batch_shape=(1,))
    cost, seen = cost_volume(target_rgb[None], sources[None],
                             torch.tensor(target_pose, dtype=torch.float32)[None],
                             torch.tensor(np.stack(source_poses), dtype=torch.float32)[None],
                             K, (height, width), depths)
    assert cost.shape == (1, 21, height, width) and seen.shape == cost.shape
    best = cost[0].argmin(dim=0)
    fully_seen = seen[0].all(dim=0)
    assert fully_seen.float().mean() > 0.5
    accuracy = (best[fully_seen] == true_index).float().mean().item()
    assert accuracy > 0.8, accuracy


def test_cost_is_zero_where_no_source_sees_the_plane_point():
    height, width = 8, 12
    features = torch.rand(1, 4, height, width)
    # The source looks the other way: nothing of the target's planes is in its view.
    target_pose = torch.tensor(look_pose([0, 0, 0], 0.0, 0.0), dtype=torch.float32)
    source_pose = torch.tensor(look_pose([0, 0, 0], 0.0, 180.0), dtype=torch.float32)
    cost, seen = cost_volume(features, torch.rand(1, 1, 4, height, width), target_pose[None],
                             source_pose[None, None], intrinsics(height, width, batch_shape=(1,)),
                             (height, width), plane_depths(0.5, 2.0, 4))
    assert not seen.any() and torch.equal(cost, torch.zeros_like(cost))


def test_the_volumes_l1_has_autograds_gradients_bit_for_bit():
    from models.cost_volume import _mean_abs_difference

    generator = torch.Generator().manual_seed(0)
    warped = torch.rand(2, 2, 5, 6, 4, 7, generator=generator, requires_grad=True)
    target = torch.rand(2, 1, 5, 1, 4, 7, generator=generator, requires_grad=True)
    warped.data[0, 0, 0, 0] = target.data[0, 0, 0, 0]          # |0| has a zero gradient, as abs's
    grad = torch.randn(2, 2, 6, 4, 7, generator=generator)
    plain = (warped - target).abs().mean(dim=2)
    ours = _mean_abs_difference(warped, target)
    assert torch.equal(ours, plain)
    got = torch.autograd.grad(ours, (warped, target), grad)
    for expected, mine in zip(torch.autograd.grad(plain, (warped, target), grad, retain_graph=True), got):
        assert torch.equal(mine, expected)
    assert float(got[0][0, 0, 0, 0].abs().max()) == 0.0
    (only_warped,) = torch.autograd.grad(_mean_abs_difference(warped, target.detach()), warped, grad)
    assert torch.equal(only_warped, torch.autograd.grad(plain, warped, grad)[0])
    with torch.no_grad():
        assert torch.equal(_mean_abs_difference(warped, target), plain)
