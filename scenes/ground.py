"""A textured ground plane added under a scene, so views are not mostly sky."""

from __future__ import annotations

import numpy as np

from scenes.camera import AXES, horizontal_axes, up_vector
from scenes.mesh import MeshPart, SceneMesh
from scenes.textures import ground as ground_texture
from scenes.types import Box

# Texture repeats per box width: fine enough for matching, coarse enough
# not to alias at the cpu preset's image size.
_TILES_PER_BOX = 3.0


def ground_plane(box: Box, up_axis: str, half_size: float, seed: int) -> MeshPart:
    """A square (2 triangles, normal up) just below the box bottom, centred under it.

    half_size: half the side, in world units. The plane sits 1e-4 box
    diagonals below the box so coplanar bases of the geometry do not z-fight.
    """
    up = up_vector(up_axis)
    e1, e2 = horizontal_axes(up_axis)
    level = box.minimum[AXES[up_axis]] - 1e-4 * box.diagonal
    centre = box.centre - (box.centre @ up) * up + level * up
    corners = np.array([centre + half_size * (s1 * e1 + s2 * e2)
                        for s1, s2 in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    # (e1, e2, up) is right-handed, so counter-clockwise in (e1, e2) faces up.
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
    tile = max(float(np.max(box.extent @ np.stack([e1, e2]).T)), 1e-12) / _TILES_PER_BOX
    uv = np.stack([(corners - centre) @ e1, (corners - centre) @ e2], axis=1) / tile
    texture = ground_texture(np.random.default_rng(seed))
    return MeshPart(vertices=corners, faces=faces, name="ground", uv=uv, texture=texture, is_ground=True)


def with_ground(mesh: SceneMesh, box: Box, half_size: float, seed: int = 0) -> SceneMesh:
    """The mesh with a ground plane part appended (any earlier ground replaced)."""
    parts = [part for part in mesh.parts if not part.is_ground]
    parts.append(ground_plane(box, mesh.up_axis, half_size, seed))
    return mesh.with_parts(parts)
