"""One ray-casting acceleration structure over every part of a scene.

The geometry of all parts is concatenated for a single Embree BVH; each
face keeps the index of its part and its index inside that part, so the
renderer can look up the part's own appearance (textures are never merged).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import trimesh
from embreex import mesh_construction, rtcore_scene

from scenes.mesh import SceneMesh

# One ray into each octant, all components of distinct, irrational-looking
# sizes: a ray from a point on a symmetry plane of a box then never grazes an
# edge or vertex exactly (equal components would hit edges at once).
_BASE = np.array([0.3119, 0.5507, 0.7743])
_VOTE_DIRECTIONS = trimesh.util.unitize(np.array([
    np.roll(_BASE, k % 3) * signs for k, signs in enumerate(
        [(1, 1, 1), (-1, 1, -1), (1, -1, -1), (-1, -1, 1), (1, 1, -1), (-1, 1, 1), (1, -1, 1), (-1, -1, -1)])
]))


@dataclass(frozen=True)
class RayHits:
    """First hits of N rays.

    t: (N,) float64 ray parameter of the hit (distance in units of the
        direction's length), inf where nothing is hit.
    face: (N,) int64 index into the concatenated faces, -1 where missed.
    bary_u, bary_v: (N,) float64 barycentrics: point = (1-u-v) a + u b + v c.
    """

    t: np.ndarray
    face: np.ndarray
    bary_u: np.ndarray
    bary_v: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.face >= 0


def _embree_scene(triangles_relative: np.ndarray):
    scene = rtcore_scene.EmbreeScene()
    mesh_construction.TriangleMesh(scene, np.ascontiguousarray(triangles_relative, dtype=np.float32))
    return scene


def is_closed(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Watertight and consistently wound once vertices are merged by position."""
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    return bool(mesh.is_watertight and mesh.is_winding_consistent)


class SceneGeometry:
    """Concatenated triangles of a SceneMesh with one BVH.

    triangles: (F, 3, 3) float64 world corners; face_part (F,) int64 part
    index; face_local (F,) int64 face index inside its part; face_normals
    (F, 3) unit normals (zero for degenerate faces); part_closed (P,) bool.
    Rays are cast in coordinates relative to ``origin`` (the centre of the
    geometry) so float32 Embree keeps its precision far from the world origin.
    """

    def __init__(self, mesh: SceneMesh):
        self.mesh = mesh
        triangles, face_part, face_local = [], [], []
        for index, part in enumerate(mesh.parts):
            triangles.append(part.triangles)
            face_part.append(np.full(len(part.faces), index, dtype=np.int64))
            face_local.append(np.arange(len(part.faces), dtype=np.int64))
        self.triangles = np.concatenate(triangles)
        self.face_part = np.concatenate(face_part)
        self.face_local = np.concatenate(face_local)
        normals = np.cross(self.triangles[:, 1] - self.triangles[:, 0],
                           self.triangles[:, 2] - self.triangles[:, 0])
        lengths = np.linalg.norm(normals, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            self.face_normals = np.where(lengths > 0, normals / lengths, 0.0)
        corners = self.triangles.reshape(-1, 3)
        self.origin = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
        self.scale = float(np.linalg.norm(corners.max(axis=0) - corners.min(axis=0)))
        self.face_is_ground = np.array([mesh.parts[p].is_ground for p in range(len(mesh.parts))])[self.face_part]
        self._all = _embree_scene(self.triangles - self.origin)

    # Embree scenes cannot be pickled; a Scene sent to another process (a Ray
    # worker) rebuilds them there from the triangles.
    _UNPICKLABLE = ("_all", "_open_object", "_closed_components")

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k not in self._UNPICKLABLE}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._all = _embree_scene(self.triangles - self.origin)

    @cached_property
    def part_closed(self) -> np.ndarray:
        return np.array([not part.is_ground and is_closed(part.vertices, part.faces)
                         for part in self.mesh.parts])

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> RayHits:
        """First hits of rays (N, 3) against every part (ground included)."""
        return self._intersect(self._all, origins, directions, None)

    def _intersect(self, scene, origins, directions, face_map) -> RayHits:
        origins = np.broadcast_to(np.asarray(origins, dtype=np.float64), np.shape(directions))
        relative = np.ascontiguousarray(origins - self.origin, dtype=np.float32)
        result = scene.run(relative, np.ascontiguousarray(directions, dtype=np.float32), output=1)
        face = result["primID"].astype(np.int64)
        hit = face >= 0
        if face_map is not None:
            face = np.where(hit, face_map[np.maximum(face, 0)], -1)
        t = np.where(hit, result["tfar"].astype(np.float64), np.inf)
        return RayHits(t=t, face=face, bary_u=result["u"].astype(np.float64),
                       bary_v=result["v"].astype(np.float64))

    @cached_property
    def _open_object(self):
        faces = np.flatnonzero(~self.face_is_ground & ~self.part_closed[self.face_part])
        return (_embree_scene(self.triangles[faces] - self.origin), faces) if len(faces) else None

    @cached_property
    def _closed_components(self) -> list:
        """(AABB min, AABB max, Embree scene, global faces) per connected
        component of the closed parts: each component is a closed surface."""
        components = []
        offset = 0
        for index, part in enumerate(self.mesh.parts):
            n_faces = len(part.faces)
            if self.part_closed[index]:
                merged = trimesh.Trimesh(vertices=part.vertices, faces=part.faces, process=False)
                merged.merge_vertices(merge_tex=True, merge_norm=True)
                labels = trimesh.graph.connected_component_labels(merged.face_adjacency, node_count=n_faces)
                for label in np.unique(labels):
                    faces = offset + np.flatnonzero(labels == label)
                    corners = self.triangles[faces].reshape(-1, 3)
                    components.append((corners.min(axis=0), corners.max(axis=0),
                                       _embree_scene(self.triangles[faces] - self.origin), faces))
            offset += n_faces
        return components

    def inside(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: inside the non-ground geometry.

        Closed (watertight) parts: exact, per connected component (the first
        crossing of a ray from inside is through a back face), so overlapping
        or touching blocks form their union; majority of three rays.
        Open parts (most game and scan assets): a point counts as inside when
        at least 3 of eight rays, and more than meet a front face, first meet
        the back side of a face (rays that escape do not vote).
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        inside = np.zeros(len(points), dtype=bool)
        if len(points) == 0:
            return inside
        if self.part_closed.any():
            inside |= self._closed_inside(points)
        if self._open_object is not None:
            inside |= self._back_face_inside(points)
        return inside

    def _closed_inside(self, points: np.ndarray) -> np.ndarray:
        # From inside a closed surface the first crossing along any ray is an
        # exit, through the back of a face; from outside it is an entry. Testing
        # each component on its own keeps overlapping or touching blocks (a
        # merlon on a wall) exact, where one shared ray count would not be.
        inside = np.zeros(len(points), dtype=bool)
        for low, high, scene, faces in self._closed_components:
            candidates = np.flatnonzero(np.all((points > low) & (points < high), axis=1))
            candidates = candidates[~inside[candidates]]
            if not len(candidates):
                continue
            votes = np.zeros(len(candidates), dtype=np.int64)
            for direction in _VOTE_DIRECTIONS[:3]:
                directions = np.ascontiguousarray(np.broadcast_to(direction, (len(candidates), 3)))
                hits = self._intersect(scene, points[candidates], directions, faces)
                hit = hits.hit
                votes[hit] += (self.face_normals[hits.face[hit]] @ direction) > 0
            inside[candidates[votes >= 2]] = True
        return inside

    def _back_face_inside(self, points: np.ndarray) -> np.ndarray:
        scene, faces = self._open_object
        back = np.zeros(len(points), dtype=np.int64)
        front = np.zeros(len(points), dtype=np.int64)
        for direction in _VOTE_DIRECTIONS:
            directions = np.ascontiguousarray(np.broadcast_to(direction, points.shape))
            hits = self._intersect(scene, points, directions, faces)
            hit = hits.hit
            is_back = (self.face_normals[hits.face[hit]] @ direction) > 0
            back[hit] += is_back
            front[hit] += ~is_back
        # Rays that escape (an asset without a floor, open windows) do not vote:
        # inside means most hits are back faces, seen by at least 3 of 8 rays.
        return (back > front) & (back >= 3)

    def distance_to_surface(self, points: np.ndarray, include_ground: bool = False) -> np.ndarray:
        """(N,) exact distance from each point to the nearest face."""
        faces = np.arange(len(self.triangles)) if include_ground else np.flatnonzero(~self.face_is_ground)
        triangles = self.triangles[faces] - self.origin
        mesh = trimesh.Trimesh(vertices=triangles.reshape(-1, 3),
                               faces=np.arange(3 * len(faces)).reshape(-1, 3), process=False)
        _, distance, _ = trimesh.proximity.closest_point(mesh, np.asarray(points) - self.origin)
        return np.asarray(distance, dtype=np.float64)
