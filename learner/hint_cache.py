"""The Depth Hints of stored windows, swept once per window instead of at every replay.

The sweep (models.depth_hints.plane_sweep_hint) reads only a window's stored frames and poses,
never the network, yet it cost as much as the network's forward and backward together at the
cpu preset, and each window is replayed several times (benchmarks/bench_depth_update.py). The
cache keeps each window's hint from its first replay on, on the CPU, as the winning plane's
index (one byte per pixel up to 256 planes: the hint depth is always one of the planes) and the
winner's float32 error, so a hint served from the cache is the sweep's, bit for bit.

A window is known by (explorer, slot, generation, trajectory, target frame) as the sampler read
it (memory_store.BatchIds). The slot's generation is bumped before a newer trajectory writes
anything into it, and a read is accepted only if the generation did not change while it was
read, so the frames of a key never change: an overwritten slot shows a new generation, misses,
and its older generations' hints are dropped when the new one is first seen. The cache holds at
most `max_bytes`, least recently used windows dropped first.

What the cache sweeps is the window as stored: unmirrored, colours as rendered. The replay
mirrors a hint with its item (learner.replay.depth_replay_loss flips it; the relation is exact
up to float rounding, tests/learner/test_hint_cache.py) and compares it with the loss's
photometric error on the stored colours, which colour jitter never reaches (jitter changes only
what the network sees).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import torch

from memory_store.batch import Batch
from models.config import DepthNetConfig
from models.cost_volume import plane_depths
from models.depth_hints import plane_sweep_hint


def window_tensors(rgb: np.ndarray, world_T_cam: np.ndarray, device=None) -> tuple[torch.Tensor, torch.Tensor]:
    """(frames (n, 3, H, W) float in [0, 1], poses (n, 4, 4) float32) of one stored window
    (rgb (n, H, W, 3) uint8, world_T_cam (n, 4, 4)), on `device`: the one conversion replay and
    cache share, so that both sweep the same numbers."""
    frames = torch.from_numpy(np.ascontiguousarray(rgb)).to(device).permute(0, 3, 1, 2).float() / 255.0
    poses = torch.from_numpy(np.asarray(world_T_cam, dtype=np.float64).astype(np.float32)).to(device)
    return frames, poses


def window_sweep(frames: torch.Tensor, poses: torch.Tensor, K: torch.Tensor, sources: int,
                 cfg: DepthNetConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """The Depth Hints of B windows: frames (B, m + 2, 3, H, W) and poses (B, m + 2, 4, 4), the
    target at index m, swept against the m previous and the next frame (the loss's sources);
    K (B, 3, 3). Returns plane_sweep_hint's (depth (B, 1, H, W), error (B, H, W))."""
    m = sources
    loss_sources = torch.cat([frames[:, :m], frames[:, m + 1:]], dim=1)
    loss_poses = torch.cat([poses[:, :m], poses[:, m + 1:]], dim=1)
    depths = plane_depths(cfg.d_min, cfg.d_max, cfg.hint_planes, device=frames.device, spacing="log")
    return plane_sweep_hint(frames[:, m], loss_sources, poses[:, m], loss_poses, K, depths, cfg.ssim_weight,
                            cfg.hint_window)


class HintCache:
    """Depth Hints of replayed windows by memory item (see the module's docstring).

    cfg: the depth network's config (its hint_* keys, d_min, d_max, ssim_weight); K (3, 3) of
    the stored frames; sources: m; max_bytes: the most the cached hints may hold (> 0).
    misses counts the windows swept, hits the draws served without a sweep.
    """

    def __init__(self, cfg: DepthNetConfig, K: np.ndarray, sources: int, max_bytes: int):
        if not cfg.hint_planes:
            raise ValueError("a hint cache needs models.depth.hint_planes > 0")
        if max_bytes <= 0:
            raise ValueError(f"max_bytes must be > 0, got {max_bytes}")
        self.cfg, self.sources, self.max_bytes = cfg, int(sources), int(max_bytes)
        self.K = torch.from_numpy(np.asarray(K, dtype=np.float32))
        self.planes = plane_depths(cfg.d_min, cfg.d_max, cfg.hint_planes, spacing="log")
        self._index_dtype = torch.uint8 if cfg.hint_planes <= 256 else torch.int16
        self._entries: OrderedDict[tuple, tuple[torch.Tensor, torch.Tensor]] = OrderedDict()
        self._generation: dict[tuple[int, int], int] = {}
        self.bytes = 0
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def hints(self, batch: Batch, device=None) -> tuple[torch.Tensor, torch.Tensor]:
        """(depth (B, 1, H, W), error (B, H, W)) on `device`: the hints of the batch's windows as
        stored (the sweep of window_sweep), those not cached swept together and kept."""
        ids = batch.ids
        keys = [(int(ids.explorer_id[i]), int(ids.slot[i]), int(ids.generation[i]), int(ids.trajectory[i]),
                 int(ids.frame[i])) for i in range(batch.size)]
        found = [self._get(key) for key in keys]
        # A window drawn twice into one batch (newest and uniform draws) is swept once.
        first: dict[tuple, int] = {}
        for i, (key, entry) in enumerate(zip(keys, found)):
            if entry is None:
                first.setdefault(key, i)
        missing = list(first.values())
        self.misses += len(missing)
        self.hits += batch.size - len(missing)
        if missing:
            rgb, poses = batch.arrays["rgb"], batch.arrays["world_T_cam"]
            windows = [window_tensors(rgb[i], poses[i], device) for i in missing]
            frames, world_T_cams = torch.stack([w[0] for w in windows]), torch.stack([w[1] for w in windows])
            K = self.K.to(device).expand(len(missing), 3, 3)
            depth, error = window_sweep(frames, world_T_cams, K, self.sources, self.cfg)
            swept = {keys[i]: self._put(keys[i], depth[row, 0], error[row]) for row, i in enumerate(missing)}
            found = [swept[key] if entry is None else entry for key, entry in zip(keys, found)]
        depths = torch.stack([self.planes[index.long()] for index, _ in found]).to(device)[:, None]
        errors = torch.stack([error for _, error in found]).to(device)
        return depths, errors

    def _get(self, key: tuple):
        entry = self._entries.get(key)
        if entry is not None:
            self._entries.move_to_end(key)
        return entry

    def _put(self, key: tuple, depth: torch.Tensor, error: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        depth, error = depth.cpu(), error.cpu().clone()
        index = torch.searchsorted(self.planes, depth.contiguous())
        index = index.clamp_max(len(self.planes) - 1)
        if not torch.equal(self.planes[index], depth):
            raise ValueError("a Depth Hints sweep returned a depth that is none of its planes "
                             "(non-finite frames or poses in the window?)")
        entry = (index.to(self._index_dtype), error)
        explorer, slot, generation = key[:3]
        newest = self._generation.get((explorer, slot))
        if newest is not None and generation < newest:
            return entry          # read before the slot was overwritten: right, but not worth keeping
        if newest is None or generation > newest:
            self._generation[(explorer, slot)] = generation
            for stale in [k for k in self._entries if k[:2] == (explorer, slot) and k[2] < generation]:
                self._drop(stale)
        self._entries[key] = entry
        self.bytes += _size(entry)
        while self.bytes > self.max_bytes and self._entries:
            self._drop(next(iter(self._entries)))
        return entry

    def _drop(self, key: tuple) -> None:
        self.bytes -= _size(self._entries.pop(key))


def _size(entry: tuple[torch.Tensor, torch.Tensor]) -> int:
    return sum(t.numel() * t.element_size() for t in entry)
