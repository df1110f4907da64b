import math

import numpy as np
import torch

from models.camera_history import (bin_centres, direction_bins, empty_history, encode_history,
                                   update_history)
from models.harmonics import spherical_harmonics


def brute_force_bin(direction, elevation_bins=7, azimuth_bins=14):
    x, y, z = direction / np.linalg.norm(direction)
    elevation = math.degrees(math.asin(z))
    azimuth = math.degrees(math.atan2(y, x))
    e = min(int((elevation + 90) / (180 / elevation_bins)), elevation_bins - 1)
    a = int((azimuth + 180) / (360 / azimuth_bins)) % azimuth_bins
    return e * azimuth_bins + a


def test_bins_match_brute_force_and_bin_centres_fall_in_their_bin():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(500, 3))
    ours = direction_bins(torch.tensor(d)).numpy()
    np.testing.assert_array_equal(ours, [brute_force_bin(v) for v in d])
    centres, solid = bin_centres()
    np.testing.assert_array_equal(direction_bins(centres).numpy(), np.arange(98))
    assert abs(solid.sum().item() - 4 * math.pi) < 1e-5


def test_update_sets_exactly_the_bins_of_cameras_that_saw_the_point():
    rng = np.random.default_rng(1)
    points = torch.tensor(rng.normal(size=(20, 3)), dtype=torch.float32)
    cameras = torch.tensor(rng.normal(size=(6, 3)) * 4, dtype=torch.float32)
    saw = torch.tensor(rng.random((6, 20)) < 0.5)
    history = update_history(empty_history(20), points, cameras, saw)
    expected = np.zeros((20, 98), dtype=bool)
    for c in range(6):
        for p in range(20):
            if saw[c, p]:
                expected[p, brute_force_bin((cameras[c] - points[p]).numpy())] = True
    np.testing.assert_array_equal(history.numpy(), expected)
    # Updating is a union and leaves the input untouched.
    before = history.clone()
    again = update_history(history, points, cameras, torch.zeros(6, 20, dtype=torch.bool))
    assert torch.equal(again, before) and torch.equal(history, before)


def test_full_sphere_encodes_to_the_constant_function():
    history = torch.ones(1, 98, dtype=torch.bool)
    feature = encode_history(history, torch.eye(3))[0]
    assert abs(feature[0].item() - math.sqrt(4 * math.pi)) < 1e-4
    # Azimuthally complete bins integrate m != 0 harmonics to zero exactly.
    for l in range(8):
        for m in range(-l, l + 1):
            if m != 0:
                assert abs(feature[l * l + l + m].item()) < 1e-4


def test_encoding_rotates_bin_directions_into_view_space():
    rng = np.random.default_rng(2)
    angle = 0.7
    R = torch.tensor([[math.cos(angle), -math.sin(angle), 0], [math.sin(angle), math.cos(angle), 0],
                      [0, 0, 1.0]]) @ torch.tensor([[1, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    history = torch.tensor(rng.random((5, 98)) < 0.2)
    centres, solid = bin_centres()
    ours = encode_history(history, R)
    expected = torch.zeros(5, 64)
    for p in range(5):
        for b in history[p].nonzero().squeeze(1):
            expected[p] += spherical_harmonics(R @ centres[b], 8) * solid[b]
    torch.testing.assert_close(ours, expected, atol=1e-5, rtol=1e-5)
    # Per-degree energy is invariant under rotation.
    base = encode_history(history, torch.eye(3))
    for l in range(8):
        block = slice(l * l, (l + 1) ** 2)
        torch.testing.assert_close(ours[:, block].norm(dim=1), base[:, block].norm(dim=1),
                                   atol=1e-4, rtol=1e-4)
