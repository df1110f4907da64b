"""Memory replay: the loss of each network on a batch sampled from the memory.

Each function rebuilds the network's inputs exactly as the explorer had them at the
step (recipe in macarons_contracts/step_record.py; occupancy and coverage inputs by
models.view_inputs, the explorer's own builder), optionally augmented (learner.augmentation),
and returns a differentiable scalar. Pure functions of (networks, batch, settings).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch

from learner.augmentation import (colour_jitter, flip_images, jitter_factors, mirror_history_bins,
                                  mirror_points, mirror_world_T_cam, turn_about_up)
from learner.config import AugmentationConfig
from learner.hint_cache import HintCache, window_sweep, window_tensors
from memory_store.batch import Batch, SamplingKind
from models.camera_history import unpack_history
from models.candidate_gains import candidate_gains
from models.config import ModelsConfig
from models.coverage_net import coverage_loss
from models.depth_loss import depth_loss
from models.device import module_device
from models.view_inputs import ViewInputs, view_inputs
from scenes.camera import invert_rigid


@dataclass(frozen=True)
class ReplaySettings:
    """What replay needs besides the networks: image size, K (3, 3) (pixels),
    depth sources m, sensor range (normalised), models config, augmentation (or None);
    distant_steps: K of the coverage replay's distant cameras (learner.distant_cameras; 0: the
    step's own cameras only, as the paper's main setup), epsilon: the explorer's coverage-gain
    cell (normalised, explorer.epsilon), with which replay counts their gains (needed when
    distant_steps > 0)."""

    height: int
    width: int
    K: np.ndarray
    sources: int
    sensor_range: float
    models: ModelsConfig
    augmentation: AugmentationConfig | None
    distant_steps: int = 0
    epsilon: float | None = None


def sampling_kinds(sources: int) -> dict[str, SamplingKind]:
    """The sampler kinds of the three networks (m previous frames + the next one for depth)."""
    return {
        "depth": SamplingKind("window", ("rgb", "world_T_cam"), previous=sources, following=1),
        "occupancy": SamplingKind("step", ("proxy_xyz", "up", "view_world_T_cam", "query_history", "query_index",
                                           "query_count", "query_occupancy", "inputs_filtered_rows",
                                           "surface_xyz", "filtered_row")),
        "coverage": SamplingKind("step", ("proxy_xyz", "up", "coverage_index", "coverage_occupancy",
                                          "coverage_history", "view_world_T_cam", "coverage_world_T_cam",
                                          "coverage_target")),
    }


def _uniform(generator: torch.Generator) -> float:
    """One uniform draw in [0, 1), made where the generator lives (learner.device)."""
    return float(torch.rand(1, generator=generator, device=generator.device))


def _mirrored(settings: ReplaySettings, generator: torch.Generator) -> bool:
    aug = settings.augmentation
    return aug is not None and _uniform(generator) < aug.mirror_probability


@dataclass(frozen=True)
class SceneAugmentation:
    """How one replayed item's 3D inputs are transformed: mirrored across x = 0, then turned
    by `angle` radians about the scene's up axis through the current camera's centre."""

    mirror: bool = False
    angle: float = 0.0


def draw_scene_augmentation(settings: ReplaySettings, generator: torch.Generator) -> SceneAugmentation:
    aug = settings.augmentation
    if aug is None:
        return SceneAugmentation()
    mirror = _uniform(generator) < aug.mirror_probability
    turn = _uniform(generator) < aug.rotation_probability
    angle = 2 * np.pi * _uniform(generator) if turn else 0.0
    return SceneAugmentation(mirror=mirror, angle=angle)


def depth_replay_loss(net, batch: Batch, settings: ReplaySettings, generator: torch.Generator,
                      hints: HintCache | None = None) -> torch.Tensor:
    """depth_loss on B windows: target frame m, sources 0..m-1 for the network, and the
    m previous plus the next frame for the photometric loss. Tensors go where the network is.

    Augmentation (settings.augmentation): an item is mirrored with its poses (images, loss and
    hint alike). Colour jitter changes what the network sees, never what the loss compares: the
    photometric error, auto-masking, smoothness edges and Depth Hints use the stored colours
    (Monodepth2's and Depth Hints' convention: the jittered "color_aug" goes into the networks,
    the loss reads "color"), so a window's hints do not change from one replay to the next.
    Before, the loss compared the jittered frames; a sweep of jittered frames moves the winning
    plane on 45 % of the pixels, 84 % of them in flat colour (sky), where every plane ties within
    the jitter's rounding noise, and 12 % of the textured ones (docs/models.md, "What a depth
    update costs").

    hints: where each window's hint comes from: a learner.hint_cache.HintCache (swept once per
    stored window, flipped for a mirrored item), or None: swept here, on the window as the loss
    sees it, at every call."""
    device = module_device(net)
    rgb = np.asarray(batch.arrays["rgb"])                       # (B, m + 2, H, W, 3) uint8
    poses = np.asarray(batch.arrays["world_T_cam"], dtype=np.float64)
    m = settings.sources
    stored, seen, world_T_cams, mirrored = [], [], [], []
    for i in range(batch.size):
        item_rgb, item_poses = rgb[i], poses[i]
        mirrored.append(_mirrored(settings, generator))
        if mirrored[-1]:
            item_rgb, item_poses = flip_images(item_rgb), mirror_world_T_cam(item_poses)
        frames, item_world_T_cams = window_tensors(item_rgb, item_poses, device)
        stored.append(frames)
        if settings.augmentation is not None:
            frames = colour_jitter(frames, jitter_factors(settings.augmentation, generator))
        seen.append(frames)
        world_T_cams.append(item_world_T_cams)
    stored, seen, world_T_cams = torch.stack(stored), torch.stack(seen), torch.stack(world_T_cams)
    K = torch.from_numpy(np.asarray(settings.K, dtype=np.float32)).to(device).expand(batch.size, 3, 3)
    target_pose = world_T_cams[:, m]
    prediction = net(seen[:, m], seen[:, :m], target_pose, world_T_cams[:, :m], K)
    loss_sources = torch.cat([stored[:, :m], stored[:, m + 1:]], dim=1)
    loss_poses = torch.cat([world_T_cams[:, :m], world_T_cams[:, m + 1:]], dim=1)
    cfg = settings.models.depth
    hint = None
    if cfg.hint_planes and hints is None:
        hint = window_sweep(stored, world_T_cams, K, m, cfg)
    elif cfg.hint_planes:
        hint_depth, hint_error = hints.hints(batch, device)
        flip = torch.tensor(mirrored, device=device)
        hint = (torch.where(flip[:, None, None, None], hint_depth.flip(-1), hint_depth),
                torch.where(flip[:, None, None], hint_error.flip(-1), hint_error))
    return depth_loss(prediction, stored[:, m], loss_sources, target_pose, loss_poses, K, cfg.d_min, cfg.d_max,
                      cfg.ssim_weight, cfg.smoothness_weight, spacing=cfg.output_spacing,
                      automask=cfg.automask, hint=hint).total


def _view_inputs(proxy_xyz, history_packed, view_world_T_cam, settings: ReplaySettings,
                 augment: SceneAugmentation, up=None, surface=None, device=None) -> tuple[ViewInputs, np.ndarray]:
    """(the view-space inputs of models.view_inputs, cam_T_world (4, 4)) of stored proxies, their
    packed histories and S'_t (surface, or None) seen from the step's camera; the augmentation
    transforms the world-space inputs and cam_T_world maps the (augmented) scene into view space."""
    history_cfg = settings.models.history
    history = unpack_history(history_packed, history_cfg.num_bins)
    points = np.asarray(proxy_xyz, dtype=np.float64)
    view = np.asarray(view_world_T_cam, dtype=np.float64)
    if augment.mirror:
        points, view = mirror_points(points), mirror_world_T_cam(view)
        history = history[:, torch.from_numpy(mirror_history_bins(history_cfg.elevation_bins,
                                                                  history_cfg.azimuth_bins))]
        surface = None if surface is None else mirror_points(surface)
    cam_T_world = invert_rigid(view)
    if augment.angle:
        if up is None:
            raise ValueError("turning replayed inputs needs the scene's up vector (slot array 'up')")
        up = mirror_points(np.asarray(up, dtype=np.float64)) if augment.mirror else np.asarray(up, dtype=np.float64)
        cam_T_world = cam_T_world @ turn_about_up(up, augment.angle, view[:3, 3])
    return view_inputs(cam_T_world, points, history, history_cfg, surface=surface, device=device), cam_T_world


def occupancy_item_inputs(batch: Batch, i: int, settings: ReplaySettings,
                          augment: SceneAugmentation = SceneAugmentation(), device=None):
    """(query (Q, 3), surface (S, 3), features (Q, n_sh), target (Q,)) of item i in the view
    space of its step, as the explorer had them at the step's start, on `device` (None: the
    CPU); None when the step has no query or S'_t was empty."""
    count = int(batch.arrays["query_count"][i][0])
    filtered = batch.ragged["filtered_row"].item(i)[:int(batch.arrays["inputs_filtered_rows"][i][0])]
    if count == 0 or len(filtered) == 0:
        return None
    query_index = np.asarray(batch.arrays["query_index"][i][:count], dtype=np.int64)
    inputs, _ = _view_inputs(
        batch.arrays["proxy_xyz"][i][query_index], batch.arrays["query_history"][i][:count],
        batch.arrays["view_world_T_cam"][i], settings, augment, batch.arrays["up"][i],
        surface=np.asarray(batch.ragged["surface_xyz"].item(i)[filtered], dtype=np.float32), device=device)
    target = torch.from_numpy(np.asarray(batch.arrays["query_occupancy"][i][:count], dtype=np.float32)).to(device)
    return inputs.query, inputs.surface, inputs.features, target


