"""Online learning on scenes the weights never saw: coverage AUC and depth against minutes.

    python benchmarks/online_adaptation.py --weights weights/macarons-cpu.pt \
        --files assets/monuments/0ad_romans_triumphal_arch.glb assets/monuments/0ad_seleucids_wonder.glb \
        --procedural castle:11 temple:12 village:13 --minutes 30 --every 10 --starts 3 \
        --out runs/online-adaptation

For each scene, one after the other:
- minute 0, the frozen weights: `task=evaluate policy=[macarons]` on the scene's evaluation starts
  (ground-truth coverage AUC, mean over starts) and benchmarks/bench_depth.py on the scene
  (abs rel and delta1 against the renderer, flights from the same start poses);
- then `python launch.py <the scene> track=rgb learner.initial_weights=<weights>
  budget.minutes=<minutes>`: the system keeps learning on that scene alone, self-supervised, from
  RGB only (all three networks on the RGB track, training starts drawn apart from the evaluation
  starts: Scene.training_start), and the learner's checkpoint is copied every `--every` minutes
  (counted from the launch, Ray's start included; the run checkpoints every 20 updates);
- each copy is scored as the frozen weights were.
The online run never reads ground truth (the RGB track's guard, tests/workers/test_rgb_only_guard.py);
only the scoring does. Writes <out>/online_adaptation.json (per scene curves, the mean curve, the
gains at the last minute, the command) and <out>/online_adaptation.png; `--dry-run` prints the
commands of the first scene and runs nothing.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Trial:
    """One scene of the benchmark: `launch` are its Hydra overrides, `depth` bench_depth.py's
    scene arguments."""

    name: str
    launch: tuple[str, ...]
    depth: tuple[str, ...]


def trials(files: list[str], procedural: list[str]) -> list[Trial]:
    """The scenes: mesh files, and procedural scenes given as FAMILY:SEED."""
    found = []
    for path in files:
        resolved = (Path(path) if Path(path).is_absolute() else (Path.cwd() / path)).resolve()
        if not resolved.is_file():
            raise SystemExit(f"--files {path}: no such file")
        found.append(Trial(resolved.stem, ("scene=files", f"scene.files=[{resolved}]"),
                           ("--scenes", "files", "--files", str(resolved))))
    for entry in procedural:
        family, _, seed = entry.partition(":")
        if not seed.isdigit():
            raise SystemExit(f"--procedural {entry!r}: expected FAMILY:SEED, e.g. castle:11")
        found.append(Trial(f"{family}_{seed}", ("scene=procedural", f"scene.procedural=[{{family: {family}, "
                                                                     f"seed: {seed}}}]"),
                           ("--scenes", "procedural", "--procedural", f"{family}:{seed}")))
    if not found:
        raise SystemExit("give at least one scene: --files PATH ... and/or --procedural FAMILY:SEED ...")
    return found


def evaluate_command(trial: Trial, weights: Path, args, run_dir: Path) -> list[str]:
    return [sys.executable, "launch.py", f"preset={args.preset}", "task=evaluate", *trial.launch,
            "policy=[macarons]", f"evaluation.weights={weights}", f"evaluation.n_starts={args.starts}",
            f"workers={args.workers}", "evaluation.progress=false", f"run_dir={run_dir}"]


def depth_command(trial: Trial, weights: Path, args, out: Path) -> list[str]:
    return [sys.executable, "benchmarks/bench_depth.py", "--weights", str(weights), "--preset", args.preset,
            *trial.depth, "--json", str(out)]


def online_command(trial: Trial, weights: Path, args, run_dir: Path) -> list[str]:
    # Checkpoints every 20 updates, so that a copy taken at a minute mark is that minute's learner.
    return [sys.executable, "launch.py", f"preset={args.preset}", *trial.launch, "track=rgb", "workers=1",
            f"learner.initial_weights={weights}", "learner.checkpoint_every=20", f"budget.minutes={args.minutes:g}",
            "budget.trajectories=null", f"seed={args.seed}", f"run_dir={run_dir}"]


def _run(command: list[str]) -> None:
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{shlex.join(command)} failed (exit {done.returncode}):\n{done.stderr[-3000:]}")


def score(trial: Trial, weights: Path, args, folder: Path) -> dict:
    """AUC (mean over the scene's evaluation starts), abs rel and delta1 of a weights file."""
    # A new evaluation refuses a folder that holds one: this benchmark's own folder is cleared.
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    _run(evaluate_command(trial, weights, args, folder / "evaluation"))
    results = json.loads((folder / "evaluation" / "results.json").read_text())
    _run(depth_command(trial, weights, args, folder / "depth.json"))
    depth = json.loads((folder / "depth.json").read_text())["mean"]
    return {"auc": float(results["average"]["macarons"]["auc_mean_over_scenes"]),
            "abs_rel": float(depth["abs_rel"]), "delta1": float(depth["delta1"])}


def learn_online(trial: Trial, weights: Path, args, folder: Path) -> list[tuple[float, Path]]:
    """Run the online learning; returns (minutes, checkpoint copy) every `--every` minutes and at
    the end."""
    run_dir = folder / "online"
    shutil.rmtree(run_dir, ignore_errors=True)
    snapshots = folder / "snapshots"
    snapshots.mkdir(parents=True, exist_ok=True)
    latest = run_dir / "checkpoints" / "latest.pt"
    log = open(folder / "online.log", "w")
    process = subprocess.Popen(online_command(trial, weights, args, run_dir), cwd=ROOT, stdout=log,
                               stderr=subprocess.STDOUT)
    began, taken, mark = time.monotonic(), [], args.every
    while process.poll() is None:
        time.sleep(2.0)
        minutes = (time.monotonic() - began) / 60.0
        if minutes >= mark and mark < args.minutes and latest.exists():
            copy = snapshots / f"min{mark:g}.pt"
            shutil.copyfile(latest, copy)
            taken.append((float(mark), copy))
            mark += args.every
    log.close()
    if process.returncode != 0:
        raise SystemExit(f"the online run of {trial.name} failed (exit {process.returncode}); {folder / 'online.log'}")
    final = snapshots / f"min{args.minutes:g}.pt"
    shutil.copyfile(latest, final)
    taken.append((float(args.minutes), final))
    return taken


def mean_curve(curves: dict[str, list[dict]]) -> list[dict]:
    """The mean over scenes at each minute every scene has."""
    minutes = sorted(set.intersection(*[{point["minutes"] for point in curve} for curve in curves.values()]))
    mean = []
    for minute in minutes:
        points = [next(p for p in curve if p["minutes"] == minute) for curve in curves.values()]
        mean.append({"minutes": minute, **{key: sum(p[key] for p in points) / len(points)
                                          for key in ("auc", "abs_rel", "delta1")}})
    return mean


def gains(mean: list[dict]) -> dict:
    """What the last minute adds over the frozen weights (minute 0), on the mean curve."""
    first, last = mean[0], mean[-1]
    return {"minutes": last["minutes"], "auc": last["auc"] - first["auc"], "delta1": last["delta1"] - first["delta1"],
            "abs_rel": last["abs_rel"] - first["abs_rel"]}


def plot(curves: dict[str, list[dict]], mean: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(10, 4))
    for axis, key, label in ((axes[0], "auc", "coverage AUC (evaluation starts)"), (axes[1], "delta1", "depth δ<1.25")):
        for name, curve in curves.items():
            axis.plot([p["minutes"] for p in curve], [p[key] for p in curve], marker="o", alpha=0.5, label=name)
        axis.plot([p["minutes"] for p in mean], [p[key] for p in mean], color="black", linewidth=2.5, label="mean")
        axis.set_xlabel("minutes of online learning")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", required=True,
                        help="the weights file to start from (never trained on these scenes)")
    parser.add_argument("--files", nargs="*", default=[], help="mesh files, one scene each")
    parser.add_argument("--procedural", nargs="*", default=[], help="procedural scenes, FAMILY:SEED each")
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--every", type=float, default=10.0, help="minutes between two scored copies")
    parser.add_argument("--starts", type=int, default=3, help="evaluation starts per scene")
    parser.add_argument("--workers", type=int, default=2, help="Ray actors of each evaluation")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--seed", type=int, default=0, help="seed of the online runs")
    parser.add_argument("--out", type=Path, default=Path("runs/online-adaptation"))
    parser.add_argument("--dry-run", action="store_true", help="print the first scene's commands, run nothing")
    args = parser.parse_args(argv)
    weights = Path(args.weights).resolve()
    if not weights.is_file():
        raise SystemExit(f"--weights {args.weights}: no such file")
    scenes = trials(args.files, args.procedural)
    command = shlex.join(["python", "benchmarks/online_adaptation.py", *(argv if argv is not None else sys.argv[1:])])
    if args.dry_run:
        trial, folder = scenes[0], args.out.resolve() / scenes[0].name
        for line in (evaluate_command(trial, weights, args, folder / "min0" / "evaluation"),
                     depth_command(trial, weights, args, folder / "min0" / "depth.json"),
                     online_command(trial, weights, args, folder / "online")):
            print(shlex.join(line))
        return 0
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    curves = {}
    for trial in scenes:
        folder = out / trial.name
        began = time.perf_counter()
        curve = [{"minutes": 0.0, **score(trial, weights, args, folder / "min0")}]
        print(f"{trial.name}: frozen {curve[0]}", flush=True)
        for minutes, copy in learn_online(trial, weights, args, folder):
            curve.append({"minutes": minutes, **score(trial, copy, args, folder / f"min{minutes:g}")})
            print(f"{trial.name}: {minutes:g} min {curve[-1]}", flush=True)
        curves[trial.name] = curve
        print(f"{trial.name}: {time.perf_counter() - began:.0f} s", flush=True)
    mean = mean_curve(curves)
    result = {"command": command, "weights": weights.name, "minutes": args.minutes, "starts": args.starts,
              "scenes": curves, "mean": mean, "gain": gains(mean)}
    (out / "online_adaptation.json").write_text(json.dumps(result, indent=1))
    plot(curves, mean, out / "online_adaptation.png")
    print(f"\nmean over {len(curves)} scenes: " + "; ".join(
        f"{p['minutes']:g} min AUC {p['auc']:.3f} delta1 {p['delta1']:.3f} abs rel {p['abs_rel']:.3f}" for p in mean))
    print(f"gain at {result['gain']['minutes']:g} min: AUC {result['gain']['auc']:+.3f}, "
          f"delta1 {result['gain']['delta1']:+.3f}")
    print(f"command: {command}\n{out / 'online_adaptation.json'}, {out / 'online_adaptation.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
