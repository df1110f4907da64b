import pytest
import torch

from models.config import DepthNetConfig
from models.depth_net import DepthNet
from models.geometry import intrinsics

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


def test_fresh_outputs_start_mid_range_and_soft_argmin_starts_as_the_matching_output():
    """Zero-initialised heads: a fresh net predicts the middle of its range everywhere (log
    spacing: the geometric mean of d_min and d_max); with soft_argmin, exactly the cost
    volume's soft-argmin, upsampled."""
    torch.manual_seed(0)
    height, width = 36, 64
    K = intrinsics(height, width, batch_shape=(1,))
    poses = torch.eye(4).expand(1, 3, 4, 4).clone()
    poses[:, 1:, 0, 3] = torch.tensor([0.1, 0.2])
    images = torch.rand(1, 3, 3, height, width)
    plain = DepthNet(DepthNetConfig(**{**SMALL.__dict__, "output_spacing": "log"})).eval()
    with torch.no_grad():
        out = plain(images[:, 0], images[:, 1:], poses[:, 0], poses[:, 1:], K)
    middle = (SMALL.d_min * SMALL.d_max) ** 0.5
    torch.testing.assert_close(out.depth, torch.full_like(out.depth, middle))
    matching = DepthNet(DepthNetConfig(**{**SMALL.__dict__, "plane_spacing": "log", "output_spacing": "log",
                                          "soft_argmin": True, "photometric_cost": True})).eval()
    with torch.no_grad():
        out = matching(images[:, 0], images[:, 1:], poses[:, 0], poses[:, 1:], K)
    assert out.matched.shape == (1, 1, 9, 16)
    prior = torch.logit(out.matched.clamp(1e-4, 1 - 1e-4))
    expected = torch.sigmoid(torch.nn.functional.interpolate(prior, size=(height, width), mode="bilinear",
                                                             align_corners=False))
    torch.testing.assert_close(out.disparities[0], expected, atol=1e-5, rtol=1e-5)
