"""A scene's geometry as parts that each keep their own appearance."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DEFAULT_COLOUR = np.array([180, 170, 150], dtype=np.uint8)


class MeshError(ValueError):
    """A mesh (file or part) cannot be used; the message names it and says why."""


@dataclass(frozen=True)
class MeshPart:
    """One part of a scene with its own appearance.

    vertices: (V, 3) float64 world coordinates (the file's own coordinates,
        node transforms applied).
    faces: (F, 3) int64 indices into vertices.
    Exactly one appearance:
        uv (V, 2) float64 + texture (h, w, 3) uint8 (uv origin at the image's
        bottom-left, OBJ/trimesh convention; uv outside [0, 1] repeats), or
        vertex_colors (V, 3) uint8, or face_colors (F, 3) uint8.
    name: str.
    is_ground: True only for the ground plane added under a scene.
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    vertex_colors: np.ndarray | None = None
    face_colors: np.ndarray | None = None
    is_ground: bool = False

    def __post_init__(self):
        vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        where = f"mesh part {self.name!r}"
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise MeshError(f"{where}: vertices must have shape (V, 3), got {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise MeshError(f"{where}: has no triangle faces (faces shape {faces.shape})")
        if not np.all(np.isfinite(vertices)):
            raise MeshError(f"{where}: vertices contain NaN or infinite values")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise MeshError(f"{where}: face indices out of range for {len(vertices)} vertices")
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        textured = self.uv is not None or self.texture is not None
        kinds = [textured, self.vertex_colors is not None, self.face_colors is not None]
        if sum(kinds) != 1:
            raise MeshError(f"{where}: needs exactly one of uv+texture, vertex_colors, face_colors")
        if textured:
            uv = np.ascontiguousarray(self.uv, dtype=np.float64) if self.uv is not None else None
            texture = self.texture
            if uv is None or texture is None:
                raise MeshError(f"{where}: a texture needs both uv and an image")
            texture = np.ascontiguousarray(texture, dtype=np.uint8)
            if uv.shape != (len(vertices), 2) or not np.all(np.isfinite(uv)):
                raise MeshError(f"{where}: uv must be finite with shape ({len(vertices)}, 2), got {uv.shape}")
            if texture.ndim != 3 or texture.shape[2] != 3 or min(texture.shape[:2]) < 1:
                raise MeshError(f"{where}: texture must be (h, w, 3) uint8, got {texture.shape}")
            object.__setattr__(self, "uv", uv)
            object.__setattr__(self, "texture", texture)
        elif self.vertex_colors is not None:
            colours = np.ascontiguousarray(self.vertex_colors, dtype=np.uint8)
            if colours.shape != (len(vertices), 3):
                raise MeshError(f"{where}: vertex_colors must be ({len(vertices)}, 3), got {colours.shape}")
            object.__setattr__(self, "vertex_colors", colours)
        else:
            colours = np.ascontiguousarray(self.face_colors, dtype=np.uint8)
            if colours.shape != (len(faces), 3):
                raise MeshError(f"{where}: face_colors must be ({len(faces)}, 3), got {colours.shape}")
            object.__setattr__(self, "face_colors", colours)

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) float64 corner coordinates of every face."""
        return self.vertices[self.faces]

    @property
    def appearance(self) -> str:
        """'texture', 'vertex_colors' or 'face_colors'."""
        if self.texture is not None:
            return "texture"
        return "vertex_colors" if self.vertex_colors is not None else "face_colors"

    def transformed(self, world_T_part: np.ndarray) -> "MeshPart":
        """The same part with a rigid/affine 4x4 transform applied to its vertices."""
        vertices = self.vertices @ world_T_part[:3, :3].T + world_T_part[:3, 3]
        faces = self.faces
        if np.linalg.det(world_T_part[:3, :3]) < 0:
            # A mirroring transform flips the winding; keep normals outward.
            faces = faces[:, ::-1]
        return MeshPart(vertices=vertices, faces=faces, name=self.name, uv=self.uv,
                        texture=self.texture, vertex_colors=self.vertex_colors,
                        face_colors=self.face_colors, is_ground=self.is_ground)


@dataclass(frozen=True)
class SceneMesh:
    """All parts of a scene.

    parts: one or more MeshPart.
    source: the file path, or "procedural:<family>:<seed>".
    up_axis: "x" | "y" | "z".
    file_T_world: (4, 4) transform the loader applied to the file's
        coordinates (identity when none); recorded in every output.
    """

    parts: tuple[MeshPart, ...]
    source: str
    up_axis: str
    file_T_world: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self):
        parts = tuple(self.parts)
        if not parts:
            raise MeshError(f"{self.source}: the scene has no mesh parts with faces")
        if self.up_axis not in ("x", "y", "z"):
            raise MeshError(f"{self.source}: up_axis must be 'x', 'y' or 'z', got {self.up_axis!r}")
        transform = np.asarray(self.file_T_world, dtype=np.float64)
        if transform.shape != (4, 4) or not np.all(np.isfinite(transform)):
            raise MeshError(f"{self.source}: file_T_world must be a finite 4x4 matrix")
        object.__setattr__(self, "parts", parts)
        object.__setattr__(self, "file_T_world", transform)

    @property
    def object_parts(self) -> tuple[MeshPart, ...]:
        """The parts that are not the ground plane."""
        return tuple(part for part in self.parts if not part.is_ground)

    @property
    def n_faces(self) -> int:
        return int(sum(len(part.faces) for part in self.parts))

    def bounds(self, include_ground: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(minimum (3,), maximum (3,)) of the vertices actually used by faces."""
        parts = self.parts if include_ground else self.object_parts
        if not parts:
            raise MeshError(f"{self.source}: no non-ground geometry")
        used = [part.vertices[np.unique(part.faces)] for part in parts]
        points = np.concatenate(used)
        return points.min(axis=0), points.max(axis=0)

    def with_parts(self, parts) -> "SceneMesh":
        return SceneMesh(parts=tuple(parts), source=self.source, up_axis=self.up_axis,
                         file_T_world=self.file_T_world)
