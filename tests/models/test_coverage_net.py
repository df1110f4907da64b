import numpy as np
import pytest
import torch

from models.config import CoverageNetConfig
from models.coverage_net import CoverageNet, coverage_gain, coverage_loss, distance_weight
from models.coverage_sampling import frustum_mask, sample_in_frustums
from models.geometry import intrinsics
from scenes.camera import project, world_T_cam_from_pose

TINY = CoverageNetConfig(width=32, heads=2, layers=2, ffn_width=64, num_samples=64)


def cameras(count, seed=0):
    rng = np.random.default_rng(seed)
    return torch.tensor(np.stack([world_T_cam_from_pose(rng.normal(size=3) * 0.1,
                                                        rng.uniform(-30, 30), rng.uniform(-180, 180),
                                                        "z") for _ in range(count)]),
                        dtype=torch.float32)


def test_frustum_mask_matches_numpy_projection():
    height, width = 18, 32
    poses = cameras(4)
    points = torch.rand(500, 3) * 2 - 1
    K = intrinsics(height, width)
    mask = frustum_mask(points, poses, K, height, width)
    for c in range(4):
        uv, depth = project(points.double().numpy(), poses[c].double().numpy(), K.double().numpy())
        expected = (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= width) & (uv[:, 1] >= 0) & \
            (uv[:, 1] <= height)
        np.testing.assert_array_equal(mask[c].numpy(), expected)


def test_sampler_draws_in_view_proportionally_to_occupancy_and_sums_the_volume():
    height, width = 18, 32
    poses = cameras(3, seed=1)
    proxies = torch.rand(400, 3) * 2 - 1
    occupancy = torch.rand(400)
    occupancy[::5] = 0.05                      # below the threshold: never drawn, not counted
    K = intrinsics(height, width)
    samples = sample_in_frustums(proxies, occupancy, poses, K, height, width, 20000, 0.1,
                                 torch.Generator().manual_seed(0))
    in_view = frustum_mask(proxies, poses, K, height, width)
    for c in range(3):
        weights = occupancy * in_view[c] * (occupancy > 0.1)
        assert abs(samples.volume[c].item() - weights.sum().item()) < 1e-4
        drawn = samples.indices[c]
        assert (weights[drawn] > 0).all()
        frequency = torch.bincount(drawn, minlength=400).float() / drawn.numel()
        expected = weights / weights.sum()
        assert (frequency - expected).abs().max() < 0.01
    torch.testing.assert_close(samples.points, proxies[samples.indices])
    # The same seed gives the same draws.
    again = sample_in_frustums(proxies, occupancy, poses, K, height, width, 20000, 0.1,
                               torch.Generator().manual_seed(0))
    assert torch.equal(again.indices, samples.indices)


def test_camera_that_sees_nothing_gets_zero_volume_and_invalid_draws():
    poses = cameras(2)
    proxies = torch.rand(50, 3) * 2 - 1
    samples = sample_in_frustums(proxies, torch.zeros(50), poses, intrinsics(9, 16), 9, 16, 8)
    assert torch.equal(samples.volume, torch.zeros(2)) and not samples.valid.any()


def test_distance_weight_and_gain_formula():
    distance = torch.tensor([0.05, 0.1, 0.2, 0.4])
    torch.testing.assert_close(distance_weight(distance, 0.1), torch.tensor([1.0, 1.0, 0.25, 0.0625]))
    visibility = torch.tensor([[[0.5, 1.0]]])
    points = torch.tensor([[[[0.0, 0.0, 0.05], [0.0, 0.0, 0.2]]]])
    centres = torch.zeros(1, 1, 3)
    gain = coverage_gain(visibility, points, centres, torch.tensor([[8.0]]), tau=0.1)
    assert abs(gain.item() - 8.0 * (0.5 * 1.0 + 1.0 * 0.25) / 2) < 1e-6
    valid = torch.tensor([[[True, False]]])
    gain = coverage_gain(visibility, points, centres, torch.tensor([[8.0]]), 0.1, valid)
    assert abs(gain.item() - 4.0) < 1e-6


def test_visibility_is_the_sigmoid_of_harmonics_at_the_camera_direction():
    torch.manual_seed(0)
    net = CoverageNet(TINY).eval()
    tokens = torch.rand(1, 2, 5, 4)
    history = torch.randn(1, 2, 5, 64)
    centres = torch.randn(1, 2, 3)
    with torch.no_grad():
        out = net(tokens, history, centres)
    from models.harmonics import spherical_harmonics
    direction = centres[:, :, None] - tokens[..., :3]
    expected = torch.sigmoid((out.coefficients * spherical_harmonics(direction, 8)).sum(-1))
    torch.testing.assert_close(out.visibility, expected)
    assert out.coefficients.shape == (1, 2, 5, 64)
    assert ((out.visibility >= 0) & (out.visibility <= 1)).all()


