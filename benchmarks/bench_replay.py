"""Distinct items in 100 replay batches of a real memory, against uniform sampling.

    python benchmarks/bench_replay.py runs/try/memory.zarr
    python benchmarks/bench_replay.py runs/try/memory.zarr --batches 100 --seeds 0 1 2
    python benchmarks/bench_replay.py some/memory.zarr --preset cpu --batch depth=4
    python benchmarks/bench_replay.py runs/try/memory.zarr --latency 40 --updates 3

The sampling kinds are the learner's (learner.replay.sampling_kinds) and the batch sizes and
depth sources come from the run's config.yaml beside the memory (or --preset's); --batch
overrides a size. Each batch is the newest committed item of each explorer plus `batch`
uniform draws with replacement over the N items of the kind, read by the learner's
MemorySampler (no prefetch). With k = batches x batch uniform draws:
- uniform only: expected distinct N (1 - (1 - 1/N)^k), standard deviation from the occupancy
  law (the count of items never drawn);
- with the newest: the E newest items of a memory nobody writes to are the same in every
  batch, so the expected distinct count is E + (N - E)(1 - (1 - 1/N)^k).
--latency B also times B calls of sample() per kind as the learner makes them: prefetching
(memory.prefetch_depth of the config), a 50 ms update between calls; the newest items are
read in the call (from the commit tables, the item itself only after a new commit).
--updates U also times U learner updates per network (the run's config, fresh weights, one
torch thread) on whole batches and, side by side, on the uniform draws alone (the batch
size the learner trained on while the newest took the draws' places).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def expected_distinct(n_items: int, draws: int, newest: int = 0) -> tuple[float, float]:
    """(mean, standard deviation) of the distinct items among `newest` fixed items plus `draws`
    uniform draws with replacement over all n_items: the newest always count, each of the
    other M = n_items - newest is missed with probability q1 = (1 - 1/N)^k, a pair of them with
    q2 = (1 - 2/N)^k, so Var = M(M-1) q2 + M q1 - (M q1)^2."""
    others = n_items - newest
    q1 = (1 - 1 / n_items) ** draws
    q2 = (1 - 2 / n_items) ** draws if n_items > 1 else 0.0
    variance = others * (others - 1) * q2 + others * q1 - (others * q1) ** 2
    return newest + others * (1 - q1), float(np.sqrt(max(variance, 0.0)))


def _settings(args) -> tuple[dict, int, int, dict]:
    """(batch size per network, depth sources, prefetch depth, whole config) of the run."""
    from omegaconf import OmegaConf

    if args.preset is None:
        config_path = Path(args.config) if args.config else Path(args.memory).resolve().parent / "config.yaml"
        if not config_path.is_file():
            sys.exit(f"{config_path}: no config.yaml beside the memory; give --config or --preset")
        cfg = OmegaConf.to_container(OmegaConf.load(config_path), resolve=True)
    else:
        from hydra import compose, initialize_config_dir

        conf = str(Path(__file__).resolve().parents[1] / "conf")
        with initialize_config_dir(config_dir=conf, version_base=None):
            cfg = OmegaConf.to_container(compose("config", overrides=[f"preset={args.preset}"]), resolve=True)
    batch = {name: int(size) for name, size in cfg["learner"]["batch"].items()}
    for override in args.batch:
        name, _, size = override.partition("=")
        if name not in batch or not size.isdigit() or int(size) < 1:
            sys.exit(f"--batch {override!r}: expected NETWORK=SIZE with NETWORK in {sorted(batch)} and SIZE >= 1")
        batch[name] = int(size)
    return batch, int(cfg["models"]["depth"]["num_sources"]), int(cfg["memory"]["prefetch_depth"]), cfg


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("memory", help="a memory.zarr folder (or URL)")
    parser.add_argument("--batches", type=int, default=100)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--config", default=None, help="the run's config.yaml (default: beside the memory)")
    parser.add_argument("--preset", default=None, help="take batch sizes from this preset instead")
    parser.add_argument("--batch", action="append", default=[], metavar="NETWORK=SIZE")
    parser.add_argument("--latency", type=int, default=0, metavar="B", help="also time B prefetched sample() calls")
    parser.add_argument("--updates", type=int, default=0, metavar="U", help="also time U learner updates per network")
    args = parser.parse_args(argv)
    print(f"command: python {' '.join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])}")

    from learner.replay import sampling_kinds
    from memory_store import MemorySampler, MemoryStore
    from memory_store.batch import item_count, newest_items

    batch, sources, prefetch_depth, cfg = _settings(args)
    store = MemoryStore.open(args.memory, read_only=True)
    kinds = sampling_kinds(sources)
    n = store.settings.frames_per_step
    probe = MemorySampler(store, kinds, prefetch_depth=0)
    views = probe.committed_views()
    print(f"memory {args.memory}: {len({v.explorer_id for v in views})} explorers, {len(views)} kept trajectories, "
          f"{sum(v.committed for v in views)} committed steps, {n} frames per step; {args.batches} batches per kind, "
          f"seeds {args.seeds}")
    print("| kind | batch | items N | newest E | uniform draws k | distinct, uniform draws | "
          "expected N(1-(1-1/N)^k) +- sd | distinct, whole batches | expected E+(N-E)(1-(1-1/N)^k) +- sd |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, kind in kinds.items():
        items = sum(item_count(kind, v.committed, n) for v in views)
        newest = len(newest_items(kind, views, n))
        draws = args.batches * batch[name]
        uniform_counts, total_counts = [], []
        for seed in args.seeds:
            sampler = MemorySampler(store, kinds, seed=seed, prefetch_depth=0)
            uniform, everything = set(), set()
            for _ in range(args.batches):
                got = sampler.sample(name, batch[name])
                index = got.ids.frame if kind.mode == "window" else got.ids.step
                keys = list(zip(got.ids.explorer_id.tolist(), got.ids.trajectory.tolist(), index.tolist()))
                uniform |= {k for k, nw in zip(keys, got.ids.newest) if not nw}
                everything |= set(keys)
            uniform_counts.append(len(uniform))
            total_counts.append(len(everything))
        mean_uniform, sd_uniform = expected_distinct(items, draws)
        mean_total, sd_total = expected_distinct(items, draws, newest)
        print(f"| {name} | {batch[name]} | {items} | {newest} | {draws} | {_mean(uniform_counts)} | "
              f"{mean_uniform:.1f} +- {sd_uniform:.1f} | {_mean(total_counts)} | {mean_total:.1f} +- {sd_total:.1f} |")
    if args.latency:
        print(f"\nms per sample() call, prefetch_depth {prefetch_depth}, 50 ms between calls, {args.latency} calls:")
        for name in kinds:
            waits = []
            with MemorySampler(store, kinds, seed=0, prefetch_depth=prefetch_depth) as sampler:
                sampler.sample(name, batch[name])
                for _ in range(args.latency):
                    time.sleep(0.05)
                    began = time.perf_counter()
                    sampler.sample(name, batch[name])
                    waits.append(1e3 * (time.perf_counter() - began))
            print(f"  {name:10s} batch {batch[name]}: median {np.median(waits):.2f} p90 {np.percentile(waits, 90):.2f} "
                  f"max {np.max(waits):.2f}")
    if args.updates:
        time_updates(store, kinds, cfg, batch, args.updates)


def time_updates(store, kinds, cfg: dict, batch: dict, updates: int) -> None:
    """Seconds per learner update with the newest added, and with uniform draws alone."""
    import torch

    from learner.config import LearnerConfig
    from learner.learner import Learner
    from learner.replay import replay_settings
    from memory_store import MemorySampler
    from models.config import ModelsConfig
    from scenes.config import CameraConfig
    from workers.config import ExplorerConfig

    torch.set_num_threads(1)
    config = LearnerConfig.from_cfg({**cfg, "learner": {**cfg["learner"], "batch": batch}})
    settings = replay_settings(ExplorerConfig.from_cfg(cfg), ModelsConfig.from_cfg(cfg),
                               CameraConfig.from_dict(cfg["camera"]), config.augmentation)
    print(f"\nseconds per learner update ({updates} per network after one warm-up, one torch thread):")
    print("| network | items, whole batch | s per update | items, uniform draws only | s per update | ratio |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name in kinds:
        row = []
        for with_newest in (True, False):
            sampler = MemorySampler(store, kinds, seed=0, prefetch_depth=0, with_newest=with_newest)
            learner = Learner(config, settings, sampler, seed=0)
            first = learner.update(name)
            seconds = [learner.update(name).seconds for _ in range(updates)]
            row.append((len(first.items.explorer_id), float(np.median(seconds))))
        (whole, t_whole), (alone, t_alone) = row
        print(f"| {name} | {whole} | {t_whole:.3f} | {alone} | {t_alone:.3f} | {t_whole / t_alone:.2f} |")


def _mean(values: list[int]) -> str:
    return str(values[0]) if len(values) == 1 else f"{np.mean(values):.1f} ({min(values)}-{max(values)})"


if __name__ == "__main__":
    main()
