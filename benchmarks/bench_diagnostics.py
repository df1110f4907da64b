"""What the learning diagnostics cost an explorer step: the same seeded trajectory flown with
diagnostics off and at each cadence, side by side in one process, in alternating order.

The explorer flies the RGB-only path (depth network, fresh networks, no memory writer). The
ground-truth points are sampled once per scene before timing, as the explorer service caches
them. CPU seconds of the flying thread are reported beside wall time: they do not move with
other load on the machine; the diagnostics' own CPU seconds are counted call by call, the
direct measure of what they add (the totals of two trajectories also differ by noise). Run it on one core:

    taskset -c 1 python benchmarks/bench_diagnostics.py --preset cpu --steps 20 --every 1 5 10 --repeat 2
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


class CPUTimed:
    """The diagnostics observer, its calls timed in CPU seconds of the flying thread."""

    def __init__(self, diagnostics):
        self.diagnostics, self.cpu = diagnostics, 0.0

    def _timed(self, name, *args):
        began = time.thread_time()
        try:
            return getattr(self.diagnostics, name)(*args)
        finally:
            self.cpu += time.thread_time() - began

    def frames(self, *args):
        return self._timed("frames", *args)

    def add_pose_frame(self, *args):
        return self._timed("add_pose_frame", *args)

    def decision(self, *args):
        return self._timed("decision", *args)

    def summary(self):
        return self.diagnostics.summary()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--every", type=int, nargs="+", default=[1, 5, 10],
                        help="evaluation.diagnostics_every values to time against diagnostics off")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--scene", default="castle:0")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from evaluation.config import EvaluationConfig
    from evaluation.coverage import CoverageLengths, CoverageTracker
    from evaluation.learning_diagnostics import TrajectoryDiagnostics
    from evaluation.surface_points import sample_surface_points
    from models.config import ModelsConfig
    from scenes.config import ScenesConfig
    from scenes.scene import load_scenes
    from workers.config import ExplorerConfig
    from workers.explorer import Explorer
    from models.networks import Networks

    preset = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/preset/{args.preset}.yaml"), resolve=True)
    margin = OmegaConf.to_container(OmegaConf.load(ROOT / "conf/margin/arctan.yaml"))
    family, seed = args.scene.split(":")
    scene = load_scenes(ScenesConfig.from_dict({"procedural": [{"family": family, "seed": int(seed)}]},
                                               preset["camera"]))[0]
    coverage = EvaluationConfig.from_dict(dict(preset["evaluation"], variant="visibility"), policy="random").coverage
    points = sample_surface_points(scene.surface_triangles(), scene.box, coverage.n_points, 0, inside=scene.inside)
    lengths = CoverageLengths.from_config(coverage, scene.box.diagonal)
    config = ExplorerConfig.from_dict(dict(preset["explorer"], steps=args.steps), margin)
    models = ModelsConfig.from_dict(preset["models"])
    networks = Networks.fresh(models, 0)
    print(f"scene {scene.name} {scene.width}x{scene.height}, {coverage.n_points} ground-truth points, "
          f"{config.proxies} proxies, {args.steps} steps")

    def fly(every: int) -> tuple[float, float, float, int]:
        diagnostics = None
        if every:
            tracker = CoverageTracker(points.points, scene.K, lengths, coverage.variant, points.outward)
            diagnostics = CPUTimed(TrajectoryDiagnostics(scene, tracker, every, args.steps))
        explorer = Explorer(config, models, networks)
        wall, cpu = time.perf_counter(), time.thread_time()
        result = explorer.run(scene, int(scene.start_poses[0]), seed=0, diagnostics=diagnostics)
        decisions = len(result.diagnostics["decisions"]) if result.diagnostics else 0
        own = diagnostics.cpu if diagnostics is not None else 0.0
        return (time.perf_counter() - wall, time.thread_time() - cpu, own, decisions)

    cadences = [0, *args.every]
    measured = {every: [] for every in cadences}
    fly(0)                                  # warm-up: first-call costs of torch and the renderer
    for repeat in range(args.repeat):
        order = cadences if repeat % 2 == 0 else cadences[::-1]
        for every in order:
            measured[every].append(fly(every))
    print("| diagnostics_every | diagnosed decisions | s/step wall | CPU s/step | x off (CPU) "
          "| diagnostics CPU s/step | diagnostics / step CPU off |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    base = np.mean([m[1] for m in measured[0]]) / args.steps
    for every in cadences:
        runs = np.array([m[:3] for m in measured[every]]) / args.steps
        wall, cpu, own = runs.mean(axis=0)
        label = "off" if every == 0 else str(every)
        print(f"| {label} | {measured[every][0][3]} | {wall:.3f} | {cpu:.3f} | {cpu / base:.3f} | {own:.4f} "
              f"| {100 * own / base:.1f} % |")
    print(f"(means of {args.repeat} trajectories each, alternating order, preset {args.preset}, "
          f"{args.threads} thread(s); trajectory start included)")
    print("command: " + " ".join(shlex.quote(a) for a in [Path(sys.argv[0]).as_posix(), *sys.argv[1:]]))


if __name__ == "__main__":
    main()
