"""How well the coverage module's own training signal ranks a decision's candidates: the ceiling
that signal puts on the gain Spearman of the learning diagnostics.

The learned planner (default `macarons_perfect_depth`, the shipped weights unless --weights) flies
the evaluation protocol's trajectories. At each diagnosed decision every scored candidate's pose
frame is rendered, as the diagnostics render it for the true gain (the ground-truth surface it would
newly cover, evaluation.coverage.CoverageTracker), and besides:

* `pseudo`: the pseudo-GT coverage gain the explorer stores as the coverage target of a camera
  (workers.reconstruction.Reconstruction.perceive with perfect depth: edge-filtered pixels, the
  explorer's point fraction, new against the planner's own S_t at one point per epsilon cell),
  counted for the candidate without changing the trajectory;
* `pseudo_all`: the same with every kept pixel back-projected (no sampling noise);
* `predicted`: the planner's predicted gains (what the diagnostics score);
* `predicted_redrawn`: the planner's gains of the same decision drawn again `--draws` times (other
  seeds of the frustum sampling, coverage.num_samples proxies per camera each) and averaged: how
  much of the ranking the Monte-Carlo noise of one draw costs (`redraw_agreement`: the Spearman
  between two single draws);
* `true_all_frames`: the true gain counted against every frame the camera captured so far (the
  frames flown between poses too, which S_t holds), where the diagnostics' true gain counts
  against the pose frames only (the protocol's coverage).

Occupancy, at the same decisions, against Scene.inside: the planner's AUROC over every proxy (what
the diagnostics report), split into the proxies the carving has seen (`known`: in view of some
depth map so far) and the others, and the AUROC of the carving's own score (the share of the
depth maps that saw a known proxy behind their surface, what the occupancy targets threshold) on
the known proxies.

For each gain, the Spearman against the true gains per decision (average ranks), averaged over the
decisions of a step range and over all of them. If even `pseudo` ranks the candidates poorly, a
network trained on it cannot do better than it by learning, only by luck; the gap between
`predicted` and `pseudo` is what learning has left to close. Ground truth is read here to measure
only; nothing is trained.

    python benchmarks/gain_ceiling.py --scenes 8 --starts 1 --json gain_ceiling.json
"""

from __future__ import annotations

import argparse
import copy
import json
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

STEP_RANGES = ((0, 1), (1, 20), (20, 50), (50, 80), (80, 101))


def candidate_pseudo_gain(reconstruction, frame, fraction: float | None) -> int:
    """The pseudo-GT gain of `frame` (the renderer's depth) against the reconstruction's S_t,
    as perceive() counts it for a captured frame; fraction None: the explorer's point fraction.
    The reconstruction is left as it was (a generator of its own draws the pixels)."""
    from workers.depth_source import GroundTruthDepth
    from workers.reconstruction import normalised_pose

    world_T_cam = normalised_pose(frame.world_T_cam, reconstruction.scale)
    depth = GroundTruthDepth().depth(frame, world_T_cam, [], reconstruction.K, reconstruction.scale)
    _, points = reconstruction.surface_points(frame, world_T_cam, depth,
                                              reconstruction.config.point_fraction if fraction is None else fraction,
                                              torch.Generator().manual_seed(0))
    return reconstruction.surface.coverage_gain(points)


