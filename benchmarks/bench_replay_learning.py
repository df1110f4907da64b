"""How fast occupancy and coverage learn from a finished memory, measured on held-out trajectories.

    python benchmarks/bench_replay_learning.py runs/pd/memory.zarr --updates 300 --eval-every 50
    python benchmarks/bench_replay_learning.py runs/pd/memory.zarr --lr coverage=1e-3 --batch coverage=4
    python benchmarks/bench_replay_learning.py runs/pd/memory.zarr --weights weights/macarons-cpu.pt

The memory's trajectories are split: the newest `--holdout` trajectories of each explorer are
held out, the others are replayed with the learner's own losses (learner.replay, the run's
config.yaml beside the memory, augmentation included) by AdamW with the run's warm-up. Every
`--eval-every` updates the held-out steps are scored against their self-supervision targets
(what the explorers stored, never ground truth beyond what the run's track perceived):
- occupancy: MSE and AUROC of the predicted occupancy of the queries against their carved
  targets (as updated by the trajectory's last carving);
- coverage: the coverage loss and the Spearman correlation of the predicted gains of a step's
  cameras (the current camera and the frames captured on the way) against their counted
  gains, averaged over steps.
Networks start fresh plus the cube initialisation (seeded), or from --weights. One thread.
This is the lever search of "Learning that works (2/2)": learning rate, batch, warm-up, updates
per step, compared side by side on the same memory and held-out split.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch


def _overrides(values, defaults, cast):
    out = dict(defaults)
    for value in values:
        name, _, number = value.partition("=")
        if name not in out:
            sys.exit(f"{value!r}: expected NETWORK=VALUE with NETWORK in {sorted(out)}")
        out[name] = cast(number)
    return out


def _items(sampler, store, kind, views):
    from learner.replay import newest_occupancy_targets, with_arrays
    from memory_store.batch import item_count, item_index

    items = []
    for view in views:
        for i in range(item_count(sampler.kinds[kind], view.committed, store.settings.frames_per_step)):
            batch = sampler.read(kind, view.explorer_id, view.trajectory, item_index(sampler.kinds[kind], i))
            if kind == "occupancy":
                batch = with_arrays(batch, query_occupancy=newest_occupancy_targets(store, batch))
            items.append(batch)
    return items


def _evaluate(name, net, items, settings, seed):
    from evaluation.learning_metrics import auroc, spearman
    from learner.replay import coverage_item_gains, occupancy_item_inputs
    from models.coverage_net import coverage_loss

    net.eval()
    generator = torch.Generator().manual_seed(seed)
    losses, scores = [], []
    with torch.no_grad():
        if name == "occupancy":
            predicted, targets = [], []
            for batch in items:
                inputs = occupancy_item_inputs(batch, 0, settings)
                if inputs is None:
                    continue
                query, surface, features, target = inputs
                out = net(query[None], surface[None], torch.tensor([surface.shape[0]]), features[None])[0]
                predicted.append(out.numpy())
                targets.append(target.numpy())
            predicted, targets = np.concatenate(predicted), np.concatenate(targets)
            result = {"mse": float(np.mean((predicted - targets) ** 2)), "auroc": auroc(predicted, targets > 0.5)}
        else:
            for batch in items:
                target = np.asarray(batch.arrays["coverage_target"][0], dtype=np.float32)
                if not np.any(target > 0):                # all-zero targets: nothing to score
                    continue
                gains = coverage_item_gains(net, batch, 0, settings, generator)
                losses.append(float(coverage_loss(gains[None], torch.from_numpy(target)[None])))
                value = spearman(gains.numpy(), target)
                if np.isfinite(value):
                    scores.append(value)
            result = {"loss": float(np.mean(losses)), "spearman": float(np.mean(scores)) if scores else float("nan")}
    net.train()
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("memory")
    parser.add_argument("--config", default=None, help="the run's config.yaml (default: beside the memory)")
    parser.add_argument("--networks", nargs="+", default=["occupancy", "coverage"], choices=["occupancy", "coverage"])
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--eval-every", type=int, default=50)
    parser.add_argument("--holdout", type=int, default=1, help="newest trajectories of each explorer held out")
    parser.add_argument("--lr", action="append", default=[], metavar="NETWORK=LR")
    parser.add_argument("--batch", action="append", default=[], metavar="NETWORK=SIZE")
    parser.add_argument("--warmup", type=int, default=None, help="warm-up updates (default: the run's)")
    parser.add_argument("--no-augmentation", action="store_true")
    parser.add_argument("--weights", default=None, help="start from this weights file instead of fresh + cubes")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(f"command: python {' '.join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])}")
    torch.set_num_threads(1)

    from omegaconf import OmegaConf

    from learner.config import LearnerConfig
    from learner.learner import Learner
    from learner.replay import LOSSES, replay_settings, sampling_kinds
    from learner.schedule import make_optimiser
    from memory_store import MemorySampler, MemoryStore
    from models.config import ModelsConfig
    from scenes.config import ScenesConfig
    from workers.config import ExplorerConfig

    config_path = Path(args.config) if args.config else Path(args.memory).resolve().parent / "config.yaml"
    if not config_path.is_file():
        sys.exit(f"{config_path}: no config.yaml beside the memory; give --config")
    cfg = OmegaConf.to_container(OmegaConf.load(config_path), resolve=True)
    learner_config = LearnerConfig.from_cfg(cfg)
    models = ModelsConfig.from_cfg(cfg)
    augmentation = None if args.no_augmentation else learner_config.augmentation
    settings = replay_settings(ExplorerConfig.from_cfg(cfg), models, ScenesConfig.from_cfg(cfg).camera, augmentation)
    lr = _overrides(args.lr, learner_config.lr, float)
    batch_sizes = _overrides(args.batch, learner_config.batch, int)
    warmup = learner_config.warmup_steps if args.warmup is None else args.warmup

    store = MemoryStore.open(args.memory, read_only=True)
    sampler = MemorySampler(store, sampling_kinds(settings.sources), prefetch_depth=0)
    views = sorted(sampler.committed_views(), key=lambda v: (v.explorer_id, v.trajectory))
    held = set()
    for explorer in {v.explorer_id for v in views}:
        own = [v for v in views if v.explorer_id == explorer]
        held |= {(v.explorer_id, v.trajectory) for v in own[-args.holdout:]}
    train_views = [v for v in views if (v.explorer_id, v.trajectory) not in held]
    test_views = [v for v in views if (v.explorer_id, v.trajectory) in held]
    if not train_views or not test_views:
        sys.exit(f"{args.memory}: {len(views)} kept trajectories; need more than --holdout {args.holdout} per explorer")
    began = time.perf_counter()
    data = {name: (_items(sampler, store, name, train_views), _items(sampler, store, name, test_views))
            for name in args.networks}
    print(f"memory {args.memory}: trained on {len(train_views)} trajectories, held out {len(test_views)} "
          f"({', '.join(f'{n}: {len(a)} / {len(b)} steps' for n, (a, b) in data.items())}); "
          f"read in {time.perf_counter() - began:.0f} s")

    learner = Learner(replace(learner_config, initial_weights=None), settings, None, seed=args.seed)
    if args.weights:
        learner.start_from(args.weights)
        start = f"weights {args.weights}"
    else:
        learner.initialise()
        start = (f"fresh (seed {args.seed}) + cube initialisation "
                 f"({learner_config.initialisation.iterations} iterations)")
    print(f"start: {start}; lr {', '.join(f'{n} {lr[n]:g}' for n in args.networks)}; batch "
          f"{', '.join(f'{n} {batch_sizes[n]}' for n in args.networks)}; warm-up {warmup}; "
          f"augmentation {'off' if augmentation is None else 'on'}")
    rng = np.random.default_rng(args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    nets = {name: getattr(learner.networks, name) for name in args.networks}
    optimisers = {name: make_optimiser(nets[name], lr[name], learner_config.weight_decay, warmup)
                  for name in args.networks}
    header = ["update", "seconds"] + [f"{n} {k}" for n in args.networks
                                      for k in (("mse", "auroc") if n == "occupancy" else ("loss", "spearman"))]
    print("| " + " | ".join(header) + " |")
    print("|" + " --- |" * len(header))
    trained_s = 0.0

    def report(update):
        row = [str(update), f"{trained_s:.0f}"]
        for name in args.networks:
            result = _evaluate(name, nets[name], data[name][1], settings, args.seed + 1)
            row += [f"{value:.4f}" for value in result.values()]
        print("| " + " | ".join(row) + " |", flush=True)

    report(0)
    for update in range(1, args.updates + 1):
        tick = time.perf_counter()
        for name in args.networks:
            train = data[name][0]
            losses = [LOSSES[name](nets[name], train[int(i)], settings, generator)
                      for i in rng.integers(len(train), size=batch_sizes[name])]
            losses = [loss for loss in losses if loss is not None]
            if not losses:
                continue
            optimiser, scheduler = optimisers[name]
            optimiser.zero_grad(set_to_none=True)
            torch.stack(losses).mean().backward()
            optimiser.step()
            scheduler.step()
        trained_s += time.perf_counter() - tick
        if update % args.eval_every == 0 or update == args.updates:
            report(update)


if __name__ == "__main__":
    main()
