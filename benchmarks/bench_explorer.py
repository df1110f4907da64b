"""Seconds per NBV step of the explorer (inference only, no learner), split by phase.

Runs one trajectory per configuration, side by side in one process, with freshly
initialised networks and the RGB-only (depth network) path, no memory writer
(memory building = carving margins, queries, record assembly). Run it on one core:

    taskset -c 1 python benchmarks/bench_explorer.py --preset cpu --steps 10 \
        --depth network ground_truth --proxies 5000 10000
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

PHASES = ("render", "depth", "carving", "occupancy", "coverage", "memory")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--proxies", type=int, nargs="+", default=[None])
    parser.add_argument("--surface-points", type=int, nargs="+", default=[None],
                        help="models.occupancy.surface_points (cap of S'_t fed to the network)")
    parser.add_argument("--scene", default="castle:0")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--depth", choices=["network", "ground_truth"], nargs="+", default=["network"],
                        help="ground_truth gives realistic surface sizes (untrained depth collapses to d_min)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from models.config import ModelsConfig
    from scenes.config import ScenesConfig
    from scenes.scene import load_scenes
    from workers.config import ExplorerConfig
    from workers.explorer import Explorer
    from models.networks import Networks

    preset = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/preset/{args.preset}.yaml"), resolve=True)
    margin = OmegaConf.to_container(OmegaConf.load(ROOT / "conf/margin/arctan.yaml"))
    family, seed = args.scene.split(":")
    began = time.perf_counter()
    scene = load_scenes(ScenesConfig.from_dict({"procedural": [{"family": family, "seed": int(seed)}]},
                                               preset["camera"]))[0]
    print(f"scene {scene.name} {scene.width}x{scene.height} built in {time.perf_counter() - began:.1f} s")
    rows = []
    configs = [(d, p, c) for d in args.depth for p in args.proxies for c in args.surface_points]
    for depth_mode, proxies, surface_points in configs:
        if True:
            explorer_section = dict(preset["explorer"], steps=args.steps)
            if proxies is not None:
                explorer_section["proxies"] = proxies
            models_section = {k: dict(v) for k, v in preset["models"].items()}
            if surface_points is not None:
                models_section["occupancy"]["surface_points"] = surface_points
            config = ExplorerConfig.from_dict(explorer_section, margin)
            models = ModelsConfig.from_dict(models_section)
            explorer = Explorer(config, models, Networks.fresh(models, 0), depth=depth_mode)
            began = time.perf_counter()
            result = explorer.run(scene, int(scene.start_poses[0]), seed=0)
            total = time.perf_counter() - began
            per_step = {name: result.timings[name] / args.steps for name in PHASES}
            rows.append((depth_mode, config.proxies, models.occupancy.surface_points, total / args.steps, per_step,
                         result.reconstruction.surface.count, len(result.reconstruction.surface.filtered_rows)))
    header = "| depth | proxies | S'_t cap | s/step | " + " | ".join(PHASES) + " | S_t | S'_t |"
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    base = rows[0][3]
    for depth_mode, proxies, cap, step, phases, surface, filtered in rows:
        cells = " | ".join(f"{phases[name]:.3f}" for name in PHASES)
        print(f"| {depth_mode} | {proxies} | {cap} | {step:.3f} ({step / base:.2f}x) | {cells} | "
              f"{surface} | {filtered} |")
    print(f"(seconds per NBV step, {args.steps} steps, preset {args.preset}, {args.threads} thread(s); "
          f"trajectory start included in the totals)")
    print("command: " + " ".join(shlex.quote(a) for a in [Path(sys.argv[0]).as_posix(), *sys.argv[1:]]))


if __name__ == "__main__":
    main()
