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

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from macarons_contracts.step_record import StepRecord, Trajectory0
from memory_store.records import TrajectoryMeta
from models.config import ModelsConfig
from models.networks import Networks
from scenes.camera import up_vector
from workers.config import ExplorerConfig
from workers.depth_source import DepthSource, GroundTruthDepth, NetworkDepth
from workers.margins import carving_margin
from workers.reconstruction import Reconstruction, choose_best, unvisited_first
from workers.step_record import StoredSurfaceOrder, coverage_candidates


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
        for name in ("depth", "occupancy", "coverage"):
            getattr(self.networks, name).load_state_dict(state_dicts[name])
        self.networks.eval()
        self.weights_version = int(version)

    def depth_source(self) -> DepthSource:
        return GroundTruthDepth() if self.depth_mode == "ground_truth" else NetworkDepth(self.networks.depth)

    def run(self, scene, start_pose: int, seed: int, trajectory: int = 0, diagnostics=None) -> ExplorationResult:
        """Fly config.steps NBV steps from start_pose in `scene` (seeded).

        diagnostics: None, or an observer with frames(frames, perceived), add_pose_frame(frame),
        decision(step, decision, candidates) and summary() (see the module docstring)."""
        import time

        cfg = self.config
        timings = {name: 0.0 for name in ("render", "depth", "carving", "occupancy", "coverage",
                                          "memory", "diagnostics")}

        def timed(name, fn, *args, **kwargs):
            began = time.perf_counter()
            out = fn(*args, **kwargs)
            timings[name] += time.perf_counter() - began
            return out

        rng = np.random.default_rng(np.random.SeedSequence([int(seed), self.explorer_id, 1]))
        recon = Reconstruction(scene.box, scene.K, scene.height, scene.width, cfg, self.models,
                               self.networks, self.depth_source(), seed=seed)
        pose = int(start_pose)
        # Initial flight into the start pose: sources for the start frame's depth.
        approach = scene.neighbours(pose)
        origin = int(rng.choice(approach)) if len(approach) else pose
        flight = scene.fly(origin, pose, cfg.initial_frames + 1)
        for world_T_cam in flight[:-1]:
            recon.perceive(timed("render", scene.render, world_T_cam))
        frame = timed("render", scene.render_pose, pose)
        first = timed("depth", recon.perceive, frame)
        if diagnostics is not None:
            timed("diagnostics", diagnostics.frames, [frame], [first])
            timed("diagnostics", diagnostics.add_pose_frame, frame)
        timed("carving", recon.integrate, [first])
        recon.refill(everything=True)
        start = Trajectory0(
            proxy_xyz=recon.proxies.points.astype(np.float32),
            box=np.stack([scene.box.minimum, scene.box.maximum]),
            scale=np.array([recon.scale]), K=np.asarray(scene.K, dtype=np.float64),
            up=up_vector(scene.up_axis).astype(np.float32),
            rgb=first.rgb, depth=_depth16(first.depth, scene.height, scene.width),
            world_T_cam=first.world_T_cam.astype(np.float32))
        if self.writer is not None:
            trajectory = self.writer.begin_trajectory(
                TrajectoryMeta(self.explorer_id, scene=scene.name, seed=int(seed),
                               weights_version=self.weights_version,
                               attrs={"start_pose": pose, "depth": self.depth_mode}),
                start.slot_arrays(), start.frame0())

        surface_order = StoredSurfaceOrder(recon.box_minimum, recon.box_maximum, recon.surface.capacity)
        visited = [pose]
        records = []
        written_surface = 0
        written_filtered = 0
        current = first.world_T_cam
        for step in range(cfg.steps):
            inputs_surface = recon.surface.count
            inputs_filtered = len(recon.surface.filtered_rows)
            history_packed = recon.proxies.packed_history()
            occupancy, features = timed("occupancy", recon.occupancy, current)
            candidates = np.asarray(scene.neighbours(pose), dtype=np.int64)
            if len(candidates):
                pool = unvisited_first(candidates, visited)
                candidate_poses = np.stack([scene.pose_grid.world_T_cam(int(c)) for c in pool])
                candidate_poses[:, :3, 3] /= recon.scale
                gains = timed("coverage", recon.gains, current, candidate_poses, occupancy, features)
                if diagnostics is not None:
                    timed("diagnostics", diagnostics.decision, step, recon.last_decision, pool)
                target = choose_best(pool, gains, rng)
                flight = scene.fly(pose, target, cfg.frames_per_step)
            else:
                target = pose
                flight = np.repeat(scene.pose_grid.world_T_cam(pose)[None], cfg.frames_per_step, axis=0)
            frames = [timed("render", scene.render, world_T_cam) for world_T_cam in flight[:-1]]
            frames.append(timed("render", scene.render_pose, target))
            perceived = [timed("depth", recon.perceive, f) for f in frames]
            if diagnostics is not None:
                timed("diagnostics", diagnostics.frames, frames, perceived)
                timed("diagnostics", diagnostics.add_pose_frame, frames[-1])
            timed("carving", recon.integrate, perceived)
            began = time.perf_counter()
            margin = carving_margin(cfg.margin, step, cfg.steps, recon.box_longest_side)
            query_index = self._supervised_queries(recon, recon.surface.points[inputs_surface:recon.surface.count],
                                                   margin, rng)
            occupied, known = recon.proxies.pseudo_occupancy(cfg.carving_threshold)
            recon.refill(everything=(step + 1) % cfg.refill_every == 0)
            record = self._record(
                trajectory, step, recon, perceived, current, pose, target, margin, inputs_surface,
                inputs_filtered, occupancy, history_packed, query_index, occupied, known,
                written_surface, written_filtered, surface_order)
            written_surface = recon.surface.count
            written_filtered = len(recon.surface.filtered_rows)
            if self.writer is not None:
                self.writer.write_step(record.to_memory())
            timings["memory"] += time.perf_counter() - began
            records.append(record)
            if self.on_step is not None:
                self.on_step(record)
            pose = target
            visited.append(pose)
            current = perceived[-1].world_T_cam
        if self.writer is not None:
            self.writer.end_trajectory()
        return ExplorationResult(pose_indices=np.asarray(visited, dtype=np.int64), records=tuple(records),
                                 reconstruction=recon, start=start, timings=timings,
                                 diagnostics=None if diagnostics is None else diagnostics.summary())

    def _supervised_queries(self, recon: Reconstruction, new_surface: np.ndarray, margin: float,
                            rng: np.random.Generator) -> np.ndarray:
        return supervised_queries(recon, new_surface, margin, self.config.carving_threshold,
                                  self.config.occupancy_queries, rng)

    def _record(self, trajectory, step, recon, perceived, current, pose, target, margin,
                inputs_surface, inputs_filtered, occupancy, history_packed, query_index, occupied,
                known, written_surface, written_filtered, surface_order) -> StepRecord:
        return build_step_record(
            recon, self.explorer_id, trajectory, step, self.weights_version, perceived, current, pose, target,
            margin, inputs_surface, inputs_filtered, occupancy.numpy(), history_packed, query_index, occupied,
            known, written_surface, written_filtered, surface_order)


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


