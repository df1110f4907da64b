"""Learning diagnostics of one trajectory of the learned planner, from ground truth.

What the three networks get right, measured against the scene itself (the same rule as the
logged coverage AUC: logged, never trained on, never an input or a decision):

* depth: abs rel and delta < 1.25 of the predicted depth of each frame against the
  renderer's, on the pixels the renderer hit where the prediction is defined (no median
  scaling: known poses make the prediction metric); averaged over frames;
* occupancy: AUROC and accuracy (threshold 0.5) of the proxies' predicted occupancy against
  Scene.inside, at the diagnosed decisions; averaged over them;
* coverage gains: Spearman correlation of the predicted gains of a decision's candidates
  against their true gains, the ground-truth surface each candidate's pose frame would newly
  cover given the trajectory's pose frames so far (the greedy oracle's score,
  evaluation.baselines.GreedyOracle); averaged over the diagnosed decisions where it is
  defined.

Decisions are diagnosed at steps 0, every, 2 every, ... and at the last step: the true gains
render every candidate, the one cost that matters. The explorer (training) and the
evaluation runner feed the same object; it reads the planner's values only through what
workers.reconstruction.Decision exposes, and draws no random numbers.
"""

from __future__ import annotations

import time

import numpy as np

from macarons_contracts.ground_truth import TrajectoryObserver
from evaluation.coverage import CoverageTracker
from evaluation.learning_metrics import accuracy, auroc, depth_abs_rel, depth_delta1, depth_valid, spearman

# The per-trajectory values, in the order of the CSV columns and report tables.
DIAGNOSTIC_KEYS = ("depth_abs_rel", "depth_delta1", "occupancy_auroc", "occupancy_accuracy", "gain_spearman")
# Predicted occupancy at or above this counts as "inside" for the accuracy.
OCCUPANCY_THRESHOLD = 0.5


def diagnosed_step(step: int, every: int, steps: int) -> bool:
    """Whether the decision of NBV step `step` (0-based, of `steps`) is diagnosed."""
    return every > 0 and (step % every == 0 or step == steps - 1)


def decision_candidates(decision, candidates: np.ndarray, candidate_world_T_cam: np.ndarray,
                        scale: float) -> np.ndarray:
    """(C,) the pose indices, among `candidates` (K,) with world poses (K, 4, 4), of the
    cameras a Decision scored (normalised, in its order): matched by pose, so the diagnostics
    need not know which subset (unvisited first) the planner scored."""
    world = np.array(candidate_world_T_cam, dtype=np.float64)
    world[:, :3, 3] /= scale
    scored = np.asarray(decision.candidate_world_T_cam, dtype=np.float64)
    distance = np.abs(scored[:, None] - world[None]).reshape(len(scored), len(world), 16).max(axis=2)
    nearest = distance.argmin(axis=1)
    if len(scored) and distance[np.arange(len(scored)), nearest].max() > 1e-6:
        raise ValueError("a scored camera is none of the candidates")
    return np.asarray(candidates, dtype=np.int64)[nearest]


def _mean(values) -> float | None:
    """Mean of the defined (finite) values; None when there is none (JSON and CSV friendly)."""
    values = np.asarray([v for v in list(values) if v is not None], dtype=np.float64)
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) else None


