"""Ground truth about the training trajectories, by the evaluation's protocol: what the launch
layer hands each explorer (macarons_contracts.ground_truth.GroundTruthLog), logged and never
trained on. The coverage curve of each finished trajectory (train.log_coverage) and the learning
diagnostics of each trajectory (evaluation.diagnostics_every) share the scene's ground-truth
surface points, sampled once per scene and count, seeded by (seed, scene).
"""

from __future__ import annotations

import numpy as np

from evaluation.config import CoverageConfig, DiagnosticsConfig
from evaluation.coverage import CoverageLengths, CoverageTracker
from evaluation.learning_diagnostics import DIAGNOSTIC_KEYS, TrajectoryDiagnostics
from evaluation.map_tracker import MapSettings
from evaluation.metrics import auc
from evaluation.surface_points import sample_surface_points
from macarons_contracts.ground_truth import GroundTruthLog


class ExplorerGroundTruth(GroundTruthLog):
    """coverage: how the coverage curve is measured (None: not logged); diagnostics: the learning
    diagnostics' settings (None: none); seed: the run's; steps: NBV steps per trajectory;
    depth_range: the explorer's sensor range (normalised), the depth diagnostics' range;
    map_capacity: the rows an explorer's S_t may hold (the map quality's sample stride; None: every
    row is measured)."""

    def __init__(self, coverage: CoverageConfig | None, diagnostics: DiagnosticsConfig | None, seed: int,
                 steps: int, depth_range: float, map_capacity: int | None = None):
        self.coverage = coverage
        self.diagnostics_config = diagnostics
        self.seed = int(seed)
        self.steps = int(steps)
        self.depth_range = float(depth_range)
        self.map_capacity = None if map_capacity is None else int(map_capacity)
        self._scene_index: int | None = None
        self._points: dict = {}

    def _ground_truth_points(self, scene, scene_index: int, n_points: int):
        """The scene's ground-truth surface points (evaluation.surface_points), kept for the
        scene flown last only."""
        if scene_index != self._scene_index:
            self._scene_index, self._points = scene_index, {}
        key = (scene_index, n_points)
        if key not in self._points:
            seed = int(np.random.SeedSequence([self.seed, scene_index]).generate_state(1)[0])
            self._points[key] = sample_surface_points(scene.surface_triangles(), scene.box, n_points, seed,
                                                      inside=scene.inside)
        return self._points[key]

    def diagnostics(self, scene, scene_index: int):
        config = self.diagnostics_config
        if config is None:
            return None
        points = self._ground_truth_points(scene, scene_index, config.coverage.n_points)
        tracker = CoverageTracker(points.points, scene.K,
                                  CoverageLengths.from_config(config.coverage, scene.box.diagonal),
                                  config.coverage.variant, points.outward)
        return TrajectoryDiagnostics(scene, tracker, config.every, self.steps, depth_range=self.depth_range,
                                     map_settings=MapSettings(config.reconstruction_tau, config.reconstruction_points),
                                     map_capacity=self.map_capacity)

    def summary(self, scene, scene_index: int, pose_indices, diagnostics: dict | None) -> dict:
        out = {}
        if self.coverage is not None:
            out.update(self._coverage(scene, scene_index, pose_indices))
        if diagnostics is not None:
            out.update({key: diagnostics[key] for key in DIAGNOSTIC_KEYS}, diagnostics=diagnostics)
        return out

    def _coverage(self, scene, scene_index: int, pose_indices) -> dict:
        """Ground-truth coverage after each pose frame."""
        config = self.coverage
        points = self._ground_truth_points(scene, scene_index, config.n_points)
        tracker = CoverageTracker(points.points, scene.K, CoverageLengths.from_config(config, scene.box.diagonal),
                                  config.variant, points.outward)
        curve = []
        for pose in pose_indices:
            frame = scene.render_pose(int(pose))
            curve.append(tracker.add(frame.depth, frame.world_T_cam))
        curve = np.asarray(curve)
        return {"coverage": curve.tolist(), "auc": float(auc(curve))}
