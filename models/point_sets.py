"""Point-set helpers for the occupancy network: masks, order-free subsampling, kNN.

Everything is batched over a leading B and has no Python loop over points.
Subsampling picks points by a fixed pseudo-random hash of their coordinates,
so the result (a uniform random subset) does not depend on the order in which
the points are stored: the occupancy network is order invariant by design.
"""

from __future__ import annotations

import torch


def as_point_mask(surface_mask: torch.Tensor, num_points: int) -> torch.Tensor:
    """(B, S) bool from either a (B, S) bool mask or (B,) integer counts (first n valid)."""
    if surface_mask.dtype == torch.bool:
        if surface_mask.dim() != 2 or surface_mask.shape[1] != num_points:
            raise ValueError(f"surface_mask must be (B, {num_points}) bool, "
                             f"got {tuple(surface_mask.shape)}")
        return surface_mask
    if surface_mask.dim() != 1 or surface_mask.is_floating_point():
        raise ValueError("surface_mask must be (B, S) bool or (B,) integer counts, "
                         f"got {surface_mask.dtype} {tuple(surface_mask.shape)}")
    if (surface_mask < 0).any() or (surface_mask > num_points).any():
        raise ValueError(f"surface counts must lie in [0, {num_points}], got {surface_mask}")
    return torch.arange(num_points, device=surface_mask.device)[None] < surface_mask[:, None]


def coordinate_hash(points: torch.Tensor, seed: int = 0) -> torch.Tensor:
    """A deterministic value in [0, 1) per point (..., 3), uniform-looking over points."""
    generator = torch.Generator().manual_seed(seed)
    direction = torch.randn(3, generator=generator, dtype=torch.float64) * 97.0
    phase = (points.to(torch.float64) @ direction.to(points.device))
    return torch.frac(torch.sin(phase) * 43758.5453).abs()


def hash_subsample(points: torch.Tensor, mask: torch.Tensor, fraction_denominator: int,
                   capacity: int | None = None, seed: int = 0):
    """A uniform random subset of each cloud, independent of point order.

    points (B, S, 3), mask (B, S) bool. Keeps ceil(n_valid / fraction_denominator)
    valid points per cloud (or at most ``capacity`` when given).
    Returns ``(points (B, S', 3), mask (B, S') bool)`` with S' = the largest kept count.
    """
    batch, size, _ = points.shape
    valid_counts = mask.sum(dim=1)
    keep = torch.div(valid_counts + fraction_denominator - 1, fraction_denominator,
                     rounding_mode="floor")
    if capacity is not None:
        keep = keep.clamp_max(capacity)
    width = max(int(keep.max()) if batch else 0, 1)
    width = min(width, size)
    score = torch.where(mask, coordinate_hash(points, seed), torch.full(mask.shape, 2.0,
                        dtype=torch.float64, device=points.device))
    order = score.topk(width, dim=1, largest=False).indices
    chosen = torch.gather(points, 1, order[..., None].expand(batch, width, 3))
    kept_mask = torch.arange(width, device=points.device)[None] < keep[:, None]
    return chosen, kept_mask


def knn(queries: torch.Tensor, points: torch.Tensor, mask: torch.Tensor, k: int,
        chunk: int = 4096):
    """The k nearest valid points of each query.

    queries (B, Q, 3); points (B, S, 3); mask (B, S) bool.
    Returns ``(offsets (B, Q, k, 3) = query - neighbour, found (B, Q, k) bool)``;
    slots beyond the number of valid points have found False and offset 0.
    Queries are processed ``chunk`` at a time (cdist + topk) to bound memory.
    Coordinates must be far below 1e5 in magnitude (normalised units are ~1).
    """
    batch, num_queries, _ = queries.shape
    size = points.shape[1]
    take = min(k, size)
    # Moving invalid points far away is cheaper than masking every distance
    # matrix; their distance then marks them as not found.
    far = 1e6
    placed = torch.where(mask[..., None], points, torch.full_like(points, far))
    offsets, found = [], []
    for start in range(0, num_queries, chunk):
        block = queries[:, start:start + chunk]
        distance = torch.cdist(block, placed)
        nearest, index = distance.topk(take, dim=2, largest=False, sorted=False)
        flat_index = index + (torch.arange(batch, device=points.device) * size)[:, None, None]
        neighbours = points.reshape(-1, 3)[flat_index]
        hit = nearest < 0.5 * far
        offset = torch.where(hit[..., None], block[:, :, None] - neighbours,
                             torch.zeros_like(neighbours))
        offsets.append(offset)
        found.append(hit)
    offsets = torch.cat(offsets, dim=1)
    found = torch.cat(found, dim=1)
    if take < k:
        pad = k - take
        offsets = torch.cat([offsets, offsets.new_zeros(batch, num_queries, pad, 3)], dim=2)
        found = torch.cat([found, found.new_zeros(batch, num_queries, pad)], dim=2)
    return offsets, found


def knn_tree(queries: torch.Tensor, points: torch.Tensor, mask: torch.Tensor, k: int):
    """knn for CPU tensors by a KD-tree per cloud (scipy): the same (offsets, found) as knn up
    to the order of each query's neighbours (which the set encoders do not see) and ties.

    On a CPU core cdist + topk costs O(Q S) per scale and was half the occupancy forward of the
    cpu preset; the tree is O((Q + S) log S). No gradient flows through the neighbour search
    in either (offsets are inputs to the networks)."""
    import numpy as np
    from scipy.spatial import cKDTree

    if queries.device.type != "cpu":
        raise ValueError(f"knn_tree runs on CPU tensors, got {queries.device}")
    batch, num_queries, _ = queries.shape
    take = min(k, points.shape[1])
    offsets = queries.new_zeros(batch, num_queries, k, 3)
    found = torch.zeros(batch, num_queries, k, dtype=torch.bool)
    for b in range(batch):
        valid = points[b][mask[b]]
        count = min(take, valid.shape[0])
        if count == 0 or num_queries == 0:
            continue
        tree = cKDTree(valid.detach().numpy().astype(np.float64))
        _, index = tree.query(queries[b].detach().numpy().astype(np.float64), k=count)
        index = torch.from_numpy(np.asarray(index, dtype=np.int64).reshape(num_queries, count))
        offsets[b, :, :count] = queries[b][:, None] - valid[index]
        found[b, :, :count] = True
    return offsets, found
