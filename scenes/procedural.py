"""Procedural training scenes from a seed: compositions of towers, walls,
arches, domes, colonnades and stairs, z-up, every surface textured.

Families differ in layout, not just parameters:
* castle: a curtain wall with crenellations, corner towers with roofs, an
  arched gate, a keep, stairs up to the gate;
* temple: a stepped platform, a colonnade round a cella, a pediment roof,
  sometimes a round domed shrine (tholos) beside it;
* village: houses with gable roofs along streets, an arcade, a domed bell
  tower, stairs and low walls.
Each material is one part (its own texture); each building block is closed,
so the parts are watertight and Scene.inside is exact.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import trimesh

from scenes.config import FAMILIES
from scenes.mesh import MeshError, SceneMesh
from scenes.primitives import (arch_wall, block, column, cone, crenellations, dome, gable,
                               stairs, triplanar_part)
from scenes.textures import material_texture


class _Builder:
    """Collects closed meshes per material, then textures each material once."""

    def __init__(self, rng: np.random.Generator, unit: float):
        self.rng = rng
        self.unit = unit
        self.meshes: dict[str, list[trimesh.Trimesh]] = defaultdict(list)

    def add(self, material: str, *meshes):
        for mesh in meshes:
            if isinstance(mesh, list):
                self.meshes[material].extend(mesh)
            else:
                self.meshes[material].append(mesh)

    def parts(self, yaw_deg: float, scale: float):
        transform = trimesh.transformations.rotation_matrix(np.deg2rad(yaw_deg), [0, 0, 1])
        transform[:3, :3] *= scale
        result = []
        for material in sorted(self.meshes):
            meshes = [m.copy().apply_transform(transform) for m in self.meshes[material]]
            texture = material_texture(material, self.rng)
            # A texture repeat spans ~4 base units: bricks stay a few pixels tall at cpu size.
            result.append(triplanar_part(meshes, texture, 4.0 * self.unit * scale, material))
        return result


def _tower(b: _Builder, centre, radius, height, wall: str, roof: str, rng):
    b.add(wall, column(radius, height, centre))
    top = np.array(centre, dtype=np.float64) + [0, 0, height]
    if rng.random() < 0.5:
        b.add(roof, cone(radius * 1.2, radius * 2.2, top))
    else:
        ring = 8
        for k in range(ring):
            angle = 2 * np.pi * k / ring
            offset = 0.8 * radius * np.array([np.cos(angle), np.sin(angle), 0])
            b.add(wall, block((0.35 * radius, 0.35 * radius, 0.4 * radius), top + offset, np.degrees(angle)))
        b.add(wall, block((1.2 * radius, 1.2 * radius, 0.05 * radius), top))


def _windows(b: _Builder, centre, size, yaw_deg: float, rng, rows: int = 1):
    """Shuttered windows (thin timber blocks) on the two long facades of a block."""
    width, depth, height = size
    yaw = np.deg2rad(yaw_deg)
    along = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    across = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    count = max(1, int(width // 2.5))
    for side in (-1, 1):
        for row in range(rows):
            z = height * (row + 0.55) / (rows + 0.3)
            for k in range(count):
                if rng.random() < 0.2:
                    continue
                x = (k + 0.5) * width / count - width / 2
                place = np.array(centre, dtype=np.float64) + x * along + side * (depth / 2 + 0.03) * across
                b.add("timber", block((0.8, 0.14, 1.1), place + [0, 0, z - 0.55], yaw_deg))


def castle(rng: np.random.Generator) -> _Builder:
    b = _Builder(rng, unit=1.0)
    wall, roof, keep_mat = rng.choice(["granite", "limestone", "brick"]), rng.choice(["slate", "terracotta"]), "brick"
    half_x, half_y = rng.uniform(12, 20), rng.uniform(10, 18)
    height, thickness = rng.uniform(5, 8), rng.uniform(1.2, 2.0)
    merlon = 0.8
    # A curtain wall on a 4- to 6-sided ring (corners counter-clockwise).
    n_sides = int(rng.integers(4, 7))
    angles = 2 * np.pi * (np.arange(n_sides) + 0.5) / n_sides + rng.uniform(-0.15, 0.15, n_sides)
    corners = np.stack([half_x * np.cos(angles), half_y * np.sin(angles), np.zeros(n_sides)], axis=1) * np.sqrt(2)
    gate_side = int(rng.integers(n_sides))
    for index in range(n_sides):
        a, c = corners[index], corners[(index + 1) % n_sides]
        centre, length = 0.5 * (a + c), float(np.linalg.norm(c - a))
        yaw = float(np.degrees(np.arctan2(c[1] - a[1], c[0] - a[0])))
        if index == gate_side:
            b.add(wall, arch_wall(length, height, thickness, 3.5, 4.5, centre, yaw))
            outward = np.array([np.sin(np.deg2rad(yaw)), -np.cos(np.deg2rad(yaw)), 0.0])
            # A flight climbing towards the gate (stairs climb at yaw + 90 degrees).
            foot = centre + outward * (thickness / 2 + 4 * 0.75)
            b.add("granite", stairs(4.0, 4, 0.75, 0.25, foot, yaw))
        else:
            b.add(wall, block((length, thickness, height), centre, yaw))
        b.add(wall, crenellations(length, thickness, merlon, centre + [0, 0, height], yaw))
    for corner in corners:
        _tower(b, corner, rng.uniform(2.2, 3.2), height * rng.uniform(1.4, 1.9), wall, roof, rng)
    # Halls against the inside of the wall, on distinct sides (two on one side
    # would coincide, and coincident faces break a part's watertightness).
    for side in rng.choice(n_sides, size=int(rng.integers(1, 4)), replace=False):
        a, c = corners[side], corners[(side + 1) % n_sides]
        yaw = float(np.degrees(np.arctan2(c[1] - a[1], c[0] - a[0])))
        inward = -np.array([np.sin(np.deg2rad(yaw)), -np.cos(np.deg2rad(yaw)), 0.0])
        hall = (min(10.0, 0.5 * float(np.linalg.norm(c - a))), 4.0, height * 0.7)
        place = 0.5 * (a + c) + inward * (thickness / 2 + 2.2)
        b.add("ochre", block(hall, place, yaw))
        b.add(roof, gable(hall[1] + 0.4, hall[0] + 0.4, 1.6, place + [0, 0, hall[2]], yaw + 90.0))
        _windows(b, place, hall, yaw, rng)
    keep_size = rng.uniform(6, 9)
    keep_height = height * rng.uniform(1.8, 2.6)
    offset = rng.uniform(-0.3, 0.3, 2) * [half_x, half_y]
    b.add(keep_mat, block((keep_size, keep_size, keep_height), (*offset, 0)))
    b.add(keep_mat, crenellations(keep_size, 0.8, 0.7, (offset[0], offset[1] - keep_size / 2 + 0.4, keep_height)))
    b.add(keep_mat, crenellations(keep_size, 0.8, 0.7, (offset[0], offset[1] + keep_size / 2 - 0.4, keep_height)))
    _tower(b, (offset[0] + keep_size / 2, offset[1] + keep_size / 2, 0), 1.6, keep_height * 1.2, keep_mat, roof, rng)
    return b


def temple(rng: np.random.Generator) -> _Builder:
    b = _Builder(rng, unit=1.0)
    length, width = rng.uniform(16, 26), rng.uniform(9, 14)
    steps = int(rng.integers(3, 5))
    step = 0.45
    for k in range(steps):
        b.add("limestone", block((length + 2 * (steps - k) * 0.8, width + 2 * (steps - k) * 0.8, step),
                                 (0, 0, k * step)))
    floor = steps * step
    column_height = rng.uniform(5, 7.5)
    radius = rng.uniform(0.35, 0.5)
    n_long, n_short = int(rng.integers(6, 10)), int(rng.integers(4, 6))
    xs = np.linspace(-length / 2 + 1, length / 2 - 1, n_long)
    ys = np.linspace(-width / 2 + 1, width / 2 - 1, n_short)
    places = {(x, y) for x in xs for y in (ys[0], ys[-1])} | {(x, y) for x in (xs[0], xs[-1]) for y in ys}
    for x, y in sorted(places):
        b.add("marble", column(radius, column_height, (x, y, floor), sections=12))
        b.add("limestone", block((2.4 * radius, 2.4 * radius, 0.3), (x, y, floor + column_height)))
    top = floor + column_height + 0.3
    b.add("limestone", block((length, width, 1.0), (0, 0, top)))
    b.add(rng.choice(["terracotta", "slate"]), gable(width + 0.6, length + 0.6, rng.uniform(2.0, 3.2),
                                                    (0, 0, top + 1.0), 90.0))
    b.add(rng.choice(["ochre", "sandstone"]), block((length - 5, width - 4.5, column_height), (0, 0, floor)))
    # Stairs up to the platform in front of the entrance.
    b.add("limestone", stairs(4.0, steps, 0.8, step, (length / 2 + steps * 0.8 + steps * 0.8, 0, 0), 90.0))
    if rng.random() < 0.7:
        cx = rng.choice([-1, 1]) * (length / 2 + 10)
        cy = rng.uniform(-width, width)
        ring_radius = rng.uniform(3.0, 4.0)
        b.add("limestone", column(ring_radius + 1.0, 0.8, (cx, cy, 0), sections=20))
        for k in range(10):
            angle = 2 * np.pi * k / 10
            b.add("marble", column(0.3, 4.5, (cx + ring_radius * np.cos(angle), cy + ring_radius * np.sin(angle), 0.8),
                                   sections=10))
        b.add("limestone", column(ring_radius + 0.5, 0.6, (cx, cy, 5.3), sections=20))
        b.add("teal", dome(ring_radius + 0.3, (cx, cy, 5.9), rise=0.8, sections=20))
        b.add("ochre", column(ring_radius - 1.0, 4.5, (cx, cy, 0.8), sections=16))
    return b


def village(rng: np.random.Generator) -> _Builder:
    b = _Builder(rng, unit=1.0)
    walls = ["ochre", "sandstone", "brick", "limestone"]
    n_houses = int(rng.integers(5, 9))
    spots = []
    for _house in range(n_houses):
        for _ in range(50):
            spot = rng.uniform(-22, 22, 2)
            if all(np.linalg.norm(spot - other) > 9.5 for other in spots) and np.linalg.norm(spot) > 8:
                spots.append(spot)
                break
    for spot in spots:
        w, d, h = rng.uniform(5, 8), rng.uniform(5, 8), rng.uniform(3.5, 7)
        yaw = float(rng.choice([0.0, 90.0]) + rng.uniform(-10, 10))
        b.add(str(rng.choice(walls)), block((w, d, h), (*spot, 0), yaw))
        _windows(b, (*spot, 0), (w, d, h), yaw, rng, rows=1 if h < 5 else 2)
        b.add(str(rng.choice(["terracotta", "slate"])), gable(w + 0.6, d + 0.6, rng.uniform(1.5, 3.0), (*spot, h), yaw))
    # An arcade across the square.
    arcade_len = rng.uniform(14, 20)
    arcade_yaw = float(rng.uniform(0, 180))
    b.add("sandstone", arch_wall(arcade_len, 5.0, 1.2, 2.4, 3.6, (0, 0, 0), arcade_yaw,
                                 openings=int(arcade_len // 3.5)))
    b.add("slate", block((arcade_len, 1.6, 0.4), (0, 0, 5.0), arcade_yaw))
    # Bell tower with a dome.
    tx, ty = rng.uniform(-6, 6, 2)
    th = rng.uniform(12, 18)
    b.add("brick", block((3.5, 3.5, th), (tx + 6, ty + 6, 0)))
    b.add("limestone", block((4.2, 4.2, 0.5), (tx + 6, ty + 6, th)))
    b.add("teal", dome(1.8, (tx + 6, ty + 6, th + 0.5), rise=1.2))
    # Stairs and a low garden wall.
    b.add("granite", stairs(3.0, 5, 0.6, 0.3, (-6 - tx, ty - 6, 0), float(rng.uniform(0, 360))))
    b.add("granite", block((2.0, 2.0, 1.5), (-6 - tx + 3.0, ty - 6, 0)))
    b.add("limestone", block((12.0, 0.6, 1.2), (tx - 8, -ty + 10, 0), float(rng.uniform(0, 180))))
    return b


_FAMILY_BUILDERS = {"castle": castle, "temple": temple, "village": village}
assert set(_FAMILY_BUILDERS) == set(FAMILIES)


def generate(family: str, seed: int) -> SceneMesh:
    """The scene of a family and seed: same inputs, same mesh (source
    'procedural:<family>:<seed>'). The overall scale and orientation vary
    with the seed, so training meets no single unit of length."""
    if family not in _FAMILY_BUILDERS:
        raise MeshError(f"procedural:{family}:{seed}: unknown scene family {family!r} "
                        f"(known: {', '.join(FAMILIES)})")
    rng = np.random.default_rng([int(seed), FAMILIES.index(family)])
    builder = _FAMILY_BUILDERS[family](rng)
    scale = float(np.exp(rng.uniform(np.log(0.5), np.log(3.0))))
    yaw = float(rng.uniform(0, 360))
    return SceneMesh(parts=tuple(builder.parts(yaw, scale)), source=f"procedural:{family}:{seed}",
                     up_axis="z", file_T_world=np.eye(4))