def occupancy_replay_loss(net, batch: Batch, settings: ReplaySettings,
                          generator: torch.Generator) -> torch.Tensor | None:
    """MSE between predicted occupancy of the step's queries and their pseudo-GT, inputs
    (S'_t, histories, view space) as of the step's start. None if no item has queries
    and a surface."""
    losses, device = [], module_device(net)
    for i in range(batch.size):
        inputs = occupancy_item_inputs(batch, i, settings, draw_scene_augmentation(settings, generator), device)
        if inputs is None:
            continue
        query, surface, features, target = inputs
        predicted = net(query[None], surface[None], torch.tensor([surface.shape[0]], device=device),
                        features[None])[0]
        losses.append(torch.mean((predicted - target) ** 2))
    return torch.stack(losses).mean() if losses else None


def coverage_item_gains(net, batch: Batch, i: int, settings: ReplaySettings, generator: torch.Generator,
                        augment: SceneAugmentation = SceneAugmentation()) -> torch.Tensor:
    """(n + 1 + D,) predicted gains of item i's cameras (current camera first, then the n captured
    frames, then its D distant cameras when the batch has them: coverage_targets), from its
    inputs as the explorer had them (optionally augmented), on the network's device."""
    device = module_device(net)
    K = torch.from_numpy(np.asarray(settings.K, dtype=np.float32)).to(device)
    # The proxies the frustum sampler can draw (the explorer stored exactly those).
    index = np.asarray(batch.ragged["coverage_index"].item(i), dtype=np.int64)
    inputs, cam_T_world = _view_inputs(
        batch.arrays["proxy_xyz"][i][index], batch.ragged["coverage_history"].item(i),
        batch.arrays["view_world_T_cam"][i], settings, augment, batch.arrays["up"][i], device=device)
    cameras = np.asarray(batch.arrays["coverage_world_T_cam"][i], dtype=np.float64)
    if "distant_world_T_cam" in batch.ragged:
        cameras = np.concatenate([cameras, np.asarray(batch.ragged["distant_world_T_cam"].item(i), np.float64)])
    if augment.mirror:
        cameras = mirror_world_T_cam(cameras)
    view_T_cameras = torch.from_numpy((cam_T_world @ cameras).astype(np.float32)).to(device)
    occupancy = torch.from_numpy(np.asarray(batch.ragged["coverage_occupancy"].item(i), dtype=np.float32)).to(device)
    return candidate_gains(net, inputs.query, occupancy, inputs.features, view_T_cameras, K, settings.height,
                           settings.width, generator, max_depth=settings.sensor_range).gains