def _defined(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


class TrajectoryDiagnostics(TrajectoryObserver):
    """Accumulates one trajectory's diagnostics.

    scene: the Scene flown (its renders' depth and mask, Scene.inside, render_pose of the
    candidates); tracker: the CoverageTracker of the trajectory's pose frames, which the true
    gains are measured against (the caller's, or add_pose_frame feeds it); every, steps: the
    cadence (diagnosed_step); depth_range: the depth metrics count pixels whose true depth is
    within it (normalised, the sensor range; None: every hit pixel). Positions the planner
    reports are normalised; the scene box diagonal brings them back to world units.

    Call order: frames(...) for perceived frames, add_pose_frame(frame) after each pose
    frame (when this object keeps the tracker), decision(...) after each scoring of
    candidates; values() / summary() at any time.
    """

    def __init__(self, scene, tracker: CoverageTracker, every: int, steps: int,
                 depth_range: float | None = None):
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.scene = scene
        self.tracker = tracker
        self.every, self.steps = int(every), int(steps)
        self.scale = float(scene.box.diagonal)
        self.max_depth = None if depth_range is None else float(depth_range) * self.scale
        self.depth_abs_rel: list[float] = []
        self.depth_delta1: list[float] = []
        self.per_step: list[dict] = []
        self.seconds = 0.0

    # ---- inputs ---------------------------------------------------------------------------------
    def frames(self, frames, perceived) -> None:
        """Depth errors of frames (scenes.types.Frame, with the renderer's depth and mask)
        against what the planner perceived of them (workers.reconstruction.Perceived, same
        order); frames without a prediction (no depth source yet) are skipped."""
        began = time.perf_counter()
        for frame, seen in zip(frames, perceived, strict=True):
            if seen.depth is None:
                continue
            predicted = np.asarray(seen.depth, dtype=np.float64) * self.scale
            valid = depth_valid(predicted, frame.depth, frame.mask, self.max_depth)
            if valid.any():
                self.depth_abs_rel.append(depth_abs_rel(predicted, frame.depth, valid))
                self.depth_delta1.append(depth_delta1(predicted, frame.depth, valid))
        self.seconds += time.perf_counter() - began

    def add_pose_frame(self, frame) -> None:
        """The trajectory reached a pose: its frame's ground-truth coverage joins the tracker."""
        began = time.perf_counter()
        self.tracker.add(frame.depth, frame.world_T_cam)
        self.seconds += time.perf_counter() - began

    def decision(self, step: int, decision, candidates: np.ndarray) -> None:
        """One scoring of candidates (workers.reconstruction.Decision) of NBV step `step`;
        candidates: (C,) pose indices in the order of decision.gains."""
        if not diagnosed_step(step, self.every, self.steps):
            return
        began = time.perf_counter()
        candidates = np.asarray(candidates, dtype=np.int64).reshape(-1)
        if len(candidates) != len(decision.gains):
            raise ValueError(f"{len(candidates)} candidates for {len(decision.gains)} predicted gains")
        inside = self.scene.inside(np.asarray(decision.proxy_xyz, dtype=np.float64) * self.scale)
        true_gains = []
        for candidate in candidates:
            frame = self.scene.render_pose(int(candidate))
            true_gains.append(self.tracker.gain(frame.depth, frame.world_T_cam))
        self.per_step.append({
            "step": int(step),
            "occupancy_auroc": _defined(auroc(decision.occupancy, inside)),
            "occupancy_accuracy": _defined(accuracy(decision.occupancy, inside, OCCUPANCY_THRESHOLD)),
            "inside_fraction": float(np.mean(inside)),
            "gain_spearman": _defined(spearman(decision.gains, true_gains)),
            "candidates": [int(c) for c in candidates],
            "predicted_gains": [float(g) for g in decision.gains],
            "true_gains": [int(g) for g in true_gains],
        })
        self.seconds += time.perf_counter() - began

    # ---- outputs --------------------------------------------------------------------------------
    def values(self) -> dict:
        """The per-trajectory values, DIAGNOSTIC_KEYS -> float, or None where nothing was
        measured (cheap: the live display asks for it while the trajectory flies)."""
        per_step = list(self.per_step)
        return {"depth_abs_rel": _mean(self.depth_abs_rel), "depth_delta1": _mean(self.depth_delta1),
                "occupancy_auroc": _mean(s["occupancy_auroc"] for s in per_step),
                "occupancy_accuracy": _mean(s["occupancy_accuracy"] for s in per_step),
                "gain_spearman": _mean(s["gain_spearman"] for s in per_step)}

    def summary(self) -> dict:
        """values() plus what they were averaged over: frames with depth, the diagnosed
        decisions one by one (predicted and true gains included), the cadence, the seconds
        spent measuring."""
        return {**self.values(), "depth_frames": len(self.depth_abs_rel), "every": self.every,
                "decisions": list(self.per_step), "seconds": self.seconds}
