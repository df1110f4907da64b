"""Camera history of points: a binary histogram of viewing directions.

For each point p, bin ``(e, a)`` is set when some camera that saw p (the
caller decides "saw": in view and not far behind the depth surface, paper
appendix) lies in that direction from p. Bins are elevation bands
``[-90, 90]`` split in ``elevation_bins`` and azimuth sectors ``[-180, 180)``
split in ``azimuth_bins``, measured in the frame the points and camera
centres are given in (elevation from that frame's +z axis; any fixed frame
works, the encoding rotates the bin directions into the current view).

The feature is the projection of the indicator function on the sphere onto
real spherical harmonics, by quadrature over the bins (bin centre value
times the bin's solid angle), after rotating the bin centres into the
current camera's view space.

Histories travel (explorer -> memory -> replay) packed, 8 bins a byte: pack_history /
unpack_history.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .harmonics import spherical_harmonics


def _bin_edges(elevation_bins: int, azimuth_bins: int, dtype, device):
    elevation = torch.linspace(-math.pi / 2, math.pi / 2, elevation_bins + 1, dtype=dtype,
                               device=device)
    azimuth = torch.linspace(-math.pi, math.pi, azimuth_bins + 1, dtype=dtype, device=device)
    return elevation, azimuth


def direction_bins(directions: torch.Tensor, elevation_bins: int = 7,
                   azimuth_bins: int = 14) -> torch.Tensor:
    """Flat bin index (...,) in [0, E*A) of directions (..., 3); index = e * A + a."""
    unit = directions / directions.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    elevation = torch.asin(unit[..., 2].clamp(-1.0, 1.0))
    azimuth = torch.atan2(unit[..., 1], unit[..., 0])
    e = ((elevation + math.pi / 2) / math.pi * elevation_bins).floor().long()
    a = ((azimuth + math.pi) / (2 * math.pi) * azimuth_bins).floor().long()
    e = e.clamp(0, elevation_bins - 1)
    a = a.remainder(azimuth_bins)
    return e * azimuth_bins + a


def bin_centres(elevation_bins: int = 7, azimuth_bins: int = 14, dtype=torch.float32,
                device=None):
    """Unit centre directions (E*A, 3) and solid angles (E*A,) of the bins (sum 4 pi)."""
    elevation, azimuth = _bin_edges(elevation_bins, azimuth_bins, torch.float64, device)
    el_mid = 0.5 * (elevation[1:] + elevation[:-1])
    az_mid = 0.5 * (azimuth[1:] + azimuth[:-1])
    el, az = torch.meshgrid(el_mid, az_mid, indexing="ij")
    centres = torch.stack([el.cos() * az.cos(), el.cos() * az.sin(), el.sin()], dim=-1)
    band = (torch.sin(elevation[1:]) - torch.sin(elevation[:-1]))[:, None]
    solid = (band * (2 * math.pi / azimuth_bins)).expand(elevation_bins, azimuth_bins)
    return centres.reshape(-1, 3).to(dtype), solid.reshape(-1).to(dtype)


def empty_history(num_points: int, elevation_bins: int = 7, azimuth_bins: int = 14,
                  device=None) -> torch.Tensor:
    """An all-false history (P, E*A) bool."""
    return torch.zeros(num_points, elevation_bins * azimuth_bins, dtype=torch.bool, device=device)


def update_history(history: torch.Tensor, points: torch.Tensor, camera_centres: torch.Tensor,
                   saw: torch.Tensor, elevation_bins: int = 7,
                   azimuth_bins: int = 14) -> torch.Tensor:
    """A new history with the bins of the cameras that saw each point set.

    history: (P, E*A) bool; points: (P, 3); camera_centres: (C, 3) in the same
    frame as points; saw: (C, P) bool, computed by the caller. Returns a new
    (P, E*A) bool tensor; the input is not modified.
    """
    num_points = points.shape[0]
    if history.shape != (num_points, elevation_bins * azimuth_bins):
        raise ValueError(f"history must be ({num_points}, {elevation_bins * azimuth_bins}), "
                         f"got {tuple(history.shape)}")
    if saw.shape != (camera_centres.shape[0], num_points):
        raise ValueError(f"saw must be ({camera_centres.shape[0]}, {num_points}), "
                         f"got {tuple(saw.shape)}")
    directions = camera_centres[:, None, :] - points[None, :, :]           # (C, P, 3)
    bins = direction_bins(directions, elevation_bins, azimuth_bins)          # (C, P)
    hits = torch.zeros(num_points, elevation_bins * azimuth_bins, dtype=torch.float32,
                       device=points.device)
    point_index = torch.arange(num_points, device=points.device).expand_as(bins)
    flat = point_index * (elevation_bins * azimuth_bins) + bins
    hits.view(-1).index_add_(0, flat[saw], torch.ones(int(saw.sum()), device=points.device))
    return history | (hits > 0)


def pack_history(history: torch.Tensor) -> np.ndarray:
    """(P, B) bool -> (P, ceil(B / 8)) uint8, bit order big-endian (np.packbits)."""
    return np.packbits(history.cpu().numpy(), axis=1)


def unpack_history(packed: np.ndarray, bins: int) -> torch.Tensor:
    """Inverse of pack_history: (P, ceil(B / 8)) uint8 -> (P, B) bool."""
    return torch.from_numpy(np.unpackbits(np.asarray(packed, dtype=np.uint8), axis=1,
                                          count=bins).astype(bool))


def encode_history(history: torch.Tensor, view_R_frame: torch.Tensor, sh_degrees: int = 8,
                   elevation_bins: int = 7, azimuth_bins: int = 14) -> torch.Tensor:
    """Spherical-harmonic features (..., P, sh_degrees**2) of histories (..., P, E*A).

    view_R_frame: (..., 3, 3) rotation from the histogram's frame into the
    current camera's view space (``cam_T_world[:3, :3]`` for world histograms).
    """
    centres, solid = bin_centres(elevation_bins, azimuth_bins, torch.float32, history.device)
    rotated = centres @ view_R_frame.to(torch.float32).transpose(-1, -2)     # (..., E*A, 3)
    basis = spherical_harmonics(rotated, sh_degrees) * solid[:, None]        # (..., E*A, n)
    return history.to(torch.float32) @ basis
