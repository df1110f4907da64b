"""Volume occupancy network: sigma(q) in [0, 1] for query points q.

Inputs are in the current camera's view space divided by the scene scale.
Per query: at each of ``num_scales`` scales of the surface cloud (the cloud capped
at ``surface_points``, then order-free random subsets 1/downsample, 1/downsample^2, ...), the
offsets to its k nearest surface points go through self-attention and a
max-pool; a global feature of the cloud (self-attention + max-pool over
``global_points`` random surface points); an embedding of the point; an
embedding of its camera-history feature; an MLP head ending in a sigmoid.
"""

from __future__ import annotations

import torch
from torch import nn

from .blocks import TransformerLayer, initialise
from .config import OccupancyNetConfig
from .point_sets import as_point_mask, hash_subsample, knn, knn_tree


def masked_max(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Max over the set axis of x (..., T, F) where mask (..., T) holds; 0 for empty sets."""
    filled = x.masked_fill(~mask[..., None], torch.finfo(x.dtype).min)
    pooled = filled.max(dim=-2).values
    return torch.where(mask.any(dim=-1)[..., None], pooled, torch.zeros_like(pooled))


class SetEncoder(nn.Module):
    """Embed 3D vectors, self-attention over the set, masked max-pool."""

    def __init__(self, width: int, heads: int, layers: int):
        super().__init__()
        self.embed = nn.Sequential(nn.Linear(3, width), nn.ReLU(inplace=True),
                                   nn.Linear(width, width))
        self.layers = nn.ModuleList(TransformerLayer(width, heads, 2 * width)
                                    for _ in range(layers))
        self.norm = nn.LayerNorm(width)

    def forward(self, vectors: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """vectors (..., T, 3), mask (..., T) -> (..., width)."""
        x = self.embed(vectors)
        for layer in self.layers:
            x = layer(x, mask)
        return masked_max(self.norm(x), mask)


class OccupancyNet(nn.Module):
    def __init__(self, cfg: OccupancyNetConfig):
        super().__init__()
        self.cfg = cfg
        self.local = nn.ModuleList(SetEncoder(cfg.local_width, cfg.local_heads, cfg.local_layers)
                                   for _ in range(cfg.num_scales))
        self.global_encoder = SetEncoder(cfg.global_width, cfg.local_heads, 1)
        self.point = nn.Sequential(nn.Linear(3, cfg.point_width), nn.ReLU(inplace=True))
        self.history = nn.Sequential(nn.Linear(cfg.history_features, cfg.history_width),
                                     nn.ReLU(inplace=True))
        features = (cfg.num_scales * cfg.local_width + cfg.global_width + cfg.point_width
                    + cfg.history_width)
        head = []
        for _ in range(cfg.head_layers - 1):
            head += [nn.Linear(features, cfg.head_width), nn.ReLU(inplace=True)]
            features = cfg.head_width
        head.append(nn.Linear(features, 1))
        self.head = nn.Sequential(*head)
        initialise(self)

    def surface_scales(self, surface: torch.Tensor, mask: torch.Tensor):
        """The clouds of every scale: list of (points (B, S_s, 3), mask (B, S_s))."""
        finest = hash_subsample(surface, mask, 1, capacity=self.cfg.surface_points, seed=0)
        scales = [finest]
        for scale in range(1, self.cfg.num_scales):
            scales.append(hash_subsample(*finest, self.cfg.downsample ** scale, seed=scale))
        return scales

    def forward(self, query: torch.Tensor, surface: torch.Tensor, surface_mask: torch.Tensor,
                history_features: torch.Tensor) -> torch.Tensor:
        """query (B, Q, 3); surface (B, S, 3); surface_mask (B, S) bool or (B,) counts;
        history_features (B, Q, history_features). Returns occupancy (B, Q) in [0, 1]."""
        cfg = self.cfg
        if query.dim() != 3 or query.shape[-1] != 3:
            raise ValueError(f"query must be (B, Q, 3), got {tuple(query.shape)}")
        if surface.dim() != 3 or surface.shape[0] != query.shape[0] or surface.shape[-1] != 3:
            raise ValueError(f"surface must be (B, S, 3), got {tuple(surface.shape)}")
        if history_features.shape != (*query.shape[:2], cfg.history_features):
            raise ValueError(f"history_features must be {(*query.shape[:2], cfg.history_features)}"
                             f", got {tuple(history_features.shape)}")
        mask = as_point_mask(surface_mask, surface.shape[1])
        if surface.shape[1] == 0:
            # No surface yet (first step): one padding point keeps every set non-empty in shape.
            surface = surface.new_zeros(surface.shape[0], 1, 3)
            mask = torch.zeros(surface.shape[0], 1, dtype=torch.bool, device=surface.device)
        scales = self.surface_scales(surface, mask)
        cloud, cloud_mask = hash_subsample(surface, mask, 1, capacity=cfg.global_points,
                                           seed=cfg.num_scales)
        global_feature = self.global_encoder(cloud, cloud_mask)               # (B, G)
        # knn "tree" on CPU: one KD-tree per scale finds every query's neighbours, the same ones
        # as cdist + topk (a chunk at a time) but in another order, which moves the outputs by
        # float rounding and can flip a planner's close call: "cdist" stays the default so that
        # the shipped table (docs/weights.md) is reproduced decision for decision.
        neighbours = ([knn_tree(query, points, points_mask, cfg.k) for points, points_mask in scales]
                      if cfg.knn == "tree" and query.device.type == "cpu" else None)
        # Queries go through the local pipeline a chunk at a time, which bounds
        # the (chunk, k, width) activations at inference over all proxies.
        outputs = []
        for start in range(0, query.shape[1], cfg.knn_chunk):
            block = query[:, start:start + cfg.knn_chunk]
            parts = []
            for scale, (encoder, (points, points_mask)) in enumerate(zip(self.local, scales)):
                if neighbours is not None:
                    offsets, found = (part[:, start:start + cfg.knn_chunk] for part in neighbours[scale])
                else:
                    offsets, found = knn(block, points, points_mask, cfg.k, cfg.knn_chunk)
                parts.append(encoder(offsets, found))
            parts.append(global_feature[:, None].expand(-1, block.shape[1], -1))
            parts.append(self.point(block))
            parts.append(self.history(history_features[:, start:start + cfg.knn_chunk]))
            outputs.append(self.head(torch.cat(parts, dim=-1)).squeeze(-1))
        return torch.sigmoid(torch.cat(outputs, dim=1))
