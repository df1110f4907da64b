import numpy as np
import pytest
import torch

from models.config import DepthNetConfig
from models.depth_loss import depth_loss
from models.depth_net import DepthNet
from models.geometry import intrinsics
from models_synthetic import TexturedPlanes, look_pose

SMALL = DepthNetConfig(encoder_width=16, decoder_channels=(8, 16, 16, 32, 64), num_planes=32,
                       d_min=0.5, d_max=6.0)


def test_batch_elements_are_independent_in_eval_mode():
    torch.manual_seed(0)
    net = DepthNet(SMALL).eval()
    height, width = 36, 64
    target = torch.rand(3, 3, height, width)
    sources = torch.rand(3, 2, 3, height, width)
    poses = torch.eye(4).expand(3, 3, 4, 4).clone()
    poses[:, 1:, 1, 3] = torch.rand(3, 2) * 0.2
    K = intrinsics(height, width, batch_shape=(3,))
    with torch.no_grad():
        batched = net(target, sources, poses[:, 0], poses[:, 1:], K)
        single = net(target[1:2], sources[1:2], poses[1:2, 0], poses[1:2, 1:], K[1:2])
    torch.testing.assert_close(batched.depth[1:2], single.depth, atol=1e-5, rtol=1e-5)


def test_bad_shapes_are_refused_with_the_argument_name():
    net = DepthNet(SMALL)
    K = intrinsics(32, 32, batch_shape=(1,))
    with pytest.raises(ValueError, match="source_rgb"):
        net(torch.rand(1, 3, 32, 32), torch.rand(1, 2, 3, 16, 16), torch.eye(4)[None],
            torch.eye(4).expand(1, 2, 4, 4), K)
    with pytest.raises(ValueError, match="source_world_T_cam"):
        net(torch.rand(1, 3, 32, 32), torch.rand(1, 2, 3, 32, 32), torch.eye(4)[None],
            torch.eye(4).expand(1, 3, 4, 4), K)


def test_learning_self_supervised_depth_reaches_abs_rel_below_015():
    """Trained only with the photometric loss on frames of textured planes; checked on a
    held-out frame against the analytic depth."""
    torch.manual_seed(0)
    height, width = 48, 80
    scene = TexturedPlanes([[1, 0, 0], [1, 0.6, 0], [1, -0.5, 0.3], [0, 0, 1]],
                           [3.0, 2.4, 2.2, -0.8], seed=1, scale=5.0)
    poses = [look_pose([0.05 * np.sin(i), -0.5 + 0.1 * i, 0.03 * i], 0.0, 2.0 * np.cos(i))
             for i in range(13)]
    frames = [scene.render(p, height, width) for p in poses]
    rgb = torch.stack([f[0] for f in frames])
    depth = torch.stack([f[1] for f in frames])
    P = torch.tensor(np.stack(poses), dtype=torch.float32)
    net = DepthNet(SMALL)
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    train = list(range(2, 11))
    held_out = 11

    def inputs(ts, with_next):
        sources = [[t - 1, t - 2, t + 1] if with_next else [t - 1, t - 2] for t in ts]
        return (rgb[ts], torch.stack([rgb[s] for s in sources]), P[ts],
                torch.stack([P[s] for s in sources]), intrinsics(height, width, batch_shape=(len(ts),)))

    generator = torch.Generator().manual_seed(0)
    for _ in range(110):
        ts = [train[i] for i in torch.randperm(len(train), generator=generator)[:4]]
        target, sources, target_pose, source_poses, K = inputs(ts, False)
        prediction = net(target, sources, target_pose, source_poses, K)
        _, loss_sources, _, loss_poses, _ = inputs(ts, True)
        loss = depth_loss(prediction, target, loss_sources, target_pose, loss_poses, K,
                          SMALL.d_min, SMALL.d_max)
        optimiser.zero_grad()
        loss.total.backward()
        optimiser.step()
    net.eval()
    with torch.no_grad():
        prediction = net(*inputs([held_out], False))
    truth = depth[held_out][None, None]
    valid = truth > 0
    abs_rel = ((prediction.depth - truth).abs() / truth)[valid].mean().item()
    print(f"held-out abs rel = {abs_rel:.3f}")
    assert abs_rel < 0.15, abs_rel


def test_without_sources_the_cost_volume_is_empty_and_the_net_still_predicts():
    net = DepthNet(SMALL).eval()
    with torch.no_grad():
        out = net(torch.rand(1, 3, 36, 64), torch.rand(1, 0, 3, 36, 64), torch.eye(4)[None],
                  torch.eye(4).expand(1, 0, 4, 4), intrinsics(36, 64, batch_shape=(1,)))
    assert out.cost.abs().max() == 0 and out.depth.shape == (1, 1, 36, 64)
    assert torch.isfinite(out.depth).all()
    with pytest.raises(ValueError, match="K must be"):
        net(torch.rand(1, 3, 36, 64), torch.rand(1, 0, 3, 36, 64), torch.eye(4)[None],
            torch.eye(4).expand(1, 0, 4, 4), intrinsics(36, 64))
