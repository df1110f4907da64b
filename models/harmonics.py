"""Real, orthonormal spherical harmonics (no Condon-Shortley phase).

Coefficient ``(l, m)`` with ``0 <= l < degrees`` and ``-l <= m <= l`` sits at
index ``l*l + l + m``. With ``theta`` the polar angle from +z and ``phi`` the
azimuth from +x towards +y:

* ``m > 0``: ``sqrt(2) N_lm P_l^m(cos theta) cos(m phi)``
* ``m = 0``: ``N_l0 P_l(cos theta)``
* ``m < 0``: ``sqrt(2) N_l|m| P_l^|m|(cos theta) sin(|m| phi)``

with ``N_lm = sqrt((2l+1)/(4 pi) (l-m)!/(l+m)!)``. ``sin^m(theta) cos/sin(m
phi)`` is evaluated as the real/imaginary part of ``(x + i y)^m``, so the
functions are polynomials in the unit direction and have no singularity at
the poles.
"""

from __future__ import annotations

import math

import torch


def num_coefficients(degrees: int) -> int:
    return degrees * degrees


def _normalisation(l: int, m: int) -> float:
    return math.sqrt((2 * l + 1) / (4 * math.pi) * math.factorial(l - m) / math.factorial(l + m))


def spherical_harmonics(directions: torch.Tensor, degrees: int) -> torch.Tensor:
    """Y (..., degrees**2) at directions (..., 3); directions are normalised here."""
    if degrees <= 0:
        raise ValueError(f"degrees must be positive, got {degrees}")
    unit = directions / directions.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    x, y, z = unit.unbind(-1)
    out = [None] * (degrees * degrees)
    # Re/Im of (x + i y)^m, built by complex multiplication.
    cos_m = [torch.ones_like(x)]
    sin_m = [torch.zeros_like(x)]
    for _ in range(1, degrees):
        cos_prev, sin_prev = cos_m[-1], sin_m[-1]
        cos_m.append(cos_prev * x - sin_prev * y)
        sin_m.append(sin_prev * x + cos_prev * y)
    for m in range(degrees):
        # P_l^m(z) / sin^m(theta), by the standard upward recurrence in l.
        double_factorial = float(math.prod(range(2 * m - 1, 0, -2))) if m > 0 else 1.0
        p_prev = torch.full_like(z, double_factorial)           # l = m
        legendre = {m: p_prev}
        if m + 1 < degrees:
            p_curr = z * (2 * m + 1) * p_prev                    # l = m + 1
            legendre[m + 1] = p_curr
            for l in range(m + 2, degrees):
                p_next = ((2 * l - 1) * z * p_curr - (l + m - 1) * p_prev) / (l - m)
                legendre[l] = p_next
                p_prev, p_curr = p_curr, p_next
        for l in range(m, degrees):
            n = _normalisation(l, m)
            if m == 0:
                out[l * l + l] = n * legendre[l]
            else:
                out[l * l + l + m] = math.sqrt(2.0) * n * legendre[l] * cos_m[m]
                out[l * l + l - m] = math.sqrt(2.0) * n * legendre[l] * sin_m[m]
    return torch.stack(out, dim=-1)
