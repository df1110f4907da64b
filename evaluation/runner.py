"""Fly every policy from the same seeded starts and measure ground-truth coverage."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from macarons_config.errors import ConfigError
from evaluation.baselines import make_policy
from evaluation.config import LEARNED_POLICIES, EvaluationConfig
from evaluation.coverage import CoverageLengths, CoverageTracker
from evaluation.flight_video import FlightFrames
from evaluation.learning_diagnostics import TrajectoryDiagnostics, decision_candidates
from evaluation.map_tracker import MapSettings
from evaluation.metrics import auc
from evaluation.surface_map import SurfaceMap
from evaluation.surface_points import SurfacePoints, sample_surface_points
from macarons_contracts.policy import Observation, Policy
from scenes.types import Frame


@dataclass(frozen=True)
class Trajectory:
    """One evaluated trajectory.

    frame_world_T_cam: (F, 4, 4) every frame in flight order, F = 1 + steps * n;
    frame_is_pose: (F,) bool, True for pose frames (where coverage is measured);
    frame_step: (F,) int, the NBV step whose flight captured the frame (0: start);
    pose_indices: (steps + 1,) int64 pose-grid indices of the pose frames;
    coverage: (steps + 1,) float64 covered fraction after each pose frame;
    auc: mean of coverage; seconds: wall time of the trajectory;
    diagnostics: the learned planners' learning diagnostics from ground truth
      (evaluation.learning_diagnostics.TrajectoryDiagnostics.summary()), None for the
      other policies or with evaluation.diagnostics_every = 0.
    surface_map: a learned planner's final S_t with its colours (evaluation.surface_map.SurfaceMap)
      when run_trajectory was asked to keep it (the exports read it), else None;
    flight_frames: with surface_map, the pose frames the planner perceived, its depth and the true
      depth beside them (evaluation.flight_video.FlightFrames), else None;
    exports: the files evaluation.exports wrote of it (names, bytes, seconds), else None.
    """

    scene_name: str
    policy: str
    start_number: int
    start_pose: int
    seed: int
    frame_world_T_cam: np.ndarray
    frame_is_pose: np.ndarray
    frame_step: np.ndarray
    pose_indices: np.ndarray
    coverage: np.ndarray
    auc: float
    seconds: float
    diagnostics: dict | None = None
    surface_map: SurfaceMap | None = field(default=None, compare=False, repr=False)
    flight_frames: FlightFrames | None = field(default=None, compare=False, repr=False)
    exports: dict | None = None


def trajectory_seed(base_seed: int, scene_number: int, start_number: int) -> int:
    """Seed shared by every policy on one (scene, start): same draws, fair comparison."""
    sequence = np.random.SeedSequence([base_seed, scene_number, start_number])
    return int(sequence.generate_state(1)[0])


def ground_truth_points(scene, config: EvaluationConfig, scene_number: int) -> SurfacePoints:
    """The scene's ground-truth surface points (N, 3): on the outer surface of
    the non-ground geometry inside the scene box (buried faces excluded)."""
    seed = int(np.random.SeedSequence([config.seed, scene_number]).generate_state(1)[0])
    return sample_surface_points(scene.surface_triangles(), scene.box,
                                 config.coverage.n_points, seed, inside=scene.inside)


def _without_depth(frame: Frame) -> Frame:
    """The frame as an RGB-only policy may see it: depth NaN, mask False, read-only."""
    depth = np.broadcast_to(np.float32(np.nan), frame.depth.shape)
    mask = np.broadcast_to(False, frame.mask.shape)
    return Frame(rgb=frame.rgb, depth=depth, mask=mask, world_T_cam=frame.world_T_cam)


def run_trajectory(scene, policy: Policy, points: SurfacePoints, start_pose: int,
                   config: EvaluationConfig, seed: int, start_number: int = 0,
                   on_step: Callable[[], None] | None = None, keep_map: bool = False) -> Trajectory:
    """Fly ``config.steps`` NBV steps from ``start_pose`` and record coverage.

    Candidates are ``scene.neighbours(pose)``; the flight to the chosen one is
    ``scene.fly(pose, choice, frames_per_step)`` whose last frame is the pose
    frame. Coverage counts pose frames only. A pose without valid neighbours
    keeps the camera where it is (the step repeats the pose frame).

    A learned planner's decisions are diagnosed from ground truth after it has chosen
    (its depth on the frames it was shown, its occupancy, its gains against the true gains
    measured by this trajectory's tracker, and the map S_t it rebuilt against the true surface);
    the diagnostics' seconds count in `seconds`. keep_map: a learned planner's trajectory keeps its
    final S_t, coloured, as `surface_map`, and its perceived pose frames as `flight_frames` (what
    evaluation.exports writes).
    """
    began = time.perf_counter()
    lengths = CoverageLengths.from_config(config.coverage, scene.box.diagonal)
    tracker = CoverageTracker(points.points, scene.K, lengths, config.coverage.variant,
                              points.outward)
    policy.reset(scene.box, seed)
    diagnostics = None
    if policy.name in LEARNED_POLICIES and config.diagnostics_every > 0:
        diagnostics = TrajectoryDiagnostics(scene, tracker, config.diagnostics_every, config.steps,
                                            depth_range=config.coverage.sensor_range,
                                            map_settings=MapSettings(config.reconstruction_tau,
                                                                     config.reconstruction_points))
    surface_map = flight_frames = None
    if policy.name in LEARNED_POLICIES and keep_map:
        surface_map = diagnostics.map if diagnostics is not None else SurfaceMap(scene.box.diagonal, scene.K)
        flight_frames = FlightFrames(scene.box.diagonal, config.coverage.sensor_range * scene.box.diagonal)
    flying = _Flying(scene, policy, tracker, diagnostics, config, surface_map, flight_frames)
    pose = int(start_pose)
    frame = scene.render_pose(pose)
    flying.add(frame.world_T_cam, True, 0)
    visited = [pose]
    coverage = [tracker.add(frame.depth, frame.world_T_cam)]
    recent = (frame,)
    for step in range(1, config.steps + 1):
        target, flight = flying.decide(step, pose, visited, recent, frame)
        frame, recent = flying.capture(flight, target, step)
        pose = target
        visited.append(pose)
        coverage.append(tracker.add(frame.depth, frame.world_T_cam))
        if on_step is not None:
            on_step()
    curve = np.asarray(coverage)
    return Trajectory(
        scene_name=scene.name, policy=policy.name, start_number=start_number,
        start_pose=int(start_pose), seed=seed,
        frame_world_T_cam=np.asarray(flying.world_T_cam), frame_is_pose=np.asarray(flying.is_pose),
        frame_step=np.asarray(flying.frame_step), pose_indices=np.asarray(visited, dtype=np.int64),
        coverage=curve, auc=auc(curve), seconds=time.perf_counter() - began,
        diagnostics=None if diagnostics is None else diagnostics.summary(), surface_map=surface_map,
        flight_frames=flight_frames)


class _Flying:
    """One trajectory's decisions and flights (run_trajectory), and every frame flown:
    world_T_cam, is_pose and frame_step per frame, in flight order; surface_map: the learned
    planner's S_t as it is rebuilt (the diagnostics' own, or one kept for the exports alone)."""

    def __init__(self, scene, policy: Policy, tracker: CoverageTracker,
                 diagnostics: TrajectoryDiagnostics | None, config: EvaluationConfig,
                 surface_map: SurfaceMap | None = None, flight_frames: FlightFrames | None = None):
        self.scene, self.policy, self.tracker = scene, policy, tracker
        self.diagnostics, self.config = diagnostics, config
        self.surface_map, self.flight_frames = surface_map, flight_frames
        self.decisions = 0
        self.grants_truth = policy.uses_ground_truth
        self.world_T_cam, self.is_pose, self.frame_step = [], [], []

    def add(self, world_T_cam: np.ndarray, is_pose: bool, step: int) -> None:
        self.world_T_cam.append(world_T_cam)
        self.is_pose.append(is_pose)
        self.frame_step.append(step)

    def shown(self, frames) -> tuple:
        if not self.policy.needs_frames:
            return ()
        return tuple(frames) if self.grants_truth else tuple(_without_depth(f) for f in frames)

    def decide(self, step: int, pose: int, visited: list, recent: tuple, frame: Frame):
        """(target pose, flight (n, 4, 4)) of NBV step `step` (1-based) from `pose`."""
        scene, policy = self.scene, self.policy
        candidates = np.asarray(scene.neighbours(pose), dtype=np.int64)
        if len(candidates) == 0:
            return pose, np.repeat(frame.world_T_cam[None], self.config.frames_per_step, axis=0)
        observation = Observation(
            step=step - 1, pose_index=pose, visited=tuple(visited), frames=self.shown(recent),
            candidate_world_T_cam=scene.pose_grid.world_T_cam(candidates),
            K=scene.K, height=scene.height, width=scene.width, box=scene.box,
            scene=scene if self.grants_truth else None,
            ground_truth=self.tracker if self.grants_truth else None)
        target = int(policy.choose(observation, candidates))
        if target not in candidates:
            raise RuntimeError(f"policy {policy.name!r} chose pose {target}, "
                               f"not one of the candidates {candidates.tolist()}")
        if self.diagnostics is not None or self.surface_map is not None:
            self._observe(recent, candidates, observation, step - 1)
        return target, scene.fly(pose, target, self.config.frames_per_step)

    def _observe(self, recent: tuple, candidates: np.ndarray, observation: Observation, step: int) -> None:
        """The learned planner decided: its diagnostics and its map see what it perceived. The
        map's capacity is its S_t's, which the planner builds at its first decision."""
        reconstruction = self.policy.reconstruction
        if self.decisions == 0:
            capacity = reconstruction.surface.capacity
            if self.diagnostics is not None:
                self.diagnostics.expect_map(capacity)
            elif self.surface_map is not None:
                self.surface_map.capacity = capacity
        self.decisions += 1
        if self.flight_frames is not None:
            self.flight_frames.add(recent[-1], reconstruction.last_decision.perceived[-1])
        if self.diagnostics is not None:
            _diagnose(self.diagnostics, reconstruction.last_decision, recent, candidates, observation, step)
        else:
            self.surface_map.add(reconstruction.last_decision.perceived)

    def capture(self, flight: np.ndarray, target: int, step: int) -> tuple[Frame, tuple]:
        """Fly `flight` to `target`: (the pose frame, the frames the policy is shown next)."""
        captured = []
        for number, world_T_cam in enumerate(flight):
            last = number == len(flight) - 1
            if last:
                frame = self.scene.render_pose(target)
                captured.append(frame)
            elif self.policy.needs_frames:
                captured.append(self.scene.render(world_T_cam))
            self.add(frame.world_T_cam if last else np.asarray(world_T_cam), last, step)
        return frame, tuple(captured)


def _diagnose(diagnostics: TrajectoryDiagnostics, decision, frames, candidates: np.ndarray,
              observation: Observation, step: int) -> None:
    """The planner perceived `frames` (the runner's copies keep the renderer's depth) and
    then scored some of the candidates: diagnose both."""
    diagnostics.frames(frames, decision.perceived)
    scored = decision_candidates(decision, candidates, observation.candidate_world_T_cam,
                                 observation.box.diagonal)
    diagnostics.decision(step, decision, scored)


def start_poses(scene, n_starts: int) -> np.ndarray:
    """The first n_starts of the scene's seeded start poses."""
    starts = np.asarray(scene.start_poses, dtype=np.int64)
    if len(starts) < n_starts:
        raise ConfigError("evaluation.n_starts",
                          f"asks for {n_starts} starts but scene {scene.name!r} has "
                          f"{len(starts)} start poses")
    return starts[:n_starts]