def coverage_replay_loss(net, batch: Batch, settings: ReplaySettings,
                         generator: torch.Generator) -> torch.Tensor | None:
    """coverage_loss between the predicted gains of the step's cameras (current camera
    first, then the n captured frames) and their pseudo-GT gains, over the items whose
    gains are not all zero; None when no item has one.

    An all-zero target teaches nothing: the loss is scale-free, so any non-negative
    prediction scores exactly 1 with a zero gradient. In the five kept trajectories of a
    15-minute perfect-depth cpu run, 44-75 % of the steps were such (50-82 % after step 20:
    the camera flies where S_t already is); averaging them in only shrank the step of the
    informative ones."""
    losses = []
    for i in range(batch.size):
        target = coverage_targets(batch, i)
        if not np.any(target > 0):
            continue
        augment = draw_scene_augmentation(settings, generator)
        gains = coverage_item_gains(net, batch, i, settings, generator, augment)
        losses.append(coverage_loss(gains[None], torch.from_numpy(target).to(gains.device)[None]))
    return torch.stack(losses).mean() if losses else None


def coverage_targets(batch: Batch, i: int) -> np.ndarray:
    """(n + 1 + D,) float32 pseudo-GT gains of item i's cameras in coverage_item_gains' order."""
    target = np.asarray(batch.arrays["coverage_target"][i], dtype=np.float32)
    if "distant_target" in batch.ragged:
        target = np.concatenate([target, np.asarray(batch.ragged["distant_target"].item(i), np.float32)])
    return target


