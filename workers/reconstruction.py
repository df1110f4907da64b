"""One trajectory's reconstruction state and the decisions made from it.

Shared by the explorer (training, self-supervision) and the MACARONS planner
(evaluation): frames come in as RGB + pose, their depth comes from a
DepthSource, the edge-filtered depth is back-projected into S_t, proxies are
carved and their camera histories updated, and candidate poses are scored with
the occupancy and coverage networks in the current camera's view space.

All state is in normalised units: world positions divided by the scene box
diagonal (`scale`), as the networks expect (docs/models.md).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from models.candidate_gains import candidate_gains
from models.config import ModelsConfig
from models.depth_points import edge_filter_mask, sample_surface_points
from models.networks import Networks
from models.view_inputs import view_inputs
from scenes.camera import invert_rigid
from scenes.types import Box, Frame
from workers.config import ExplorerConfig
from workers.depth_source import DepthSource, rgb_tensor
from workers.proxies import ProxyState, sample_proxies
from workers.surface_cloud import SurfaceCloud


def normalised_pose(world_T_cam: np.ndarray, scale: float) -> np.ndarray:
    """The same camera with its translation divided by the scene scale (4, 4) float64."""
    pose = np.array(world_T_cam, dtype=np.float64)
    pose[..., :3, 3] /= scale
    return pose


@dataclass(frozen=True)
class Perceived:
    """One captured frame after perception.

    rgb: (H, W, 3) uint8; world_T_cam: (4, 4) normalised pose;
    depth: (H, W) float32 normalised depth as predicted (None when the frame had no
      depth, e.g. no source frame yet);
    usable_depth: (H, W) float32 the depth trusted for carving and back-projection: 0 at
      and beyond the sensor range and the depth source's far limit (sky);
    points: (M, 3) float32 back-projected, edge-filtered points within sensor range;
    gain: pseudo-GT coverage gain against S_t as it was before integration.
    """

    rgb: np.ndarray
    world_T_cam: np.ndarray
    depth: np.ndarray | None
    usable_depth: np.ndarray | None
    points: np.ndarray
    gain: int


@dataclass(frozen=True)
class Decision:
    """What one scoring of candidates computed, kept for the ground-truth learning
    diagnostics (evaluation/learning_diagnostics.py); nothing reads it back to decide.

    perceived: the frames perceived since the previous decision, in order (Perceived);
    view_world_T_cam: (4, 4) normalised camera the decision was made in;
    candidate_world_T_cam: (C, 4, 4) normalised candidate cameras, in the order of gains;
    gains: (C,) float64 predicted coverage gains;
    occupancy: (P,) float32 predicted occupancy of the proxies it used;
    proxy_xyz: (P, 3) float64 normalised proxy positions.
    Arrays are read-only copies, so no reader can change what the trajectory goes on with.
    """

    perceived: tuple
    view_world_T_cam: np.ndarray
    candidate_world_T_cam: np.ndarray
    gains: np.ndarray
    occupancy: np.ndarray
    proxy_xyz: np.ndarray


def _frozen(array) -> np.ndarray:
    copy = np.array(array)
    copy.flags.writeable = False
    return copy


class Reconstruction:
    """S_t, S'_t and the proxies of one trajectory, fed frame by frame.

    last_decision: the Decision of the latest gains() call (None before the first).
    """

    def __init__(self, box: Box, K: np.ndarray, height: int, width: int, config: ExplorerConfig,
                 models: ModelsConfig, networks: Networks, depth_source: DepthSource, seed: int,
                 max_frames: int | None = None):
        self.config = config
        self.models = models
        self.networks = networks
        self.depth_source = depth_source
        # Tensors and the generator live where the networks are (explorer.device); what the
        # memory and the carving read comes back to the CPU as numpy.
        self.device = networks.device
        self.K = np.asarray(K, dtype=np.float64)
        self.K_torch = torch.from_numpy(self.K.astype(np.float32)).to(self.device)
        self.height, self.width = int(height), int(width)
        self.scale = box.diagonal
        self.box_minimum = box.minimum / self.scale
        self.box_maximum = box.maximum / self.scale
        self.box_longest_side = float(np.max(box.extent) / self.scale)
        sequence = np.random.SeedSequence([int(seed), 0x5EED])
        self.rng = np.random.default_rng(sequence.spawn(1)[0])
        self.generator = torch.Generator(device=self.device).manual_seed(int(sequence.generate_state(1)[0]))
        self.proxies = ProxyState(sample_proxies(self.box_minimum, self.box_maximum, config.proxies,
                                                 self.rng),
                                  models.history.elevation_bins, models.history.azimuth_bins)
        points_per_frame = int(config.point_fraction * self.height * self.width)
        if max_frames is None:
            max_frames = config.initial_frames + 1 + config.steps * config.frames_per_step
        capacity = config.surface_capacity or max_frames * points_per_frame
        self.surface = SurfaceCloud(self.box_minimum, self.box_maximum, config.cells,
                                    config.cell_capacity, config.epsilon, capacity,
                                    seed=int(self.rng.integers(1 << 31)))
        self.sources: deque = deque(maxlen=max(1, models.depth.num_sources))
        self.frames_seen = 0
        self.last_decision: Decision | None = None
        self._perceived_since_decision: list[Perceived] = []

    # ---- perception ------------------------------------------------------------------
    def perceive(self, frame: Frame, keep_as_source: bool = True) -> Perceived:
        """Depth, filtering and back-projection of one frame; S_t is left unchanged.

        The frame then becomes a source of the next frames' depth.
        """
        world_T_cam = normalised_pose(frame.world_T_cam, self.scale)
        depth = self.depth_source.depth(frame, world_T_cam, list(self.sources), self.K, self.scale)
        points = np.zeros((0, 3), dtype=np.float32)
        gain = 0
        usable = None
        if depth is not None:
            usable, points = self.surface_points(frame, world_T_cam, depth, self.config.point_fraction,
                                                 self.generator)
            gain = self.surface.coverage_gain(points)
        if keep_as_source:
            self.sources.append((rgb_tensor(frame.rgb).to(self.device), world_T_cam))
        perceived = Perceived(rgb=frame.rgb, world_T_cam=world_T_cam, depth=depth, usable_depth=usable,
                              points=points, gain=gain)
        self._perceived_since_decision.append(perceived)
        return perceived

    def surface_points(self, frame: Frame, world_T_cam: np.ndarray, depth: np.ndarray, fraction: float,
                       generator: torch.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(usable depth (H, W) float32: 0 at or beyond the sensor range and the depth source's
        far limit, back-projected points (M, 3) float32): `fraction` of the edge-filtered pixels
        of a frame's normalised depth, drawn with `generator`. Reads no state it changes."""
        limit = min(self.config.sensor_range, self.depth_source.far_limit)
        usable = np.where(depth < limit, depth, 0.0).astype(np.float32)
        depth_t = torch.from_numpy(usable).to(self.device)
        rgb = rgb_tensor(frame.rgb).to(self.device)
        mask = edge_filter_mask(depth_t[None], rgb[None])[0]
        points = sample_surface_points(depth_t, torch.from_numpy(world_T_cam.astype(np.float32)).to(self.device),
                                       self.K_torch, mask, fraction, generator).cpu().numpy()
        return usable, points

    def integrate(self, perceived: list[Perceived]) -> tuple[int, int]:
        """Add the frames' points to S_t, carve the proxies and update their histories
        with the frames' depth maps. Returns the rows [a, b) added to S_t."""
        start = self.surface.count
        depths, poses = [], []
        for item in perceived:
            self.surface.add(item.points, self.frames_seen)
            self.frames_seen += 1
            if item.usable_depth is not None:
                depths.append(item.usable_depth)
                poses.append(item.world_T_cam)
        cfg = self.config
        self.proxies.integrate(depths, poses, self.K, cfg.sensor_range, cfg.carving_tolerance,
                               cfg.history_tolerance)
        return start, self.surface.count

    def refill(self, everything: bool) -> np.ndarray:
        """Offer pending S_t points to the cells of S'_t; returns the rows that joined."""
        return self.surface.offer(None if everything else self.config.refill_points)

    # ---- decision --------------------------------------------------------------------
    @torch.no_grad()
    def occupancy(self, world_T_cam: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(occupancy (P,), history features (P, n_sh)) of the proxies, predicted in the
        view space of the camera world_T_cam (normalised); inputs by models.view_inputs, as
        replay rebuilds them."""
        inputs = view_inputs(invert_rigid(world_T_cam), self.proxies.points_torch, self.proxies.history,
                             self.models.history, surface=self.surface.filtered(), device=self.device)
        surface = inputs.surface
        occupancy = self.networks.occupancy(inputs.query[None], surface[None],
                                            torch.tensor([surface.shape[0]], device=self.device),
                                            inputs.features[None])[0]
        return occupancy, inputs.features

    @torch.no_grad()
    def drawn_gains(self, world_T_cam: np.ndarray, candidate_world_T_cam: np.ndarray, occupancy: torch.Tensor,
                    features: torch.Tensor, generator: torch.Generator) -> np.ndarray:
        """(C,) float64 gains of gains(), with the frustum draws taken from `generator`; records
        nothing."""
        cam_T_world = invert_rigid(world_T_cam)
        view_T_candidates = torch.from_numpy((cam_T_world @ candidate_world_T_cam).astype(np.float32)).to(self.device)
        query = view_inputs(cam_T_world, self.proxies.points_torch, device=self.device).query
        result = candidate_gains(self.networks.coverage, query, occupancy, features, view_T_candidates,
                                 self.K_torch, self.height, self.width, generator,
                                 max_depth=self.config.sensor_range)
        return result.gains.cpu().numpy().astype(np.float64)

    @torch.no_grad()
    def gains(self, world_T_cam: np.ndarray, candidate_world_T_cam: np.ndarray,
              occupancy: torch.Tensor, features: torch.Tensor) -> np.ndarray:
        """(C,) predicted coverage gains of candidate cameras (C, 4, 4) (normalised),
        all in one batched call, in the view space of world_T_cam; kept as last_decision."""
        gains = self.drawn_gains(world_T_cam, candidate_world_T_cam, occupancy, features, self.generator)
        self.last_decision = Decision(
            perceived=tuple(self._perceived_since_decision), view_world_T_cam=_frozen(world_T_cam),
            candidate_world_T_cam=_frozen(candidate_world_T_cam), gains=_frozen(gains),
            occupancy=_frozen(occupancy.cpu().numpy()), proxy_xyz=_frozen(self.proxies.points))
        self._perceived_since_decision = []
        return gains


def choose_best(candidates: np.ndarray, gains: np.ndarray, rng: np.random.Generator) -> int:
    """The candidate with the largest gain; a seeded draw among ties, and among all
    candidates when none scores above zero."""
    gains = np.asarray(gains, dtype=np.float64)
    if not np.any(gains > 0):
        return int(rng.choice(candidates))
    top = candidates[gains >= gains.max()]
    return int(rng.choice(top))


def unvisited_first(candidates: np.ndarray, visited) -> np.ndarray:
    """Unvisited candidates, or all of them when every one was visited (REFERENCE)."""
    fresh = candidates[~np.isin(candidates, np.asarray(list(visited), dtype=np.int64))]
    return fresh if len(fresh) else candidates