def evaluate(scenes: Sequence, config: EvaluationConfig,
             on_trajectory: Callable[[Trajectory, object, SurfacePoints], None] | None = None,
             ) -> list[Trajectory]:
    """Every policy from every start of every scene; the same starts, candidate
    sets (the pose grid's neighbours) and seeds for every policy.

    on_trajectory(trajectory, scene, points) is called as each one finishes
    (the task writes its file there, so finished work survives a crash).
    """
    for scene in scenes:
        start_poses(scene, config.n_starts)
    total = len(scenes) * config.n_starts * len(config.policies) * config.steps
    results: list[Trajectory] = []
    count = len(scenes) * config.n_starts * len(config.policies)
    progress = Progress(config.progress, total)
    with progress as advance:
        for scene_number, scene in enumerate(scenes):
            points = ground_truth_points(scene, config, scene_number)
            for start_number, start in enumerate(start_poses(scene, config.n_starts)):
                seed = trajectory_seed(config.seed, scene_number, start_number)
                for name in config.policies:
                    advance(description=f"{scene.name} / {name} / start {start_number}")
                    trajectory = run_trajectory(scene, make_policy(name, config), points,
                                                int(start), config, seed, start_number,
                                                on_step=advance)
                    results.append(trajectory)
                    progress.finished(trajectory, len(results), count)
                    if on_trajectory is not None:
                        on_trajectory(trajectory, scene, points)
    return results


