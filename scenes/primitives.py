"""Closed (watertight, outward-wound) building blocks for procedural scenes,
z-up, and the triplanar UV mapping that textures them."""

from __future__ import annotations

import numpy as np
import trimesh
from shapely.geometry import Point, Polygon
from shapely.geometry import box as rectangle

from scenes.mesh import MeshPart

_SECTIONS = 16


def _placed(mesh: trimesh.Trimesh, centre, yaw_deg: float = 0.0) -> trimesh.Trimesh:
    transform = trimesh.transformations.rotation_matrix(np.deg2rad(yaw_deg), [0, 0, 1])
    transform[:3, 3] = centre
    mesh.apply_transform(transform)
    return mesh


def block(size, centre, yaw_deg: float = 0.0) -> trimesh.Trimesh:
    """Box of size (sx, sy, sz) whose bottom face is centred on `centre`."""
    size = np.asarray(size, dtype=np.float64)
    mesh = trimesh.creation.box(extents=size)
    mesh.apply_translation([0, 0, size[2] / 2])
    return _placed(mesh, centre, yaw_deg)


def column(radius: float, height: float, centre, sections: int = _SECTIONS) -> trimesh.Trimesh:
    """Vertical cylinder standing on `centre`."""
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    mesh.apply_translation([0, 0, height / 2])
    return _placed(mesh, centre)


def cone(radius: float, height: float, centre, sections: int = _SECTIONS) -> trimesh.Trimesh:
    return _placed(trimesh.creation.cone(radius=radius, height=height, sections=sections), centre)


def dome(radius: float, centre, rise: float = 1.0, sections: int = _SECTIONS) -> trimesh.Trimesh:
    """Closed half-spheroid (flat base) of given radius, height rise * radius."""
    angles = np.linspace(0.0, np.pi / 2, 7)
    profile = np.concatenate([[[0.0, 0.0]], np.stack([radius * np.cos(angles),
                                                       rise * radius * np.sin(angles)], axis=1)])
    profile[-1, 0] = 0.0
    return _placed(trimesh.creation.revolve(profile, sections=sections), centre)


def _extruded(polygon: Polygon, thickness: float, centre, yaw_deg: float) -> trimesh.Trimesh:
    """Extrude a profile drawn in (horizontal, up) across `thickness`, standing upright."""
    mesh = trimesh.creation.extrude_polygon(polygon, thickness)
    mesh.apply_translation([0, 0, -thickness / 2])
    # Profile y becomes world up; the extrusion runs along world -y.
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return _placed(mesh, centre, yaw_deg)


def arch_wall(width: float, height: float, thickness: float, opening_width: float,
              opening_height: float, centre, yaw_deg: float = 0.0, openings: int = 1) -> trimesh.Trimesh:
    """A wall pierced by `openings` round-headed arches, along local x."""
    wall = rectangle(-width / 2, 0, width / 2, height)
    pitch = width / openings
    radius = opening_width / 2
    spring = max(opening_height - radius, 0.05 * height)
    for k in range(openings):
        x = -width / 2 + (k + 0.5) * pitch
        hole = rectangle(x - radius, -1.0, x + radius, spring).union(
            Point(x, spring).buffer(radius, quad_segs=4))
        wall = wall.difference(hole)
    return _extruded(wall, thickness, centre, yaw_deg)


def gable(width: float, depth: float, rise: float, centre, yaw_deg: float = 0.0) -> trimesh.Trimesh:
    """Triangular prism roof: ridge along local y, base width along x."""
    profile = Polygon([(-width / 2, 0), (width / 2, 0), (0, rise)])
    return _extruded(profile, depth, centre, yaw_deg + 90.0)


def stairs(width: float, steps: int, step_run: float, step_rise: float, centre,
           yaw_deg: float = 0.0) -> trimesh.Trimesh:
    """A flight of steps climbing along local +x, `width` wide."""
    points = [(0.0, 0.0)]
    for k in range(steps):
        points += [(k * step_run, (k + 1) * step_rise), ((k + 1) * step_run, (k + 1) * step_rise)]
    points += [(steps * step_run, 0.0)]
    profile = Polygon(points)
    return _extruded(profile, width, centre, yaw_deg + 90.0)


def crenellations(length: float, thickness: float, merlon: float, centre, yaw_deg: float = 0.0):
    """Merlons (small blocks) along local x on top of a wall whose top is at centre."""
    count = max(2, int(length / (2 * merlon)))
    pitch = length / count
    return [block((merlon, thickness, merlon), [-length / 2 + (k + 0.5) * pitch, 0, 0])
            .apply_transform(_yaw_about(centre, yaw_deg)) for k in range(count)]


def _yaw_about(centre, yaw_deg):
    transform = trimesh.transformations.rotation_matrix(np.deg2rad(yaw_deg), [0, 0, 1])
    transform[:3, 3] = centre
    return transform


def triplanar_part(meshes: list[trimesh.Trimesh], texture: np.ndarray, texel_size: float,
                   name: str) -> MeshPart:
    """One part from closed meshes, UV-mapped by projecting each face on the
    world plane facing it (side faces keep v along up, so courses stay level).

    texel_size: world length covered by one repeat of the texture.
    Vertices are not shared between faces (each face has its own projection);
    watertightness is judged after merging by position.
    """
    triangles = np.concatenate([m.triangles for m in meshes])
    normals = np.concatenate([m.face_normals for m in meshes])
    dominant = np.argmax(np.abs(normals), axis=1)
    corners = triangles.reshape(-1, 3)
    axis = np.repeat(dominant, 3)
    u_axis = np.where(axis == 0, 1, 0)
    v_axis = np.where(axis == 2, 1, 2)
    rows = np.arange(len(corners))
    uv = np.stack([corners[rows, u_axis], corners[rows, v_axis]], axis=1) / texel_size
    faces = np.arange(len(corners)).reshape(-1, 3)
    return MeshPart(vertices=corners, faces=faces, name=name, uv=uv, texture=texture)
