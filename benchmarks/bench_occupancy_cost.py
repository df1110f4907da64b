"""What the occupancy network's full evaluation costs per NBV step, and where the time goes.

    taskset -c 1 python benchmarks/bench_occupancy_cost.py --preset paper [--proxies 100000]
        [--queries 2048] [--surface 100000] [--threads 1]

Times one forward pass over `--queries` random proxies against a random surface cloud of
`--surface` points, the preset's network with fresh weights (the cost does not depend on the
weights), split into the kNN search of every scale (the network's own cdist + topk, beside a
scipy KD-tree that finds the same neighbour distances), the local set encoders, and the whole
forward; then scales them to `--proxies` (every part is linear in the number of proxies). The
local encoders' multiply-adds are counted from the config, so the printed GMAC/s is what this
CPU reaches on them, and "floor" is what the encoders alone cost per step at that rate.

Why a per-step cache of the outputs cannot cut this (issue "Beyond one machine", part 1b): the
network sees every input in the current camera's view space (paper appendix: "all surface
coverage gain predictions are made in the view space of the current camera pose"; the proxies,
the kNN offsets and the histories are rotated into it, docs/models.md), so each proxy's input
changes whenever the camera moves, i.e. every step, even where its neighbourhood in S_t and its
history did not.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402


def encoder_macs(k: int, width: int, layers: int) -> int:
    """Multiply-adds of one SetEncoder on one set of k vectors (models/occupancy_net.py):
    embedding 3 -> w -> w, then per layer qkv (3 w^2), attention (2 k w), output (w^2) and the
    feed-forward w -> 2w -> w (4 w^2), per token."""
    return k * (3 * width + width * width + layers * (8 * width * width + 2 * k * width))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--proxies", type=int, default=None, help="proxies per step (default: the preset's)")
    parser.add_argument("--queries", type=int, default=2048, help="proxies actually timed")
    parser.add_argument("--surface", type=int, default=None, help="surface points (default: the preset's cap)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from models.config import ModelsConfig
    from models.occupancy_net import OccupancyNet
    from models.point_sets import knn

    preset = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/preset/{args.preset}.yaml"), resolve=True)
    cfg = ModelsConfig.from_dict(preset["models"]).occupancy
    proxies = args.proxies or int(preset["explorer"]["proxies"])
    surface_size = args.surface or cfg.surface_points
    net = OccupancyNet(cfg).eval()
    generator = torch.Generator().manual_seed(0)
    query = torch.rand(1, args.queries, 3, generator=generator) * 2 - 1
    surface = torch.rand(1, surface_size, 3, generator=generator) * 2 - 1
    mask = torch.ones(1, surface_size, dtype=torch.bool)
    history = torch.rand(1, args.queries, cfg.history_features, generator=generator)

    with torch.no_grad():
        scales = net.surface_scales(surface, mask)
        net(query[:, :64], surface, mask, history[:, :64])                  # warm-up
        began = time.perf_counter()
        found = [knn(query, points, points_mask, cfg.k, cfg.knn_chunk) for points, points_mask in scales]
        knn_s = time.perf_counter() - began
        began = time.perf_counter()
        tree_distances = []
        for points, points_mask in scales:
            tree = cKDTree(points[0][points_mask[0]].numpy().astype(np.float64))
            tree_distances.append(tree.query(query[0].numpy().astype(np.float64), k=min(cfg.k, tree.n))[0])
        tree_s = time.perf_counter() - began
        for (offsets, hit), distances in zip(found, tree_distances):
            ours = np.sort(offsets[0].norm(dim=-1).masked_fill(~hit[0], np.inf).numpy(), axis=1)
            np.testing.assert_allclose(ours[:, :distances.shape[1]], np.sort(distances, axis=1), rtol=1e-4,
                                       atol=1e-5)
        began = time.perf_counter()
        for encoder, (offsets, hit) in zip(net.local, found):
            encoder(offsets, hit)
        encoders_s = time.perf_counter() - began
        began = time.perf_counter()
        net(query, surface, mask, history)
        forward_s = time.perf_counter() - began

    scale = proxies / args.queries
    macs = cfg.num_scales * encoder_macs(cfg.k, cfg.local_width, cfg.local_layers) * args.queries
    rate = macs / encoders_s / 1e9
    print(f"command: python benchmarks/bench_occupancy_cost.py {shlex.join(sys.argv[1:])}")
    print(f"preset {args.preset}: {proxies} proxies per step, surface {surface_size} points "
          f"(scales {[int(p.shape[1]) for p, _ in scales]}), k {cfg.k}, local width {cfg.local_width} x "
          f"{cfg.local_layers} layers, {torch.get_num_threads()} thread(s); timed on {args.queries} proxies, "
          f"scaled x{scale:.1f}")
    print("| part | s timed | s per step (scaled) | share of the forward |")
    print("| --- | --- | --- | --- |")
    for name, seconds in (("kNN, cdist + topk (the network's)", knn_s), ("kNN, scipy KD-tree (same distances)", tree_s),
                          ("local set encoders", encoders_s), ("whole forward", forward_s)):
        print(f"| {name} | {seconds:.3f} | {seconds * scale:.1f} | {seconds / forward_s:.2f} |")
    print(f"local encoders: {macs * scale / 1e12:.2f} T multiply-adds per step, {rate:.1f} GMAC/s here; "
          f"floor of the encoders alone at this rate: {macs * scale / (rate * 1e9):.1f} s per step")


if __name__ == "__main__":
    main()