class Progress:
    """Progress over NBV steps: a rich bar on a terminal (when enabled); when stdout is not a
    terminal (a log file, CI, nohup), one plain line per finished trajectory and a heartbeat
    line at most every HEARTBEAT_S seconds, enabled or not."""

    HEARTBEAT_S = 30.0

    def __init__(self, enabled: bool, total: int, stream=None, clock=time.monotonic):
        import sys

        self.stream = sys.stdout if stream is None else stream
        self.enabled = enabled
        # Plain lines whenever stdout is not a terminal (a log must show the run moving);
        # `enabled` (evaluation.progress) switches the terminal's live bar.
        self.plain = not (hasattr(self.stream, "isatty") and self.stream.isatty())
        self.total = total
        self.bar = None
        self.task = None
        self.clock = clock
        self.began = clock()
        self.last_beat = self.began
        self.done = 0
        self.description = ""

    def _print(self, text: str) -> None:
        minutes, seconds = divmod(int(self.clock() - self.began), 60)
        print(f"[{minutes:d}:{seconds:02d}] {text}", file=self.stream, flush=True)

    def finished(self, trajectory: "Trajectory", number: int, count: int) -> None:
        """One line per finished trajectory (plain mode only)."""
        if self.plain:
            self._print(f"trajectory {number}/{count} {trajectory.scene_name} / {trajectory.policy} / start "
                        f"{trajectory.start_number}: AUC {trajectory.auc:.3f}, final coverage "
                        f"{float(trajectory.coverage[-1]):.3f}, {trajectory.seconds:.0f} s")

    def beat(self, trajectories_done: int, trajectories: int) -> None:
        """The heartbeat of trajectories flown elsewhere (plain mode, at most every HEARTBEAT_S)."""
        if self.plain and self.clock() - self.last_beat >= self.HEARTBEAT_S:
            self.last_beat = self.clock()
            self._print(f"{trajectories_done}/{trajectories} trajectories, {self.done}/{self.total} NBV steps "
                        f"of the evaluation done")

    def trajectory_done(self, steps: int, description: str) -> None:
        """A trajectory flown elsewhere (a Ray actor) finished: its steps all at once."""
        self.description = description
        if self.plain:
            self.done += steps
            return
        if self.bar is not None:
            self.bar.update(self.task, description=description)
            self.bar.advance(self.task, steps)

    def __enter__(self):
        if self.enabled and not self.plain:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)
            self.bar = Progress(TextColumn("{task.description}"), BarColumn(),
                                MofNCompleteColumn(), TimeElapsedColumn(),
                                TimeRemainingColumn())
            self.bar.start()
            self.task = self.bar.add_task("evaluation", total=self.total)
        return self.advance

    def advance(self, description: str | None = None):
        if self.plain:
            if description is not None:
                self.description = description
            else:
                self.done += 1
            if self.clock() - self.last_beat >= self.HEARTBEAT_S:
                self.last_beat = self.clock()
                self._print(f"{self.description}: {self.done}/{self.total} NBV steps of the evaluation done")
            return
        if self.bar is None:
            return
        if description is not None:
            self.bar.update(self.task, description=description)
        else:
            self.bar.advance(self.task)

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()
        return False

