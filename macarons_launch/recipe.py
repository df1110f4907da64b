"""The recipe of the shipped cpu weights in one command: depth pretraining on procedural flights,
then occupancy and coverage on the perfect-depth track, then the weights file.

    python -m macarons_launch.recipe [--runs runs] [--out weights/macarons-cpu.pt] [--seed 1]
        [--depth-seed N] [--dry-run]

It runs, one after the other, the five commands docs/system.md gives ("How the shipped weights
were trained"; a test keeps the two the same), each in its own run folder under --runs, and
times each stage. A stage whose output is already there (the run's summary.json, or the
exported file) is skipped, so a recipe stopped midway continues where it stopped; a stage that
fails stops the recipe with its exit status. `--seed N` is the occupancy-and-coverage stage's
`seed=N` (default 1, the shipped file's; the spread over seeds: docs/weights.md), `--depth-seed N`
the depth flights' and training's (default: the config's, 0, as for the shipped file). Writes
<runs>/recipe.json: the commands, each stage's minutes and the total.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

LAUNCH = "launch.py"
EXPORT = "-m learner.export_weights"


@dataclass(frozen=True)
class Stage:
    """One command of the recipe: `arguments` after `python`; it is done once `output` exists
    (a run's summary.json: unless the run was stopped before its budget). `run_dir`: the run
    folder of a launch (None for an export)."""

    name: str
    arguments: tuple[str, ...]
    output: Path
    run_dir: Path | None = None

    def command(self, python: str = "python") -> str:
        return shlex.join([python, *self.arguments])

    def done(self) -> bool:
        if not self.output.exists():
            return False
        if self.output.name != "summary.json":
            return True
        try:
            return json.loads(self.output.read_text()).get("reason") != "terminated"
        except (OSError, ValueError):
            return False

    def half_done(self) -> bool:
        """A launch whose run folder holds a run that did not finish (stopped, or crashed)."""
        return self.run_dir is not None and (self.run_dir / "config.yaml").exists() and not self.done()


SHIPPED_SEED = 1
# The protocols a recipe can follow (docs/weights.md, "Seen and unseen"):
#   seen-rgb: the paper's. Every stage on the RGB track (no renderer depth, mask or inside test
#       reaches a loss, a target or a network input): depth flights on the six seen monuments, depth
#       training on them, then all three networks together on the procedural scenes and the six
#       seen monuments (the macarons policy's file).
#   seen-perfect-depth: the same scenes and stages, occupancy and coverage on the perfect-depth
#       track (the paper's MACARONS-NBV ablation: the macarons_perfect_depth policy's file).
#   procedural-perfect-depth: the file shipped before the protocol (weights/
#       macarons-cpu-procedural-perfect-depth.pt): procedural scenes only, occupancy and coverage on
#       the perfect-depth track; kept so that the tables made with it stay reproducible.
PROTOCOLS = ("seen-rgb", "seen-perfect-depth", "procedural-perfect-depth")


def recipe_stages(runs: Path, out: Path, seed: int | None = SHIPPED_SEED,
                  depth_seed: int | None = None, protocol: str = "procedural-perfect-depth") -> list[Stage]:
    """The recipe's stages, in order, with run folders under `runs` and the weights file `out`;
    seed / depth_seed: `seed=N` of the occupancy-and-coverage stage / of the depth stage's two
    launches (None: the config's); protocol: one of PROTOCOLS."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol {protocol!r}: one of {', '.join(PROTOCOLS)}")
    flights, depth, depth_file, joint = (runs / "depth-flights", runs / "depth-train", runs / "depth-only.pt",
                                         runs / ("joint" if protocol == "seen-rgb" else "pd-distant"))
    depth_seeded = () if depth_seed is None else (f"seed={depth_seed}",)
    seeded = () if seed is None else (f"seed={seed}",)
    seen = protocol != "procedural-perfect-depth"
    flight_scenes = ("scene=monuments_seen",) if seen else ()
    depth_minutes = "budget.minutes=52" if seen else "budget.minutes=68"
    if protocol == "seen-rgb":
        # All three networks on the RGB track; depth goes on learning from the new flights.
        joint_track = ("track=rgb", "scene=procedural_and_monuments_seen", "replay.depth=1",
                       "budget.trajectories=17", "budget.minutes=40")
    elif protocol == "seen-perfect-depth":
        joint_track = ("track=perfect_depth", "scene=procedural_and_monuments_seen",
                       "budget.trajectories=17", "budget.minutes=null")
    else:
        joint_track = ("track=perfect_depth", "scene=procedural_wide", "budget.trajectories=17",
                       "budget.minutes=null")
    return [
        Stage("depth flights", (LAUNCH, "workers=2", "replay=frozen", "budget.trajectories=3", *flight_scenes,
                                *depth_seeded, f"run_dir={flights}"), flights / "summary.json", flights),
        Stage("depth training", (LAUNCH, "task=replay", f"memory={flights / 'memory.zarr'}", "replay.depth=8",
                                 "replay.occupancy=0", "replay.coverage=0", "learner.batch.depth=4",
                                 "learner.lr.depth=2e-4", depth_minutes, *depth_seeded,
                                 f"run_dir={depth}"),
              depth / "summary.json", depth),
        Stage("depth export", (*EXPORT.split(), str(depth / "checkpoints" / "latest.pt"), str(depth_file)),
              depth_file),
        Stage("occupancy and coverage", (LAUNCH, joint_track[0], joint_track[1], "workers=1",
                                         f"learner.initial_weights={depth_file}", *joint_track[2:-2],
                                         "replay.coverage=4", "learner.batch.coverage=4", "learner.lr.coverage=3e-4",
                                         *joint_track[-2:],
                                         "explorer.coverage_proxies=all", "learner.coverage_distant_steps=3",
                                         *seeded, f"run_dir={joint}"), joint / "summary.json", joint),
        Stage("weights export", (*EXPORT.split(), str(joint / "checkpoints" / "latest.pt"), str(out)), out),
    ]


def run_recipe(stages: list[Stage], record: Path, python: str = sys.executable, stream=sys.stdout) -> int:
    """Run the stages not done yet; returns 0, or the exit status of the stage that failed."""
    done = {"stages": [], "total_minutes": 0.0}
    for stage in stages:
        entry = {"name": stage.name, "command": stage.command(), "minutes": None, "skipped": stage.done()}
        done["stages"].append(entry)
        if entry["skipped"]:
            print(f"recipe: {stage.name}: {stage.output} exists, skipped", file=stream, flush=True)
            continue
        if stage.half_done():
            # Launching it again would start its budget over; the user decides.
            print(f"recipe: {stage.name}: {stage.run_dir} holds a run that did not finish; continue it with "
                  f"`python launch.py resume={stage.run_dir}` (then run the recipe again), or remove that "
                  f"folder to start the stage over", file=stream, flush=True)
            return 2
        print(f"recipe: {stage.name}: {stage.command()}", file=stream, flush=True)
        began = time.monotonic()
        status = subprocess.run([python, *stage.arguments]).returncode
        entry["minutes"] = round((time.monotonic() - began) / 60.0, 2)
        done["total_minutes"] = round(done["total_minutes"] + entry["minutes"], 2)
        record.parent.mkdir(parents=True, exist_ok=True)
        record.write_text(json.dumps(done, indent=1))
        if status != 0:
            print(f"recipe: {stage.name} failed with exit status {status}", file=stream, flush=True)
            return status
        if not stage.output.exists():
            print(f"recipe: {stage.name} ended without writing {stage.output}", file=stream, flush=True)
            return 1
        print(f"recipe: {stage.name}: {entry['minutes']:.1f} min", file=stream, flush=True)
    record.parent.mkdir(parents=True, exist_ok=True)
    record.write_text(json.dumps(done, indent=1))
    print(f"recipe: {done['total_minutes']:.1f} min for the stages run now; {record}", file=stream, flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m macarons_launch.recipe", description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=Path, default=Path("runs"), help="folder of the stages' run folders")
    parser.add_argument("--out", type=Path, default=Path("weights/macarons-cpu.pt"), help="the weights file")
    parser.add_argument("--seed", type=int, default=SHIPPED_SEED,
                        help=f"seed=N of the occupancy-and-coverage stage (default {SHIPPED_SEED}, the shipped file's)")
    parser.add_argument("--depth-seed", type=int, default=None,
                        help="seed=N of the depth flights and training (default: the config's)")
    parser.add_argument("--protocol", choices=PROTOCOLS, default="procedural-perfect-depth",
                        help="which file's recipe (default: procedural-perfect-depth, the shipped file's)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    args = parser.parse_args(argv)
    stages = recipe_stages(args.runs, args.out, args.seed, args.depth_seed, args.protocol)
    if args.dry_run:
        for stage in stages:
            print(stage.command())
        return 0
    return run_recipe(stages, args.runs / "recipe.json")


if __name__ == "__main__":
    sys.exit(main())
