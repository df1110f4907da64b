"""Points drawn in candidate frustums proportionally to occupancy (pure, seeded).

For every candidate camera at once: the proxies in its view with occupancy
above a threshold get weight = occupancy; N indices are drawn with
replacement by inverse transform sampling on the per-camera CDF, and
V_c = the sum of those weights (REFERENCE: occupancy of in-view proxies with
occupancy > 0.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .geometry import project


@dataclass(frozen=True)
class FrustumSamples:
    """Draws for C candidate cameras.

    indices: (C, N) long, proxy index of each draw (0 where the camera sees no
        occupied proxy; see valid).
    points: (C, N, 3) the drawn proxies, in the proxies' frame.
    occupancy: (C, N) their occupancy.
    volume: (C,) V_c, sum of the occupancy of the in-view proxies above threshold.
    valid: (C, N) bool, False for every draw of a camera with V_c = 0.
    in_view: (C, P) bool, proxies inside each frustum (before the threshold).
    """

    indices: torch.Tensor
    points: torch.Tensor
    occupancy: torch.Tensor
    volume: torch.Tensor
    valid: torch.Tensor
    in_view: torch.Tensor


def frustum_mask(points: torch.Tensor, world_T_cam: torch.Tensor, K: torch.Tensor,
                 height: int, width: int, max_depth: float | None = None) -> torch.Tensor:
    """(C, P) bool: which points (P, 3) project inside each camera's image, in front.

    world_T_cam (C, 4, 4) in the points' frame; K (3, 3) or (C, 3, 3).
    """
    cameras = world_T_cam.shape[0]
    K = K.expand(cameras, 3, 3) if K.dim() == 2 else K
    uv, depth = project(points[None].expand(cameras, -1, -1), world_T_cam, K)
    inside = (uv[..., 0] >= 0) & (uv[..., 0] <= width) & (uv[..., 1] >= 0) & \
        (uv[..., 1] <= height) & (depth > 0)
    if max_depth is not None:
        inside &= depth <= max_depth
    return inside


def sample_in_frustums(proxies: torch.Tensor, occupancy: torch.Tensor,
                       world_T_cam: torch.Tensor, K: torch.Tensor, height: int, width: int,
                       num_samples: int, occupancy_threshold: float = 0.1,
                       generator: torch.Generator | None = None,
                       max_depth: float | None = None) -> FrustumSamples:
    """Draw num_samples proxies per camera with probability proportional to occupancy.

    proxies (P, 3); occupancy (P,) in [0, 1]; world_T_cam (C, 4, 4) in the
    proxies' frame; K (3, 3) or (C, 3, 3) for images of (height, width).
    The generator must live on the proxies' device.
    """
    if proxies.dim() != 2 or proxies.shape[-1] != 3:
        raise ValueError(f"proxies must be (P, 3), got {tuple(proxies.shape)}")
    if occupancy.shape != proxies.shape[:1]:
        raise ValueError(f"occupancy must be ({proxies.shape[0]},), got {tuple(occupancy.shape)}")
    in_view = frustum_mask(proxies, world_T_cam, K, height, width, max_depth)
    weights = torch.where(in_view & (occupancy > occupancy_threshold)[None],
                          occupancy[None].to(torch.float64), 0.0)
    cdf = weights.cumsum(dim=1)                                          # (C, P)
    volume = cdf[:, -1]
    cameras = world_T_cam.shape[0]
    uniform = torch.rand(cameras, num_samples, generator=generator, dtype=torch.float64,
                         device=proxies.device)
    # right=True skips zero-weight proxies: their CDF equals their predecessor's.
    indices = torch.searchsorted(cdf, uniform * volume[:, None], right=True)
    indices = indices.clamp_max(proxies.shape[0] - 1)
    valid = (volume > 0)[:, None].expand(cameras, num_samples)
    indices = torch.where(valid, indices, torch.zeros_like(indices))
    return FrustumSamples(indices=indices, points=proxies[indices], occupancy=occupancy[indices],
                          volume=volume.to(occupancy.dtype), valid=valid, in_view=in_view)
