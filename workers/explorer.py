"""The explorer: one trajectory loop that decides, flies, and builds self-supervision.

Per NBV step (paper, "Decision Making" and "Data Collection & Memory Building"):
occupancy of the proxies from S'_t and their histories -> coverage gains of
the candidate poses (valid neighbours, unvisited first) in one batched call
-> fly to the argmax capturing n frames (RGB only) -> per frame: depth from
the last m frames, edge-filtered back-projection, pseudo-GT coverage gain
against S_t -> S_t grows, proxies are carved and their histories updated ->
proxies within the margin of the new surface get their pseudo-GT occupancy
-> a StepRecord, written to the memory when a writer is given.

First step: the depth network needs m earlier frames, so a trajectory begins
with a short flight of `initial_frames` frames from a valid neighbour of the
start pose into it; those frames are depth sources for the start frame only
and are not stored (frame 0 of the memory is the start frame).

Learning diagnostics (run(..., diagnostics=...)): an observer that measures the networks
against ground truth (evaluation.learning_diagnostics.TrajectoryDiagnostics, built by the
caller, e.g. the launch layer's macarons_contracts.ground_truth.GroundTruthLog handed to
workers.service: this room does not read ground truth). It is shown the rendered frames, what was
perceived of them and each Decision after the fact; nothing it computes flows back into the
trajectory, the records or the networks, and it draws none of the explorer's random numbers
(tests/workers/test_rgb_only_guard.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.spatial import cKDTree

from macarons_contracts.ground_truth import TrajectoryObserver
from macarons_contracts.step_record import StepRecord, Trajectory0
from memory_store.records import TrajectoryMeta
from models.config import NETWORK_NAMES, ModelsConfig
from models.device import as_numpy
from models.networks import Networks
from scenes.camera import up_vector
from scenes.scene import Scene
from workers.config import ExplorerConfig
from workers.depth_source import DepthSource, GroundTruthDepth, NetworkDepth
from workers.margins import carving_margin
from workers.reconstruction import Reconstruction, choose_best, unvisited_first
from workers.step_record import StoredSurfaceOrder, coverage_candidates

PHASE_TIMINGS = ("render", "depth", "carving", "occupancy", "coverage", "memory", "diagnostics")


@dataclass(frozen=True)
class ExplorationResult:
    """pose_indices: (steps + 1,) int64 poses of the trajectory (start first);
    records: the StepRecords, one per step; reconstruction: the final state;
    timings: phase -> seconds summed over the trajectory ("diagnostics": time spent in the
    diagnostics observer, 0 without one); diagnostics: the observer's summary() or None."""

    pose_indices: np.ndarray
    records: tuple
    reconstruction: Reconstruction
    start: Trajectory0
    timings: dict
    diagnostics: dict | None = None


@dataclass(frozen=True)
class RecordIds:
    """Who wrote a StepRecord: the explorer, its trajectory and the weights it flew with."""

    explorer_id: int
    trajectory: int
    weights_version: int


@dataclass
class RecordedSurface:
    """What earlier steps' records already hold of S_t / S'_t (rows), and the trajectory's
    stored order of S_t rows (workers.step_record.StoredSurfaceOrder)."""

    order: StoredSurfaceOrder
    surface_rows: int = 0
    filtered_rows: int = 0

    def advance(self, surface) -> None:
        self.surface_rows = surface.count
        self.filtered_rows = len(surface.filtered_rows)


@dataclass
class StepState:
    """One NBV step as its phases build it: perceive sets the inputs (pose, view camera
    `current`, S_t / S'_t row counts, packed histories, occupancy and features); decide the
    target pose and the flight; fly the perceived frames; supervise the margin, the supervised
    queries and the carving (occupied / known) after the frames."""

    step: int
    pose: int
    current: np.ndarray
    inputs_surface: int
    inputs_filtered: int
    history_packed: np.ndarray
    occupancy: torch.Tensor | None = None
    features: torch.Tensor | None = None
    target: int = -1
    flight: np.ndarray | None = None
    perceived: list = field(default_factory=list)
    margin: float = 0.0
    query_index: np.ndarray | None = None
    occupied: np.ndarray | None = None
    known: np.ndarray | None = None