LOSSES = {"depth": depth_replay_loss, "occupancy": occupancy_replay_loss, "coverage": coverage_replay_loss}


def replay_settings(explorer, models, camera, augmentation: AugmentationConfig | None,
                    distant_steps: int = 0) -> ReplaySettings:
    """ReplaySettings from the explorer, models and camera configs (scenes.config.CameraConfig)."""
    from scenes.camera import intrinsics

    return ReplaySettings(height=camera.height, width=camera.width,
                          K=intrinsics(camera.height, camera.width, camera.fov_deg),
                          sources=models.depth.num_sources, sensor_range=explorer.sensor_range,
                          models=models, augmentation=augmentation, distant_steps=int(distant_steps),
                          epsilon=float(explorer.epsilon))


def newest_occupancy_targets(store, batch: Batch) -> np.ndarray:
    """(B, Q) uint8 occupancy targets of an occupancy batch's queries as carved by the newest
    committed step of their trajectory (paper: stored points' values are updated as the
    camera sees more); an item whose slot was reused meanwhile, or whose query was never
    carved, keeps the target stored with its step."""
    from memory_store import DamagedStoreError, newest_step, read_held_step_array

    targets = np.array(batch.arrays["query_occupancy"], dtype=np.uint8, copy=True)
    ids = batch.ids
    for i in range(batch.size):
        explorer, slot, generation = int(ids.explorer_id[i]), int(ids.slot[i]), int(ids.generation[i])
        newest = newest_step(store, explorer, slot, generation)
        if newest is None or newest <= int(ids.step[i]):
            continue
        try:
            carving = read_held_step_array(store, explorer, slot, generation, "proxy_carving", newest)
        except DamagedStoreError as error:
            # The targets stored with the item's own step were read and verified with it; a
            # damaged newer carving row only stops them from being updated.
            _warn_once(("carving", explorer, slot, generation, newest),
                       f"occupancy targets of explorer {explorer} slot {slot} not updated: {error}")
            continue
        if carving is None:
            continue                                   # reused while reading
        count = int(batch.arrays["query_count"][i][0])
        index = np.asarray(batch.arrays["query_index"][i][:count], dtype=np.int64)
        state = carving[index]
        targets[i, :count] = np.where(state == 0, targets[i, :count], (state == 2).astype(np.uint8))
    return targets


_warned: set[tuple] = set()


def _warn_once(key: tuple, message: str) -> None:
    if key not in _warned:
        _warned.add(key)
        logging.getLogger(__name__).warning(message)


def with_arrays(batch: Batch, **arrays) -> Batch:
    """The batch with some arrays replaced."""
    return Batch(kind=batch.kind, arrays={**batch.arrays, **arrays}, ragged=batch.ragged, ids=batch.ids)
