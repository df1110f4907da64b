import math

import numpy as np
import torch

from models.harmonics import num_coefficients, spherical_harmonics


def quadrature(nodes_z=16, nodes_phi=32):
    """Gauss-Legendre in cos(theta) x uniform azimuth: exact for degree < 2*16 products."""
    z, w = np.polynomial.legendre.leggauss(nodes_z)
    phi = np.arange(nodes_phi) * 2 * np.pi / nodes_phi
    Z, PHI = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(1 - Z ** 2)
    directions = np.stack([r * np.cos(PHI), r * np.sin(PHI), Z], -1).reshape(-1, 3)
    weights = (w[:, None] * np.full(nodes_phi, 2 * np.pi / nodes_phi)[None]).reshape(-1)
    return torch.tensor(directions), torch.tensor(weights)


def test_orthonormal_by_quadrature_up_to_degree_8():
    directions, weights = quadrature()
    Y = spherical_harmonics(directions, 8)
    assert Y.shape == (directions.shape[0], 64) and num_coefficients(8) == 64
    gram = Y.T @ (Y * weights[:, None])
    torch.testing.assert_close(gram, torch.eye(64, dtype=gram.dtype), atol=1e-10, rtol=0)


def test_low_degree_closed_forms():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x, y, z = d.T
    c1 = math.sqrt(3 / (4 * math.pi))
    c2 = 0.5 * math.sqrt(15 / math.pi)
    expected = np.stack([
        np.full_like(x, 0.5 / math.sqrt(math.pi)),
        c1 * y, c1 * z, c1 * x,
        c2 * x * y, c2 * y * z, 0.25 * math.sqrt(5 / math.pi) * (3 * z ** 2 - 1), c2 * x * z,
        0.5 * c2 * (x ** 2 - y ** 2),
    ], -1)
    # Unnormalised inputs are normalised inside.
    ours = spherical_harmonics(torch.tensor(d * 3.7), 3).numpy()
    np.testing.assert_allclose(ours, expected, atol=1e-12)


def test_poles_are_finite_and_match_zonal_values():
    poles = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], dtype=torch.float64)
    Y = spherical_harmonics(poles, 8)
    assert torch.isfinite(Y).all()
    for l in range(8):
        zonal = math.sqrt((2 * l + 1) / (4 * math.pi))
        assert abs(Y[0, l * l + l].item() - zonal) < 1e-12
        assert abs(Y[1, l * l + l].item() - zonal * (-1) ** l) < 1e-12
        others = [l * l + l + m for m in range(-l, l + 1) if m != 0]
        assert Y[:, others].abs().max().item() < 1e-12 if others else True