@dataclass
class Cursor:
    """Where one trajectory is, handed from phase to phase: its scene, reconstruction and seeded
    random numbers, the camera (pose index and the world_T_cam of its last frame), the poses
    visited, the records built and what they hold, the phase timings, and the step being built."""

    scene: Scene
    recon: Reconstruction
    rng: np.random.Generator
    trajectory: int
    pose: int
    recorded: RecordedSurface
    diagnostics: TrajectoryObserver | None = None
    current: np.ndarray | None = None
    start: Trajectory0 | None = None
    step: StepState | None = None
    visited: list = field(default_factory=list)
    records: list = field(default_factory=list)
    timings: dict = field(default_factory=lambda: dict.fromkeys(PHASE_TIMINGS, 0.0))

    def timed(self, name: str, fn, *args, **kwargs):
        began = time.perf_counter()
        out = fn(*args, **kwargs)
        self.timings[name] += time.perf_counter() - began
        return out


class Explorer:
    """Explores scenes, one trajectory at a time, with the given networks.

    depth: "network" (the RGB-only default) or "ground_truth" (tests and the
    perfect-depth ablation). writer: a memory_store.MemoryWriter or None.
    on_step: called as on_step(record) after each step is built (and handed to the writer),
    before the next decision: the distributed system pulls newer weights there
    (load_weights applies from the next step on), reports progress and waits on its rate
    limiter; an exception raised by it ends the run (steps already written stay committed).
    """

    def __init__(self, config: ExplorerConfig, models: ModelsConfig, networks: Networks,
                 explorer_id: int = 0, writer=None, depth: str = "network", weights_version: int = 0,
                 on_step=None):
        if depth not in ("network", "ground_truth"):
            raise ValueError(f"depth must be 'network' or 'ground_truth', got {depth!r}")
        self.config = config
        self.models = models
        self.networks = networks
        self.explorer_id = int(explorer_id)
        self.writer = writer
        self.depth_mode = depth
        self.weights_version = int(weights_version)
        self.on_step = on_step

    def load_weights(self, state_dicts: dict, version: int) -> None:
        """New weights (depth, occupancy, coverage state dicts) from the learner; they apply
        from the next NBV step (when called from on_step) or the next run(), whose records
        carry `version` as weights_version."""
        for name in NETWORK_NAMES:
            getattr(self.networks, name).load_state_dict(state_dicts[name])
        self.networks.eval()
        self.weights_version = int(version)

    def depth_source(self) -> DepthSource:
        return GroundTruthDepth() if self.depth_mode == "ground_truth" else NetworkDepth(self.networks.depth)

    def trajectory_rng(self, seed: int) -> np.random.Generator:
        """The trajectory's seeded random numbers (start approach, ties, supervised queries)."""
        return np.random.default_rng(np.random.SeedSequence([int(seed), self.explorer_id, 1]))

    def run(self, scene, start_pose: int, seed: int, trajectory: int = 0, diagnostics=None) -> ExplorationResult:
        """Fly config.steps NBV steps from start_pose in `scene` (seeded).

        diagnostics: None, or an observer with frames(frames, perceived), add_pose_frame(frame),
        decision(step, decision, candidates) and summary() (see the module docstring).
        Each step runs the phases perceive, decide, fly, supervise and record over one Cursor."""
        cursor = self.begin(scene, start_pose, seed, trajectory, diagnostics)
        for step in range(self.config.steps):
            self.perceive(cursor, step)
            self.decide(cursor)
            self.fly(cursor)
            self.supervise(cursor)
            self.record(cursor)
        if self.writer is not None:
            self.writer.end_trajectory()
        return ExplorationResult(pose_indices=np.asarray(cursor.visited, dtype=np.int64),
                                 records=tuple(cursor.records), reconstruction=cursor.recon,
                                 start=cursor.start, timings=cursor.timings,
                                 diagnostics=None if diagnostics is None else diagnostics.summary())

    def begin(self, scene, start_pose: int, seed: int, trajectory: int, diagnostics) -> Cursor:
        """The initial flight into the start pose (sources for the start frame's depth), the
        start frame carved into a fresh reconstruction, and the trajectory begun in the memory."""
        rng = self.trajectory_rng(seed)
        recon = Reconstruction(scene.box, scene.K, scene.height, scene.width, self.config, self.models,
                               self.networks, self.depth_source(), seed=seed)
        cursor = Cursor(scene=scene, recon=recon, rng=rng, trajectory=trajectory, pose=int(start_pose),
                        diagnostics=diagnostics,
                        recorded=RecordedSurface(StoredSurfaceOrder(recon.box_minimum, recon.box_maximum,
                                                                    recon.surface.capacity)))
        pose = cursor.pose
        approach = scene.neighbours(pose)
        origin = int(rng.choice(approach)) if len(approach) else pose
        flight = scene.fly(origin, pose, self.config.initial_frames + 1)
        for world_T_cam in flight[:-1]:
            recon.perceive(cursor.timed("render", scene.render, world_T_cam))
        frame = cursor.timed("render", scene.render_pose, pose)
        first = cursor.timed("depth", recon.perceive, frame)
        if diagnostics is not None:
            cursor.timed("diagnostics", diagnostics.frames, [frame], [first])
            cursor.timed("diagnostics", diagnostics.add_pose_frame, frame)
        cursor.timed("carving", recon.integrate, [first])
        recon.refill(everything=True)
        cursor.current = first.world_T_cam
        cursor.visited.append(pose)
        cursor.start = Trajectory0(
            proxy_xyz=recon.proxies.points.astype(np.float32),
            box=np.stack([scene.box.minimum, scene.box.maximum]),
            scale=np.array([recon.scale]), K=np.asarray(scene.K, dtype=np.float64),
            up=up_vector(scene.up_axis).astype(np.float32),
            rgb=first.rgb, depth=_depth16(first.depth, scene.height, scene.width),
            world_T_cam=first.world_T_cam.astype(np.float32))
        if self.writer is not None:
            cursor.trajectory = self.writer.begin_trajectory(
                TrajectoryMeta(self.explorer_id, scene=scene.name, seed=int(seed),
                               weights_version=self.weights_version,
                               attrs={"start_pose": pose, "depth": self.depth_mode}),
                cursor.start.slot_arrays(), cursor.start.frame0())
        return cursor

    def perceive(self, cursor: Cursor, step: int) -> None:
        """Phase 1: the step's inputs as they are when it decides: S_t / S'_t row counts, the
        proxies' packed histories and their occupancy (self.occupancy)."""
        recon = cursor.recon
        cursor.step = StepState(step=step, pose=cursor.pose, current=cursor.current,
                                inputs_surface=recon.surface.count,
                                inputs_filtered=len(recon.surface.filtered_rows),
                                history_packed=recon.proxies.packed_history())
        cursor.step.occupancy, cursor.step.features = cursor.timed("occupancy", self.occupancy, cursor)

    def occupancy(self, cursor: Cursor):
        """(occupancy (P,), features) of the proxies from S'_t, seen from the step's camera."""
        return cursor.recon.occupancy(cursor.step.current)

    def decide(self, cursor: Cursor) -> None:
        """Phase 2: the next pose among the valid neighbours (unvisited first, self.choose) and
        the flight to it; without neighbours the camera stays where it is."""
        state, scene = cursor.step, cursor.scene
        candidates = np.asarray(scene.neighbours(state.pose), dtype=np.int64)
        if len(candidates):
            state.target = int(self.choose(cursor, unvisited_first(candidates, cursor.visited)))
            state.flight = scene.fly(state.pose, state.target, self.config.frames_per_step)
        else:
            state.target = state.pose
            state.flight = np.repeat(scene.pose_grid.world_T_cam(state.pose)[None], self.config.frames_per_step,
                                     axis=0)

    def choose(self, cursor: Cursor, pool: np.ndarray) -> int:
        """The pose of `pool` with the best predicted coverage gain (seeded ties)."""
        state, recon = cursor.step, cursor.recon
        candidate_poses = np.stack([cursor.scene.pose_grid.world_T_cam(int(c)) for c in pool])
        candidate_poses[:, :3, 3] /= recon.scale
        gains = cursor.timed("coverage", recon.gains, state.current, candidate_poses, state.occupancy,
                             state.features)
        if cursor.diagnostics is not None:
            cursor.timed("diagnostics", cursor.diagnostics.decision, state.step, recon.last_decision, pool)
        return choose_best(pool, gains, cursor.rng)

    def fly(self, cursor: Cursor) -> None:
        """Phase 3: render the flight's frames (the last at the target pose), perceive their
        depth and carve them into the reconstruction."""
        state, scene, recon = cursor.step, cursor.scene, cursor.recon
        frames = [cursor.timed("render", scene.render, world_T_cam) for world_T_cam in state.flight[:-1]]
        frames.append(cursor.timed("render", scene.render_pose, state.target))
        state.perceived = [cursor.timed("depth", recon.perceive, f) for f in frames]
        if cursor.diagnostics is not None:
            cursor.timed("diagnostics", cursor.diagnostics.frames, frames, state.perceived)
            cursor.timed("diagnostics", cursor.diagnostics.add_pose_frame, frames[-1])
        cursor.timed("carving", recon.integrate, state.perceived)

    def supervise(self, cursor: Cursor) -> None:
        """Phase 4: the step's self-supervision: the margin, the supervised proxies near the new
        surface (seeded), their pseudo-GT occupancy; then S'_t is refilled."""
        began = time.perf_counter()
        state, recon, cfg = cursor.step, cursor.recon, self.config
        state.margin = carving_margin(cfg.margin, state.step, cfg.steps, recon.box_longest_side)
        state.query_index = supervised_queries(recon, recon.surface.points[state.inputs_surface:recon.surface.count],
                                               state.margin, cfg.carving_threshold, cfg.occupancy_queries,
                                               cursor.rng)
        state.occupied, state.known = recon.proxies.pseudo_occupancy(cfg.carving_threshold)
        recon.refill(everything=(state.step + 1) % cfg.refill_every == 0)
        cursor.timings["memory"] += time.perf_counter() - began

    def record(self, cursor: Cursor) -> None:
        """Phase 5: the StepRecord, written to the memory and handed to on_step; the camera is
        then at the target pose."""
        began = time.perf_counter()
        state = cursor.step
        record = build_step_record(cursor.recon, RecordIds(self.explorer_id, cursor.trajectory, self.weights_version),
                                   state, cursor.recorded)
        cursor.recorded.advance(cursor.recon.surface)
        if self.writer is not None:
            self.writer.write_step(record.to_memory())
        cursor.timings["memory"] += time.perf_counter() - began
        cursor.records.append(record)
        if self.on_step is not None:
            self.on_step(record)
        cursor.pose = state.target
        cursor.visited.append(cursor.pose)
        cursor.current = state.perceived[-1].world_T_cam


