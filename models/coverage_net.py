"""Surface coverage gain network and the coverage-gain estimate G_t(c).

Everything is in the current camera's view space divided by the scene scale.
For each candidate camera c, N points p_j drawn in its frustum (see
coverage_sampling) become tokens [x, y, z, occupancy, c - p_j (the camera
pose fed to the transformer, paper), camera-history feature]; self-attention
across the tokens of one camera models occlusions; each token outputs
spherical-harmonic coefficients of a visibility function, evaluated in the
direction from p_j to c: g(c; p_j) = sigmoid(sum_lm coeff_lm Y_lm(dir)).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .blocks import TransformerLayer, initialise
from .config import CoverageNetConfig
from .harmonics import spherical_harmonics


@dataclass(frozen=True)
class CoverageOutput:
    """coefficients: (B, C, N, n_sh); visibility: (B, C, N) in [0, 1]."""

    coefficients: torch.Tensor
    visibility: torch.Tensor


class CoverageNet(nn.Module):
    def __init__(self, cfg: CoverageNetConfig):
        super().__init__()
        self.cfg = cfg
        n_sh = cfg.num_coefficients
        self.embed = nn.Sequential(nn.Linear(7 + n_sh, cfg.width), nn.ReLU(inplace=True),
                                   nn.Linear(cfg.width, cfg.width))
        self.layers = nn.ModuleList(TransformerLayer(cfg.width, cfg.heads, cfg.ffn_width)
                                    for _ in range(cfg.layers))
        self.norm = nn.LayerNorm(cfg.width)
        self.coefficients = nn.Linear(cfg.width, n_sh)
        initialise(self)

    def forward(self, tokens: torch.Tensor, history: torch.Tensor, camera_centres: torch.Tensor,
                valid: torch.Tensor | None = None) -> CoverageOutput:
        """tokens (B, C, N, 4) = [x, y, z, occupancy]; history (B, C, N, n_sh);
        camera_centres (B, C, 3); valid (B, C, N) bool or None (all real)."""
        n_sh = self.cfg.num_coefficients
        if tokens.dim() != 4 or tokens.shape[-1] != 4:
            raise ValueError(f"tokens must be (B, C, N, 4), got {tuple(tokens.shape)}")
        if history.shape != (*tokens.shape[:3], n_sh):
            raise ValueError(f"history must be {(*tokens.shape[:3], n_sh)}, "
                             f"got {tuple(history.shape)}")
        if camera_centres.shape != (*tokens.shape[:2], 3):
            raise ValueError(f"camera_centres must be {(*tokens.shape[:2], 3)}, "
                             f"got {tuple(camera_centres.shape)}")
        to_camera = camera_centres[:, :, None, :] - tokens[..., :3]
        x = self.embed(torch.cat([tokens, to_camera, history], dim=-1))
        for layer in self.layers:
            x = layer(x, valid)
        coefficients = self.coefficients(self.norm(x))
        basis = spherical_harmonics(to_camera, self.cfg.sh_degrees)
        visibility = torch.sigmoid((coefficients * basis).sum(dim=-1))
        return CoverageOutput(coefficients=coefficients, visibility=visibility)


def distance_weight(distance: torch.Tensor, tau: float) -> torch.Tensor:
    """l(c; p) = 1 if d <= tau else (tau / d)^2 (REFERENCE: 1/d^2 normalised at tau)."""
    return torch.where(distance <= tau, torch.ones_like(distance),
                       (tau / distance.clamp_min(1e-12)) ** 2)


def coverage_gain(visibility: torch.Tensor, points: torch.Tensor, camera_centres: torch.Tensor,
                  volume: torch.Tensor, tau: float,
                  valid: torch.Tensor | None = None) -> torch.Tensor:
    """G (B, C) = V_c * mean_j g(c; p_j) * l(c; p_j) over the valid draws.

    visibility (B, C, N); points (B, C, N, 3); camera_centres (B, C, 3);
    volume (B, C); valid (B, C, N) bool or None. A camera without valid draws
    gets G = 0.
    """
    distance = (camera_centres[:, :, None, :] - points).norm(dim=-1)
    terms = visibility * distance_weight(distance, tau)
    if valid is None:
        mean = terms.mean(dim=-1)
    else:
        weight = valid.to(terms.dtype)
        mean = (terms * weight).sum(dim=-1) / weight.sum(dim=-1).clamp_min(1.0)
    return volume * mean


def coverage_loss(predicted: torch.Tensor, target: torch.Tensor, eps: float = 1e-8):
    """Mean over steps and cameras of |pred / mean(pred) - target / mean(target)|.

    predicted, target: (B, C) non-negative gains of the C cameras of each of B
    steps (the current camera, with target 0, included). Where a step's mean
    is 0 every value of that step is 0, and dividing by max(mean, eps) keeps
    it 0: an all-zero target then asks for an all-zero prediction, loss =
    mean |pred| / max(mean pred, eps), i.e. 1 for any non-zero prediction.
    """
    if predicted.shape != target.shape or predicted.dim() != 2:
        raise ValueError(f"predicted and target must both be (B, C), got "
                         f"{tuple(predicted.shape)} and {tuple(target.shape)}")
    pred_norm = predicted / predicted.mean(dim=1, keepdim=True).clamp_min(eps)
    target_norm = target / target.mean(dim=1, keepdim=True).clamp_min(eps)
    return (pred_norm - target_norm).abs().mean()
