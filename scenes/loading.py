"""Mesh files (any format trimesh reads) to a SceneMesh of parts.

Each geometry of a file keeps its own appearance (UV + texture image, vertex
colours or face colours): concatenating a multi-texture glTF into one
trimesh would lose all but one texture.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from scenes.mesh import DEFAULT_COLOUR, MeshError, MeshPart, SceneMesh

# glTF is y-up by specification; OBJ exporters mostly write y-up too, while
# PLY/STL/OFF come from scanners and CAD tools that are usually z-up.
_AUTO_UP = {".glb": "y", ".gltf": "y", ".obj": "y"}


def auto_up_axis(path: str | Path) -> str:
    """The up axis assumed for a file when the config says 'auto'."""
    return _AUTO_UP.get(Path(path).suffix.lower(), "z")


def load_mesh(path: str | Path, up_axis: str = "auto") -> SceneMesh:
    """Read a mesh file as a SceneMesh in the file's own coordinates.

    Node transforms of scene files are applied (they are part of the file's
    geometry); nothing is re-centred or scaled, so file_T_world is identity.
    Raises MeshError naming the file when it is missing, unreadable, has no
    faces or has non-finite vertices.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: mesh file not found")
    try:
        loaded = trimesh.load(str(path), force="scene", process=False)
    except Exception as error:  # trimesh raises many types for bad files
        raise MeshError(f"{path}: cannot be read as a mesh ({type(error).__name__}: {error})") from error
    axis = auto_up_axis(path) if up_axis == "auto" else up_axis
    return mesh_from_trimesh(loaded, source=str(path), up_axis=axis)


def mesh_from_trimesh(obj, source: str = "trimesh", up_axis: str = "z",
                      name: str | None = None) -> SceneMesh:
    """Convert a trimesh.Trimesh or trimesh.Scene to a SceneMesh.

    For a Scene, every geometry instance in its graph becomes one part with
    the node's world transform applied. Non-triangle geometry (paths, point
    clouds) is ignored.
    """
    if isinstance(obj, trimesh.Trimesh):
        instances = [(name or "mesh", np.eye(4), obj)]
    elif isinstance(obj, trimesh.Scene):
        instances = []
        for node in obj.graph.nodes_geometry:
            world_T_node, geometry_name = obj.graph[node]
            geometry = obj.geometry.get(geometry_name)
            if isinstance(geometry, trimesh.Trimesh):
                instances.append((str(node), np.asarray(world_T_node, dtype=np.float64), geometry))
    else:
        raise MeshError(f"{source}: expected a trimesh Trimesh or Scene, got {type(obj).__name__}")
    parts = []
    for part_name, world_T_node, geometry in instances:
        if geometry.faces is None or len(geometry.faces) == 0:
            continue
        try:
            part = part_from_trimesh(geometry, part_name)
            if not np.allclose(world_T_node, np.eye(4)):
                part = part.transformed(world_T_node)
        except MeshError as error:
            raise MeshError(f"{source}: {error}") from error
        parts.append(part)
    if not parts:
        raise MeshError(f"{source}: contains no triangle faces")
    return SceneMesh(parts=tuple(parts), source=source, up_axis=up_axis, file_T_world=np.eye(4))


def _image_rgb(image) -> np.ndarray | None:
    if image is None:
        return None
    if hasattr(image, "convert"):
        return np.asarray(image.convert("RGB"), dtype=np.uint8)
    array = np.asarray(image)
    if array.ndim == 2:
        array = np.repeat(array[..., None], 3, axis=2)
    return np.ascontiguousarray(array[..., :3]).astype(np.uint8)


def _material_texture_and_colour(material):
    """(texture image (h,w,3) uint8 or None, base colour (3,) uint8 or None)."""
    if material is None:
        return None, None
    if isinstance(material, trimesh.visual.material.PBRMaterial):
        texture = _image_rgb(material.baseColorTexture)
        factor = material.baseColorFactor
        colour = None if factor is None else np.asarray(factor, dtype=np.float64)[:3]
        if colour is not None and colour.max() <= 1.0:
            colour = colour * 255.0
        # A grey factor only dims a texture; trimesh writes 0.4 grey by default
        # (the shared monuments carry it), which would render them at 40%
        # brightness, so only a tinted factor is applied to a texture.
        tinted = colour is not None and np.ptp(colour) > 0.5
        if texture is not None and tinted:
            texture = np.clip(texture * (colour / 255.0), 0, 255).astype(np.uint8)
        return texture, None if colour is None else np.clip(colour, 0, 255).astype(np.uint8)
    texture = _image_rgb(getattr(material, "image", None))
    colour = getattr(material, "main_color", None)
    return texture, None if colour is None else np.asarray(colour)[:3].astype(np.uint8)


def part_from_trimesh(geometry: trimesh.Trimesh, name: str) -> MeshPart:
    """One MeshPart from one trimesh geometry, keeping its appearance."""
    vertices = np.asarray(geometry.vertices, dtype=np.float64)
    faces = np.asarray(geometry.faces, dtype=np.int64)
    visual = geometry.visual
    if isinstance(visual, trimesh.visual.TextureVisuals):
        texture, colour = _material_texture_and_colour(visual.material)
        uv = visual.uv
        if texture is not None and uv is not None and len(uv) == len(vertices):
            return MeshPart(vertices=vertices, faces=faces, name=name,
                            uv=np.asarray(uv, dtype=np.float64), texture=texture)
        colour = DEFAULT_COLOUR if colour is None else colour
        return MeshPart(vertices=vertices, faces=faces, name=name,
                        face_colors=np.tile(colour, (len(faces), 1)))
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind == "vertex":
        return MeshPart(vertices=vertices, faces=faces, name=name,
                        vertex_colors=np.asarray(visual.vertex_colors)[:, :3])
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind == "face":
        return MeshPart(vertices=vertices, faces=faces, name=name,
                        face_colors=np.asarray(visual.face_colors)[:, :3])
    return MeshPart(vertices=vertices, faces=faces, name=name,
                    face_colors=np.tile(DEFAULT_COLOUR, (len(faces), 1)))