def supervised_queries(recon: Reconstruction, new_surface: np.ndarray, margin: float, carving_threshold: float,
                       limit: int, rng: np.random.Generator) -> np.ndarray:
    """Known proxies within `margin` of the step's new surface points, at most `limit` (seeded)."""
    _, known = recon.proxies.pseudo_occupancy(carving_threshold)
    if len(new_surface) == 0 or margin <= 0:
        return np.zeros(0, dtype=np.int64)
    distance, _ = cKDTree(new_surface).query(recon.proxies.points, k=1, distance_upper_bound=margin)
    chosen = np.flatnonzero(known & np.isfinite(distance))
    if len(chosen) > limit:
        chosen = np.sort(rng.choice(chosen, limit, replace=False))
    return chosen


def build_step_record(recon: Reconstruction, ids: RecordIds, state: StepState,
                      recorded: RecordedSurface) -> StepRecord:
    """The StepRecord of one NBV step (layout and replay recipe: macarons_contracts/step_record.py).

    state.occupancy (P,) and state.history_packed (P, B) as they were when the step decided (its
    start); state.occupied / known (P,) bool the carving after its frames; recorded: the rows of
    S_t / S'_t already recorded by earlier steps and the trajectory's stored order of S_t rows
    (this step's new rows are added to it)."""
    cfg = recon.config
    height, width = recon.height, recon.width
    query_index, history_packed, occupied = state.query_index, state.history_packed, state.occupied
    q = cfg.occupancy_queries
    padded_index = np.full(q, -1, dtype=np.int32)
    padded_index[:len(query_index)] = query_index
    targets = np.zeros(q, dtype=np.uint8)
    targets[:len(query_index)] = occupied[query_index]
    query_history = np.zeros((q, history_packed.shape[1]), dtype=np.uint8)
    query_history[:len(query_index)] = history_packed[query_index]
    surface, written_surface = recon.surface, recorded.surface_rows
    stored = recorded.order.add(written_surface, surface.points[written_surface:surface.count])
    poses = np.stack([p.world_T_cam for p in state.perceived])
    coverage_cameras = np.concatenate([state.current[None], poses]).astype(np.float32)
    occupancy16 = np.asarray(as_numpy(state.occupancy), dtype=np.float16)
    coverage_index = coverage_candidates(recon.proxies.points, occupancy16,
                                         coverage_cameras if cfg.coverage_proxies == "frustums" else None,
                                         recon.K, height, width, cfg.sensor_range,
                                         recon.models.coverage.occupancy_threshold)
    return StepRecord(
        explorer_id=int(ids.explorer_id), trajectory=int(ids.trajectory), step=int(state.step),
        weights_version=int(ids.weights_version),
        rgb=np.stack([p.rgb for p in state.perceived]),
        depth=np.stack([_depth16(p.depth, height, width) for p in state.perceived]),
        world_T_cam=poses.astype(np.float32),
        view_world_T_cam=state.current.astype(np.float32),
        pose_index=np.array([state.pose, state.target], dtype=np.int64),
        margin=np.array([state.margin], dtype=np.float32),
        inputs_surface_rows=np.array([state.inputs_surface], dtype=np.int64),
        inputs_filtered_rows=np.array([state.inputs_filtered], dtype=np.int64),
        query_index=padded_index,
        query_count=np.array([len(query_index)], dtype=np.int64),
        query_occupancy=targets,
        query_history=query_history,
        proxy_carving=(state.known.astype(np.uint8) + occupied.astype(np.uint8)),
        coverage_world_T_cam=coverage_cameras,
        coverage_target=np.array([0.0] + [p.gain for p in state.perceived], dtype=np.float32),
        surface_xyz=surface.points[written_surface:surface.count][stored],
        surface_frame=surface.frame[written_surface:surface.count][stored],
        filtered_row=recorded.order.stored(surface.filtered_rows[recorded.filtered_rows:]).astype(np.int32),
        coverage_index=coverage_index.astype(np.int32),
        coverage_occupancy=occupancy16[coverage_index],
        coverage_history=history_packed[coverage_index],
    )


def _depth16(depth, height: int, width: int) -> np.ndarray:
    if depth is None:
        return np.zeros((height, width), dtype=np.float16)
    return np.asarray(depth, dtype=np.float16)