def test_batched_over_cameras_equals_camera_by_camera():
    torch.manual_seed(1)
    net = CoverageNet(TINY).eval()
    tokens = torch.rand(2, 6, 16, 4)
    history = torch.randn(2, 6, 16, 64)
    centres = torch.randn(2, 6, 3)
    volume = torch.rand(2, 6)
    with torch.no_grad():
        batched = net(tokens, history, centres)
        gains = coverage_gain(batched.visibility, tokens[..., :3], centres, volume, 0.1)
        for b in range(2):
            for c in range(6):
                single = net(tokens[b:b + 1, c:c + 1], history[b:b + 1, c:c + 1],
                             centres[b:b + 1, c:c + 1])
                torch.testing.assert_close(single.visibility[0, 0], batched.visibility[b, c],
                                           atol=1e-5, rtol=1e-5)
                gain = coverage_gain(single.visibility, tokens[b:b + 1, c:c + 1, :, :3],
                                     centres[b:b + 1, c:c + 1], volume[b:b + 1, c:c + 1], 0.1)
                torch.testing.assert_close(gain[0, 0], gains[b, c], atol=1e-5, rtol=1e-5)


def test_masked_tokens_do_not_influence_the_real_ones():
    torch.manual_seed(2)
    net = CoverageNet(TINY).eval()
    tokens = torch.rand(1, 1, 10, 4)
    history = torch.randn(1, 1, 10, 64)
    centres = torch.randn(1, 1, 3)
    valid = torch.zeros(1, 1, 10, dtype=torch.bool)
    valid[..., :6] = True
    with torch.no_grad():
        full = net(tokens, history, centres, valid).visibility[..., :6]
        changed = tokens.clone()
        changed[..., 6:, :] = 5.0
        again = net(changed, history, centres, valid).visibility[..., :6]
        alone = net(tokens[..., :6, :], history[..., :6, :], centres).visibility
    torch.testing.assert_close(full, again)
    torch.testing.assert_close(full, alone, atol=1e-5, rtol=1e-5)


def test_coverage_loss_values_and_zero_means():
    predicted = torch.tensor([[1.0, 2.0, 3.0]])
    target = torch.tensor([[2.0, 4.0, 6.0]])
    assert coverage_loss(predicted, target).item() == pytest.approx(0.0, abs=1e-7)
    target = torch.tensor([[0.0, 0.0, 3.0]])
    expected = (abs(0.5 - 0) + abs(1 - 0) + abs(1.5 - 3)) / 3
    assert coverage_loss(predicted, target).item() == pytest.approx(expected)
    # A step whose targets are all 0: its normalised targets are 0, the loss stays finite.
    zero = torch.zeros(1, 3)
    assert coverage_loss(predicted, zero).item() == pytest.approx(1.0)
    assert coverage_loss(zero, zero).item() == 0.0
    pred = torch.zeros(1, 3, requires_grad=True)
    coverage_loss(pred, target).backward()
    assert torch.isfinite(pred.grad).all()
    with pytest.raises(ValueError, match="must both be"):
        coverage_loss(predicted, torch.zeros(3))


def test_learning_halves_the_coverage_loss_on_fixed_examples():
    """Targets depend on geometry (near, occupied points facing the camera)."""
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    steps, cams, points = 8, 5, 32
    tokens = torch.rand(steps, cams, points, 4, generator=generator)
    tokens[..., :3] = tokens[..., :3] * 2 - 1
    history = (torch.rand(steps, cams, points, 64, generator=generator) < 0.1).float()
    centres = torch.randn(steps, cams, 3, generator=generator) * 0.5
    volume = tokens[..., 3].sum(-1)
    distance = (centres[:, :, None] - tokens[..., :3]).norm(dim=-1)
    facing = (tokens[..., 0] * centres[:, :, None, 0] > 0).float()
    target = (tokens[..., 3] * facing * torch.exp(-distance)).sum(-1)
    net = CoverageNet(TINY)
    optimiser = torch.optim.Adam(net.parameters(), lr=2e-3)

    def loss_now():
        out = net(tokens, history, centres)
        gain = coverage_gain(out.visibility, tokens[..., :3], centres, volume, TINY.tau)
        return coverage_loss(gain, target)

    with torch.no_grad():
        initial = loss_now().item()
    for _ in range(150):
        loss = loss_now()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        final = loss_now().item()
    print(f"coverage loss {initial:.3f} -> {final:.3f}")
    assert final < 0.5 * initial, (initial, final)


def test_candidate_gains_equal_the_pieces_and_batching_over_cameras():
    from models.candidate_gains import candidate_gains
    torch.manual_seed(3)
    net = CoverageNet(TINY).eval()
    height, width = 18, 32
    proxies = torch.rand(300, 3) * 2 - 1
    occupancy = torch.rand(300)
    history = torch.randn(300, 64)
    poses = cameras(5, seed=4)
    K = intrinsics(height, width)
    with torch.no_grad():
        result = candidate_gains(net, proxies, occupancy, history, poses, K, height, width,
                                 torch.Generator().manual_seed(0))
        samples = result.samples
        assert result.gains.shape == (5,) and result.visibility.shape == (5, TINY.num_samples)
        for c in range(5):
            tokens = torch.cat([samples.points[c], samples.occupancy[c, :, None]], -1)[None, None]
            out = net(tokens, history[samples.indices[c]][None, None], poses[None, c:c + 1, :3, 3])
            gain = coverage_gain(out.visibility, tokens[..., :3], poses[None, c:c + 1, :3, 3],
                                 samples.volume[None, c:c + 1], TINY.tau)
            expected = gain[0, 0] if samples.volume[c] > 0 else torch.tensor(0.0)
            torch.testing.assert_close(result.gains[c], expected, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="history_features"):
        candidate_gains(net, proxies, occupancy, history[:, :16], poses, K, height, width)