def build_step_record(recon: Reconstruction, explorer_id: int, trajectory: int, step: int, weights_version: int,
                      perceived: list, current: np.ndarray, pose: int, target: int, margin: float,
                      inputs_surface: int, inputs_filtered: int, occupancy: np.ndarray,
                      history_packed: np.ndarray, query_index: np.ndarray, occupied: np.ndarray,
                      known: np.ndarray, written_surface: int, written_filtered: int,
                      surface_order: StoredSurfaceOrder) -> StepRecord:
    """The StepRecord of one NBV step (layout and replay recipe: macarons_contracts/step_record.py).

    occupancy (P,) and history_packed (P, B) as they were when the step decided (its start);
    occupied / known (P,) bool the carving after its frames; written_*: rows of S_t / S'_t
    already recorded by earlier steps; surface_order: the trajectory's stored order of S_t
    rows (this step's new rows are added to it)."""
    cfg = recon.config
    height, width = recon.height, recon.width
    q = cfg.occupancy_queries
    padded_index = np.full(q, -1, dtype=np.int32)
    padded_index[:len(query_index)] = query_index
    targets = np.zeros(q, dtype=np.uint8)
    targets[:len(query_index)] = occupied[query_index]
    query_history = np.zeros((q, history_packed.shape[1]), dtype=np.uint8)
    query_history[:len(query_index)] = history_packed[query_index]
    surface = recon.surface
    stored = surface_order.add(written_surface, surface.points[written_surface:surface.count])
    poses = np.stack([p.world_T_cam for p in perceived])
    coverage_cameras = np.concatenate([current[None], poses]).astype(np.float32)
    occupancy16 = np.asarray(occupancy, dtype=np.float16)
    coverage_index = coverage_candidates(recon.proxies.points, occupancy16, coverage_cameras, recon.K, height, width,
                                         cfg.sensor_range, recon.models.coverage.occupancy_threshold)
    return StepRecord(
        explorer_id=int(explorer_id), trajectory=int(trajectory), step=int(step),
        weights_version=int(weights_version),
        rgb=np.stack([p.rgb for p in perceived]),
        depth=np.stack([_depth16(p.depth, height, width) for p in perceived]),
        world_T_cam=poses.astype(np.float32),
        view_world_T_cam=current.astype(np.float32),
        pose_index=np.array([pose, target], dtype=np.int64),
        margin=np.array([margin], dtype=np.float32),
        inputs_surface_rows=np.array([inputs_surface], dtype=np.int64),
        inputs_filtered_rows=np.array([inputs_filtered], dtype=np.int64),
        query_index=padded_index,
        query_count=np.array([len(query_index)], dtype=np.int64),
        query_occupancy=targets,
        query_history=query_history,
        proxy_carving=(known.astype(np.uint8) + occupied.astype(np.uint8)),
        coverage_world_T_cam=coverage_cameras,
        coverage_target=np.array([0.0] + [p.gain for p in perceived], dtype=np.float32),
        surface_xyz=surface.points[written_surface:surface.count][stored],
        surface_frame=surface.frame[written_surface:surface.count][stored],
        filtered_row=surface_order.stored(surface.filtered_rows[written_filtered:]).astype(np.int32),
        coverage_index=coverage_index.astype(np.int32),
        coverage_occupancy=occupancy16[coverage_index],
        coverage_history=history_packed[coverage_index],
    )


def _depth16(depth, height: int, width: int) -> np.ndarray:
    if depth is None:
        return np.zeros((height, width), dtype=np.float16)
    return np.asarray(depth, dtype=np.float16)


def fresh_explorer(config: ExplorerConfig, models: ModelsConfig, seed: int = 0, **kwargs) -> Explorer:
    """An explorer with freshly initialised (seeded) networks."""
    return Explorer(config, models, Networks.fresh(models, seed), **kwargs)
