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
  defined;
* the map: the reconstruction quality of S_t against the scene's true surface
  (evaluation/map_tracker.py: precision, recall and F-score at evaluation.reconstruction_tau, 1 % and
  2 % of the box diagonal, accuracy, completeness, chamfer), at the diagnosed decisions (S_t as the
  decision saw it) and at the end (summary()); the per-trajectory values are the last measurement's.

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
from evaluation.map_tracker import MapQuality, MapSettings
from evaluation.reconstruction_quality import tau_key
from evaluation.surface_map import SurfaceMap

# The map's per-trajectory values (at evaluation.reconstruction_tau; chamfer a fraction of the box
# diagonal), the last measurement's.
MAP_KEYS = ("map_precision", "map_recall", "map_fscore", "map_chamfer")
# What the networks get right (results.md's learning diagnostics table).
LEARNING_KEYS = ("depth_abs_rel", "depth_delta1", "occupancy_auroc", "occupancy_accuracy", "gain_spearman")
# The per-trajectory values, in the order of the CSV columns (results.md gives the map its own table).
DIAGNOSTIC_KEYS = LEARNING_KEYS + MAP_KEYS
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
    reports are normalised; the scene box diagonal brings them back to world units. map_settings:
    the map's quality (evaluation.map_tracker.MapSettings; None: not measured); map_capacity: the
    rows the planner's S_t may hold (the sample stride; the runner may tell it later, expect_map).

    Call order: frames(...) for perceived frames, add_pose_frame(frame) after each pose
    frame (when this object keeps the tracker), decision(...) after each scoring of
    candidates; values() / summary() at any time.
    """

    def __init__(self, scene, tracker: CoverageTracker, every: int, steps: int,
                 depth_range: float | None = None, map_settings: MapSettings | None = None,
                 map_capacity: int | None = None):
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
        self.map = self.map_quality = None
        if map_settings is not None:
            self.map = SurfaceMap(self.scale, scene.K)
            self.map_quality = MapQuality(scene, tracker.points, map_settings)
            self.expect_map(map_capacity)
        self.map_steps: list[dict] = []
        self.map_final: dict | None = None

    def expect_map(self, capacity: int | None) -> None:
        """The rows the planner's S_t may hold (before the first measurement)."""
        if self.map is not None:
            self.map.capacity = None if capacity is None else int(capacity)
            self.map_quality.expect(capacity)

    # ---- inputs ---------------------------------------------------------------------------------
    def frames(self, frames, perceived) -> None:
        """Depth errors of frames (scenes.types.Frame, with the renderer's depth and mask)
        against what the planner perceived of them (workers.reconstruction.Perceived, same
        order); frames without a prediction (no depth source yet) are skipped."""
        began = time.perf_counter()
        if self.map is not None:
            self.map.add(perceived)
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
        if self.map is not None:
            self.map_steps.append({"step": int(step), **self.map_quality.measure(self.map)})
        self.seconds += time.perf_counter() - began

    # ---- outputs --------------------------------------------------------------------------------
    def values(self) -> dict:
        """The per-trajectory values, DIAGNOSTIC_KEYS -> float, or None where nothing was
        measured (cheap: the live display asks for it while the trajectory flies)."""
        per_step = list(self.per_step)
        return {"depth_abs_rel": _mean(self.depth_abs_rel), "depth_delta1": _mean(self.depth_delta1),
                "occupancy_auroc": _mean(s["occupancy_auroc"] for s in per_step),
                "occupancy_accuracy": _mean(s["occupancy_accuracy"] for s in per_step),
                "gain_spearman": _mean(s["gain_spearman"] for s in per_step), **self._map_values()}

    def _map_values(self) -> dict:
        """MAP_KEYS of the last measurement of the map (None before one, or when it is off)."""
        latest = self.map_final or (self.map_steps[-1] if self.map_steps else None)
        if latest is None:
            return dict.fromkeys(MAP_KEYS)
        key = tau_key(self.map_quality.taus[0])
        return {"map_precision": latest["precision"][key], "map_recall": latest["recall"][key],
                "map_fscore": latest["fscore"][key], "map_chamfer": latest["chamfer"]}

    def finish_map(self) -> dict | None:
        """The map's final measurement (S_t with every frame shown; the last decision's when
        nothing came since), made once; None when the map is off."""
        if self.map is None:
            return None
        if self.map_final is None:
            began = time.perf_counter()
            last = self.map_steps[-1] if self.map_steps else None
            if last is not None and last["points"] == self.map.count:
                self.map_final = {**last, **self.map_quality.measure(self.map, by_depth=True)}
            else:
                self.map_final = {"step": None, **self.map_quality.measure(self.map, by_depth=True)}
            self.seconds += time.perf_counter() - began
        return self.map_final

    def summary(self) -> dict:
        """values() plus what they were averaged over: frames with depth, the diagnosed
        decisions one by one (predicted and true gains included), the cadence, the seconds
        spent measuring; the map's measurements ("reconstruction": settings, per diagnosed step, final)."""
        reconstruction = None
        if self.map is not None:
            final = self.finish_map()
            quality = self.map_quality
            reconstruction = {
                "taus": list(quality.taus), "sample_stride": quality.stride,
                "sample_points": quality.settings.sample_points,
                "precision_against": "every face of the scene, the ground included",
                "recall_of": "the coverage's ground-truth points (ground excluded)",
                "steps": list(self.map_steps), "final": final, "seconds": quality.seconds}
        return {**self.values(), "depth_frames": len(self.depth_abs_rel), "every": self.every,
                "decisions": list(self.per_step), "seconds": self.seconds,
                **({} if reconstruction is None else {"reconstruction": reconstruction})}
