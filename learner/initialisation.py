"""The short initialisation of the occupancy and coverage networks on simple meshes with
perfect data (paper appendix, "Initializing the neural modules"): a few iterations on
procedurally generated cube meshes, with exact occupancy and exact coverage gains.

A scene is a few random axis-aligned cubes in a box of diagonal 1 (normalised units).
Its surface cloud S is sampled on the cube faces; proxies are uniform in the box and
occupied iff inside a cube. A set of cameras around the box look at random points of
it; the first is the current camera (view space), its histories come from the
cameras that see each proxy unoccluded, and the coverage target of each camera is the
number of surface points it sees that the current camera does not (0 for itself).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import trimesh

from learner.config import InitialisationConfig
from models.camera_history import empty_history, update_history
from scenes.camera import project, world_T_cam_from_pose

BOX_HALF = 0.5 / np.sqrt(3.0)  # the box [-h, h]^3 has diagonal 1


@dataclass(frozen=True)
class CubeScene:
    """surface: (S, 3) points on the cubes; proxies: (P, 3); occupied: (P,) bool;
    world_T_cam: (C, 4, 4) cameras, the current one first; sees_surface: (C, S) bool;
    sees_proxy: (C, P) bool; all normalised."""

    surface: np.ndarray
    proxies: np.ndarray
    occupied: np.ndarray
    world_T_cam: np.ndarray
    sees_surface: np.ndarray
    sees_proxy: np.ndarray

    @property
    def coverage_target(self) -> np.ndarray:
        """(C,) points each camera sees beyond what the current camera sees."""
        new = self.sees_surface & ~self.sees_surface[0]
        return new.sum(axis=1).astype(np.float32)


def _visible(mesh: trimesh.Trimesh, points: np.ndarray, world_T_cam: np.ndarray, K: np.ndarray,
             height: int, width: int, max_depth: float) -> np.ndarray:
    uv, z = project(points, world_T_cam, K)
    u, v = uv[:, 0], uv[:, 1]
    seen = (z > 1e-6) & (z <= max_depth) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    index = np.flatnonzero(seen)
    if len(index):
        centre = world_T_cam[:3, 3]
        direction = centre - points[index]
        distance = np.linalg.norm(direction, axis=1)
        direction /= distance[:, None]
        origins = points[index] + direction * 1e-4
        hit_ray, _, locations = mesh.ray.intersects_id(origins, direction, multiple_hits=False,
                                                       return_locations=True)
        blocked = np.zeros(len(index), dtype=bool)
        if len(hit_ray):
            hit_distance = np.linalg.norm(locations - origins[hit_ray], axis=1)
            blocked[hit_ray[hit_distance < distance[hit_ray] - 2e-4]] = True
        seen[index[blocked]] = False
    return seen


def cube_scene(config: InitialisationConfig, K: np.ndarray, height: int, width: int, max_depth: float,
               rng: np.random.Generator) -> CubeScene:
    """One random scene of config.cubes cubes with its perfect data."""
    cubes = []
    for _ in range(config.cubes):
        side = rng.uniform(0.15, 0.4) * 2 * BOX_HALF
        centre = rng.uniform(-BOX_HALF + side / 2, BOX_HALF - side / 2, size=3)
        cubes.append((centre, side))
    mesh = trimesh.util.concatenate([trimesh.creation.box(extents=[s, s, s],
                                                          transform=trimesh.transformations.translation_matrix(c))
                                     for c, s in cubes])
    surface, _ = trimesh.sample.sample_surface(mesh, config.surface_points, seed=int(rng.integers(2**31)))
    proxies = rng.uniform(-BOX_HALF, BOX_HALF, size=(config.proxies, 3))
    occupied = np.zeros(len(proxies), dtype=bool)
    for centre, side in cubes:
        occupied |= np.all(np.abs(proxies - centre) <= side / 2, axis=1)
    poses = []
    for _ in range(config.cameras):
        azimuth = rng.uniform(-180, 180)
        radius = rng.uniform(1.2, 1.8) * BOX_HALF * np.sqrt(2)
        position = np.array([radius * np.cos(np.radians(azimuth)), radius * np.sin(np.radians(azimuth)),
                             rng.uniform(-0.5, 1.0) * BOX_HALF])
        look = rng.uniform(-0.3, 0.3, size=3) * BOX_HALF - position
        elevation = np.degrees(np.arcsin(look[2] / np.linalg.norm(look)))
        heading = np.degrees(np.arctan2(look[1], look[0]))
        poses.append(world_T_cam_from_pose(position, elevation, heading, "z"))
    poses = np.stack(poses).astype(np.float64)
    sees_surface = np.stack([_visible(mesh, surface, p, K, height, width, max_depth) for p in poses])
    sees_proxy = np.stack([_visible(mesh, proxies, p, K, height, width, max_depth) for p in poses])
    return CubeScene(surface=np.asarray(surface, dtype=np.float64), proxies=proxies, occupied=occupied,
                     world_T_cam=poses, sees_surface=sees_surface, sees_proxy=sees_proxy)


def cube_histories(scene: CubeScene, elevation_bins: int, azimuth_bins: int) -> torch.Tensor:
    """(P, E*A) bool: directions to every camera that sees each proxy (occluded ones
    excluded, proxies inside a cube seen where the ray reaches them first)."""
    history = empty_history(len(scene.proxies), elevation_bins, azimuth_bins)
    return update_history(history, torch.from_numpy(scene.proxies.astype(np.float32)),
                          torch.from_numpy(scene.world_T_cam[:, :3, 3].astype(np.float32)),
                          torch.from_numpy(scene.sees_proxy), elevation_bins, azimuth_bins)
