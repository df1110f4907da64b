"""Coverage gains of many candidate cameras in one batched call (planner and learner).

Glue between the pure sampler and the coverage network; everything in the
current camera's view space divided by the scene scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .coverage_net import CoverageNet, coverage_gain
from .coverage_sampling import FrustumSamples, sample_in_frustums


@dataclass(frozen=True)
class CandidateGains:
    """gains: (C,) G(c); visibility: (C, N) per-draw g(c; p_j); samples: the draws."""

    gains: torch.Tensor
    visibility: torch.Tensor
    samples: FrustumSamples


def candidate_gains(net: CoverageNet, proxies: torch.Tensor, occupancy: torch.Tensor,
                    history_features: torch.Tensor, candidate_world_T_cam: torch.Tensor,
                    K: torch.Tensor, height: int, width: int,
                    generator: torch.Generator | None = None,
                    max_depth: float | None = None) -> CandidateGains:
    """G(c) for C candidates: draw N proxies per frustum (prop. to occupancy), run the
    network on all cameras at once, integrate.

    proxies (P, 3) and candidate_world_T_cam (C, 4, 4) in the current view space
    (normalised); occupancy (P,) in [0, 1]; history_features (P, n_sh) encoded in
    that view space (camera_history.encode_history); K (3, 3) or (C, 3, 3).
    Gradients flow into the network when grad mode is on (learner); wrap the call
    in ``torch.no_grad()`` to plan.
    """
    cfg = net.cfg
    if history_features.shape != (proxies.shape[0], cfg.num_coefficients):
        raise ValueError(f"history_features must be ({proxies.shape[0]}, {cfg.num_coefficients}), "
                         f"got {tuple(history_features.shape)}")
    samples = sample_in_frustums(proxies, occupancy, candidate_world_T_cam, K, height, width,
                                 cfg.num_samples, cfg.occupancy_threshold, generator, max_depth)
    tokens = torch.cat([samples.points, samples.occupancy[..., None]], dim=-1)[None]
    centres = candidate_world_T_cam[None, :, :3, 3]
    valid = samples.valid[None]
    output = net(tokens, history_features[samples.indices][None], centres, valid)
    gains = coverage_gain(output.visibility, tokens[..., :3], centres, samples.volume[None],
                          cfg.tau, valid)
    return CandidateGains(gains=gains[0], visibility=output.visibility[0], samples=samples)