def redrawn_gains(reconstruction, decision, draws: int, seed: int) -> list[np.ndarray]:
    """`draws` independent single-draw gain vectors of a Decision's candidates, as
    Reconstruction.gains computes them, with a generator of their own (the trajectory's draws
    are left as they were)."""
    view = np.asarray(decision.view_world_T_cam, dtype=np.float64)
    occupancy, features = reconstruction.occupancy(view)
    generator = torch.Generator().manual_seed(seed)
    return [reconstruction.drawn_gains(view, np.asarray(decision.candidate_world_T_cam), occupancy, features,
                                       generator) for _ in range(draws)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--scene", default="monuments")
    parser.add_argument("--scenes", type=int, default=8, help="the first N scenes of the group")
    parser.add_argument("--starts", type=int, default=1, help="the protocol's first N starts")
    parser.add_argument("--policy", default="macarons_perfect_depth")
    parser.add_argument("--weights", default=None, help="evaluation.weights (default: the shipped file)")
    parser.add_argument("--every", type=int, default=10, help="evaluation.diagnostics_every")
    parser.add_argument("--draws", type=int, default=8, help="redrawn single-draw gains per decision")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    import evaluation.runner as runner
    from evaluation.baselines import make_policy
    from evaluation.config import EvaluationConfig
    from evaluation.learning_metrics import auroc, spearman
    from scenes.config import ScenesConfig
    from scenes.scene import build_scene, scene_mesh_for
    from workers.planner import PlannerSettings

    overrides = [f"preset={args.preset}", f"scene={args.scene}", "task=evaluate", f"policy=[{args.policy}]",
                 f"evaluation.diagnostics_every={args.every}", "evaluation.progress=false"]
    if args.weights:
        overrides.append(f"evaluation.weights={args.weights}")
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        plain = OmegaConf.to_container(compose("config", overrides=overrides), resolve=True)
    config = EvaluationConfig.from_cfg(plain, planners=PlannerSettings.from_cfg)
    scenes_config = ScenesConfig.from_cfg(plain)

    flying_policy = {}
    original_decide, original_diagnose = runner._Flying.decide, runner._diagnose
    original_capture = runner._Flying.capture
    decisions = []

    def decide(self, *a, **k):
        if not hasattr(self, "all_frames"):
            # The pose-frame tracker holds the start frame only at the first decision.
            self.all_frames = copy.deepcopy(self.tracker)
        flying_policy["policy"], flying_policy["scene"] = self.policy, self.scene
        flying_policy["all_frames"] = self.all_frames
        return original_decide(self, *a, **k)

    def capture(self, *a, **k):
        frame, captured = original_capture(self, *a, **k)
        for seen in captured:
            self.all_frames.add(seen.depth, seen.world_T_cam)
        return frame, captured

    def diagnose(diagnostics, decision, frames, candidates, observation, step):
        before = len(diagnostics.per_step)
        original_diagnose(diagnostics, decision, frames, candidates, observation, step)
        if len(diagnostics.per_step) == before:
            return
        record = diagnostics.per_step[-1]
        reconstruction, scene = flying_policy["policy"].reconstruction, flying_policy["scene"]
        frames_of = [scene.render_pose(c) for c in record["candidates"]]
        pseudo = [candidate_pseudo_gain(reconstruction, f, None) for f in frames_of]
        pseudo_all = [candidate_pseudo_gain(reconstruction, f, 1.0) for f in frames_of]
        truth = record["true_gains"]
        truth_all = [flying_policy["all_frames"].gain(f.depth, f.world_T_cam) for f in frames_of]
        redrawn = redrawn_gains(reconstruction, decision, args.draws, len(decisions))
        proxies = reconstruction.proxies
        known = np.asarray(proxies.n_in_view) > 0
        carving = np.divide(proxies.n_behind, proxies.n_in_view, out=np.zeros(known.shape), where=known)
        inside = scene.inside(np.asarray(decision.proxy_xyz, dtype=np.float64) * scene.box.diagonal)
        occupancy = np.asarray(decision.occupancy, dtype=np.float64)
        decisions.append({"scene": scene.name, "step": record["step"], "candidates": len(truth),
                          "predicted": spearman(record["predicted_gains"], truth),
                          "pseudo": spearman(pseudo, truth), "pseudo_all": spearman(pseudo_all, truth),
                          "predicted_vs_pseudo": spearman(record["predicted_gains"], pseudo),
                          "predicted_redrawn": spearman(np.mean(redrawn, axis=0), truth),
                          "redraw_agreement": spearman(redrawn[0], redrawn[1]),
                          "true_all_frames": spearman(truth_all, truth),
                          "predicted_vs_true_all": spearman(record["predicted_gains"], truth_all),
                          "pseudo_all_vs_true_all": spearman(pseudo_all, truth_all),
                          "occupancy_auroc": auroc(occupancy, inside), "known_share": float(known.mean()),
                          "occupancy_auroc_known": auroc(occupancy[known], inside[known]),
                          "occupancy_auroc_unknown": auroc(occupancy[~known], inside[~known]),
                          "carving_auroc_known": auroc(carving[known], inside[known]),
                          "true_max": int(max(truth)), "true_zero": float(np.mean(np.asarray(truth) == 0))})

    runner._Flying.decide, runner._diagnose, runner._Flying.capture = decide, diagnose, capture
    began = time.perf_counter()
    aucs = []
    for number, scene_config in enumerate(scenes_config.scenes[:args.scenes]):
        scene = build_scene(scene_mesh_for(scene_config), scene_config, scenes_config.camera, scene_config.name)
        points = runner.ground_truth_points(scene, config, number)
        for start_number, start in enumerate(runner.start_poses(scene, config.n_starts)[:args.starts]):
            seed = runner.trajectory_seed(config.seed, number, start_number)
            trajectory = runner.run_trajectory(scene, make_policy(args.policy, config), points, int(start),
                                               config, seed, start_number)
            aucs.append(trajectory.auc)
            print(f"{scene.name} start {start_number}: AUC {trajectory.auc:.3f} "
                  f"({time.perf_counter() - began:.0f} s)", flush=True)

    keys = ("predicted", "predicted_redrawn", "redraw_agreement", "pseudo", "pseudo_all", "predicted_vs_pseudo",
            "true_all_frames",
            "predicted_vs_true_all", "pseudo_all_vs_true_all")

    def mean(rows, key):
        values = np.array([r[key] for r in rows], dtype=np.float64)
        values = values[np.isfinite(values)]
        return float(values.mean()) if len(values) else float("nan")

    occupancy_keys = ("occupancy_auroc", "known_share", "occupancy_auroc_known", "occupancy_auroc_unknown",
                      "carving_auroc_known")
    table = {}
    for a, b in STEP_RANGES + ((0, 101),):
        rows = [r for r in decisions if a <= r["step"] < b]
        if rows:
            table[f"{a}-{b - 1}"] = {"decisions": len(rows), **{k: mean(rows, k) for k in keys + occupancy_keys},
                                     "true_max": float(np.mean([r["true_max"] for r in rows])),
                                     "true_zero": float(np.mean([r["true_zero"] for r in rows]))}
    command = "python " + " ".join(shlex.quote(a) for a in [str(Path(sys.argv[0]))] + sys.argv[1:])
    print(f"\n{args.policy}, weights {config.weights or 'shipped'}; {len(aucs)} trajectories, AUC {np.mean(aucs):.3f}; "
          f"{time.perf_counter() - began:.0f} s")
    print("Spearman per decision, averaged; 'true' = the diagnostics' true gain (pose frames only), "
          "'true (all frames)' = against every captured frame")
    print("| steps | decisions | predicted vs true | predicted, redrawn and averaged, vs true | "
          "two single draws vs each other | pseudo-GT vs true | pseudo-GT all pixels vs true | "
          "predicted vs pseudo-GT | true (all frames) vs true | predicted vs true (all frames) | "
          "pseudo-GT all pixels vs true (all frames) | mean max true gain | zero true gains |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, row in table.items():
        print(f"| {name} | {row['decisions']} | " + " | ".join(f"{row[k]:.3f}" for k in keys)
              + f" | {row['true_max']:.0f} | {row['true_zero']:.2f} |")
    print("\n| steps | occupancy AUROC (all proxies) | share known | AUROC on known | AUROC on unknown | "
          "carving score's AUROC on known |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, row in table.items():
        print(f"| {name} | " + " | ".join(f"{row[k]:.3f}" for k in occupancy_keys) + " |")
    print(f"command: {command}")
    if args.json:
        Path(args.json).write_text(json.dumps({"table": table, "decisions": decisions, "aucs": aucs,
                                               "command": command}, indent=2))


if __name__ == "__main__":
    main()
