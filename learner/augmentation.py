"""Data augmentation of replayed items, as in the paper: colour jitter, mirroring, and
rotations of the 3D inputs.

Colour jitter draws one set of factors per item and applies it to every frame of the
item (a depth window must stay photometrically consistent across its frames).

Mirroring flips every image horizontally and mirrors the scene across the world's
x = 0 plane, so poses and points stay consistent with the flipped images:
p' = M p and world_T_cam' = M world_T_cam F with M = F = diag(-1, 1, 1, 1) (F flips the
camera's x axis, keeping the frame right-handed). A point seen at pixel u is then
seen at W - u, exactly, since the principal point is the image centre
(scenes/camera.py). Camera-history bins (world directions, azimuth in [-180, 180))
map sector a -> (A/2 - 1 - a) mod A under the mirror, exact for an even count A.

Rotation turns the scene (points, surface, candidate cameras, camera directions in the
histories) about the scene's up axis through the current camera's centre, while the
current camera, whose view space the networks work in, stays: the networks then see
the same scene turned by the angle. Occupancy and coverage gains are properties of the
scene relative to its cameras, so the targets are unchanged. Folded into the view
transform (cam_T_world' = cam_T_world R), every input follows exactly, the
histories too: encode_history rotates the bin directions by cam_T_world' (a histogram
turned off its grid stays a histogram of the turned directions, without re-binning).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from learner.config import AugmentationConfig

MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])


def mirror_world_T_cam(world_T_cam: np.ndarray) -> np.ndarray:
    """(..., 4, 4) poses of the cameras of the mirrored scene that see the flipped images."""
    return (MIRROR @ np.asarray(world_T_cam, dtype=np.float64) @ MIRROR).astype(np.asarray(world_T_cam).dtype)


def mirror_points(points: np.ndarray) -> np.ndarray:
    """(..., 3) points mirrored across x = 0."""
    out = np.array(points, copy=True)
    out[..., 0] = -out[..., 0]
    return out


def flip_images(images: np.ndarray) -> np.ndarray:
    """(..., H, W, C) or (..., H, W) images flipped left-right (the W axis is found from
    the layout: channels-last when the last axis has size 3)."""
    axis = -2 if images.shape[-1] == 3 and images.ndim >= 3 else -1
    return np.ascontiguousarray(np.flip(images, axis=axis))


def mirror_history_bins(elevation_bins: int, azimuth_bins: int) -> np.ndarray:
    """(E * A,) permutation: new_history[:, j] = history[:, perm[j]] under the mirror."""
    if azimuth_bins % 2:
        raise ValueError(f"mirroring camera histories needs an even number of azimuth bins, got {azimuth_bins}")
    perm = np.empty(elevation_bins * azimuth_bins, dtype=np.int64)
    for e in range(elevation_bins):
        for a in range(azimuth_bins):
            perm[e * azimuth_bins + a] = e * azimuth_bins + (azimuth_bins // 2 - 1 - a) % azimuth_bins
    return perm


def turn_about_up(up: np.ndarray, angle: float, pivot: np.ndarray) -> np.ndarray:
    """(4, 4) rigid transform turning space by `angle` (radians, right-handed about the unit
    vector `up`) about the line through `pivot` (3,) along `up` (Rodrigues' formula)."""
    axis = np.asarray(up, dtype=np.float64)
    norm = float(np.linalg.norm(axis))
    if not norm > 0:
        raise ValueError(f"up must be a non-zero vector, got {up}")
    axis = axis / norm
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    rotation = np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = np.asarray(pivot, dtype=np.float64) - rotation @ np.asarray(pivot, dtype=np.float64)
    return transform


def jitter_factors(config: AugmentationConfig, generator: torch.Generator) -> torch.Tensor:
    """(4,) brightness, contrast, saturation factors and hue shift (turns) for one item."""
    # Drawn where the generator lives (learner.device), read on the CPU.
    u = torch.rand(4, generator=generator, dtype=torch.float64, device=generator.device).cpu() * 2 - 1
    return torch.tensor([1 + config.brightness * u[0], 1 + config.contrast * u[1],
                         1 + config.saturation * u[2], config.hue * u[3]], dtype=torch.float32)


_RGB_TO_YIQ = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])


def colour_jitter(images: torch.Tensor, factors: torch.Tensor) -> torch.Tensor:
    """images (..., 3, H, W) in [0, 1], one item's frames; factors from jitter_factors.
    Brightness scales, contrast and saturation blend with the mean grey / grey image,
    hue rotates the chroma plane of YIQ. Result clamped to [0, 1]."""
    brightness, contrast, saturation, hue = (float(f) for f in factors)
    x = images * brightness
    yiq = _RGB_TO_YIQ.to(images.device)
    grey = (x * yiq[0].view(3, 1, 1)).sum(-3, keepdim=True)
    x = (x - grey.mean(dim=(-1, -2), keepdim=True)) * contrast + grey.mean(dim=(-1, -2), keepdim=True)
    grey = (x * yiq[0].view(3, 1, 1)).sum(-3, keepdim=True)
    x = grey + (x - grey) * saturation
    if hue:
        angle = 2 * math.pi * hue
        rotate = torch.tensor([[1, 0, 0], [0, math.cos(angle), -math.sin(angle)],
                               [0, math.sin(angle), math.cos(angle)]], dtype=torch.float32)
        transform = (torch.linalg.inv(_RGB_TO_YIQ) @ rotate @ _RGB_TO_YIQ).to(images.device)
        x = torch.einsum("ij,...jhw->...ihw", transform, x)
    return x.clamp(0.0, 1.0)
