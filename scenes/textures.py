"""Seeded procedural textures, rich in detail at several scales.

A photometric depth network needs something to match: every texture mixes
structure (brick courses, blocks, stripes, tiles) with multi-scale noise, so
no surface is uniformly coloured. All images tile seamlessly (uv repeats).
"""

from __future__ import annotations

import numpy as np

TEXTURE_SIZE = 256


def tileable_noise(rng: np.random.Generator, size: int, periods=(4, 8, 16, 32, 64),
                   persistence: float = 0.55) -> np.ndarray:
    """(size, size) float32 in [0, 1]: octaves of smoothly interpolated lattice noise."""
    total = np.zeros((size, size), dtype=np.float64)
    weight, weights = 1.0, 0.0
    for period in periods:
        lattice = rng.random((period, period))
        x = np.arange(size) * period / size
        i0 = np.floor(x).astype(np.int64)
        f = x - i0
        f = f * f * (3.0 - 2.0 * f)
        i1 = (i0 + 1) % period
        rows0, rows1 = lattice[i0], lattice[i1]
        top = rows0[:, i0] * (1 - f)[None, :] + rows0[:, i1] * f[None, :]
        bottom = rows1[:, i0] * (1 - f)[None, :] + rows1[:, i1] * f[None, :]
        total += weight * (top * (1 - f)[:, None] + bottom * f[:, None])
        weights += weight
        weight *= persistence
    total /= weights
    total = (total - total.min()) / max(total.max() - total.min(), 1e-9)
    return total.astype(np.float32)


def _colourise(base: np.ndarray, shade: np.ndarray) -> np.ndarray:
    """base (3,) colour modulated by shade (H, W) around 1."""
    return np.clip(base[None, None, :] * shade[..., None], 0, 255).astype(np.uint8)


def _vary(rng, colour, amount=0.12) -> np.ndarray:
    return np.clip(np.asarray(colour, dtype=np.float64) * (1 + rng.uniform(-amount, amount, 3)), 0, 255)


def bricks(rng: np.random.Generator, colour, size: int = TEXTURE_SIZE, courses: int = 8,
           per_course: int = 4) -> np.ndarray:
    """Running-bond bricks with mortar joints, per-brick tint and grain."""
    colour = _vary(rng, colour)
    rows = np.arange(size)[:, None] * courses / size
    course = np.floor(rows).astype(np.int64)
    cols = np.arange(size)[None, :] * per_course / size + 0.5 * (course % 2)
    brick = np.floor(cols).astype(np.int64) % per_course
    joint_v = np.minimum(cols - np.floor(cols), 1 - (cols - np.floor(cols))) < 0.04
    joint_h = np.minimum(rows - course, 1 - (rows - course)) < 0.07
    tint = rng.uniform(0.75, 1.2, (courses, per_course))[course % courses, brick]
    grain = tileable_noise(rng, size, (16, 32, 64, 128))
    shade = tint * (0.8 + 0.4 * grain)
    image = _colourise(colour, shade)
    mortar = _colourise(np.array([205.0, 200.0, 188.0]), 0.85 + 0.3 * grain)
    mask = np.broadcast_to(joint_v | joint_h, (size, size))
    image[mask] = mortar[mask]
    return image


def stone_blocks(rng: np.random.Generator, colour, size: int = TEXTURE_SIZE, courses: int = 4) -> np.ndarray:
    """Ashlar masonry: large blocks of uneven length with weathered noise."""
    colour = _vary(rng, colour)
    noise = tileable_noise(rng, size)
    fine = tileable_noise(rng, size, (32, 64, 128))
    shade = 0.7 + 0.45 * noise + 0.15 * (fine - 0.5)
    image = _colourise(colour, shade)
    course_height = size // courses
    for c in range(courses):
        top = c * course_height
        image[top:top + 2] = (image[top:top + 2] * 0.55).astype(np.uint8)
        cuts = np.sort(rng.choice(np.arange(8, size - 8), size=rng.integers(1, 4), replace=False))
        for x in np.concatenate([[0], cuts]):
            image[top:top + course_height, x:x + 2] = (image[top:top + course_height, x:x + 2] * 0.55).astype(np.uint8)
        tint = rng.uniform(0.85, 1.12)
        image[top + 2:top + course_height] = np.clip(image[top + 2:top + course_height] * tint, 0, 255).astype(np.uint8)
    return image


def stripes(rng: np.random.Generator, colour_a, colour_b, size: int = TEXTURE_SIZE, bands: int = 6) -> np.ndarray:
    """Horizontal painted bands with noisy edges and grime."""
    noise = tileable_noise(rng, size)
    rows = np.arange(size)[:, None] * bands / size + 0.15 * (noise - 0.5)
    band = (np.floor(rows).astype(np.int64) % 2).astype(bool)
    fine = tileable_noise(rng, size, (32, 64, 128))
    # Marble-like veins: thin dark lines where a warped phase crosses zero.
    x = np.arange(size)[None, :] * 2 * np.pi * 3 / size
    veins = np.abs(np.sin(x + 6.0 * tileable_noise(rng, size, (4, 8, 16))))
    shade = 0.8 + 0.3 * noise + 0.25 * (fine - 0.5) - 0.25 * (veins < 0.12)
    a = _colourise(_vary(rng, colour_a), shade)
    b = _colourise(_vary(rng, colour_b), shade)
    return np.where(band[..., None], a, b)


def roof_tiles(rng: np.random.Generator, colour, size: int = TEXTURE_SIZE, rows: int = 10) -> np.ndarray:
    """Overlapping scalloped tiles (dark at each tile's lower edge)."""
    colour = _vary(rng, colour)
    y = np.arange(size)[:, None] * rows / size
    row = np.floor(y).astype(np.int64)
    x = np.arange(size)[None, :] * rows / size * 1.5 + 0.5 * (row % 2)
    fx = x - np.floor(x)
    scallop = (y - row) + 0.35 * np.sqrt(np.clip(1 - (2 * fx - 1) ** 2, 0, 1))
    shade = 0.6 + 0.5 * np.clip(1 - np.mod(scallop, 1.0), 0, 1)
    noise = tileable_noise(rng, size, (16, 32, 64))
    return _colourise(colour, shade * (0.85 + 0.3 * noise))


def plaster(rng: np.random.Generator, colour, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Weathered render: strong multi-scale blotches and fine speckle."""
    noise = tileable_noise(rng, size, (2, 4, 8, 16, 32, 64, 128), persistence=0.7)
    speckle = rng.random((size, size)).astype(np.float32)
    return _colourise(_vary(rng, colour), 0.65 + 0.55 * noise + 0.12 * (speckle - 0.5))


def timber(rng: np.random.Generator, colour, size: int = TEXTURE_SIZE, planks: int = 6) -> np.ndarray:
    """Vertical planks with wood grain and dark gaps."""
    x = np.arange(size)[None, :] * planks / size
    plank = np.floor(x).astype(np.int64)
    gap = (x - plank) < 0.06
    grain = tileable_noise(rng, size, (2, 4, 32, 64, 128), persistence=0.8)
    streaks = np.sin(np.arange(size)[None, :] * 2 * np.pi * 17 / size + 8 * grain) * 0.5 + 0.5
    tint = rng.uniform(0.8, 1.15, planks)[plank % planks]
    shade = tint * (0.7 + 0.25 * streaks + 0.2 * grain) * np.where(gap, 0.45, 1.0)
    return _colourise(_vary(rng, colour), np.broadcast_to(shade, (size, size)))


def ground(rng: np.random.Generator, size: int = 2 * TEXTURE_SIZE) -> np.ndarray:
    """Grass and dirt patches with speckle, for the ground plane (larger, so
    its repeats are few and far apart)."""
    noise = tileable_noise(rng, size, (4, 8, 16, 32, 64, 128, 256), persistence=0.65)
    patches = tileable_noise(rng, size, (3, 5, 9))
    speckle = rng.random((size, size)).astype(np.float32)
    grass = np.array([96.0, 128.0, 70.0])
    dirt = np.array([150.0, 128.0, 96.0])
    mix = np.clip((patches - 0.35) * 3.0, 0, 1)[..., None]
    base = grass * (1 - mix) + dirt * mix
    shade = 0.7 + 0.5 * noise + 0.15 * (speckle - 0.5)
    return np.clip(base * shade[..., None], 0, 255).astype(np.uint8)


# Material name -> palette used by the procedural families.
PALETTE = {
    "sandstone": (200, 172, 128),
    "limestone": (214, 206, 186),
    "brick": (160, 82, 60),
    "granite": (140, 138, 134),
    "marble": (228, 224, 214),
    "terracotta": (182, 96, 58),
    "slate": (88, 96, 108),
    "ochre": (204, 150, 72),
    "teal": (70, 130, 128),
    "timber": (110, 74, 46),
}


def material_texture(kind: str, rng: np.random.Generator) -> np.ndarray:
    """A texture for one material kind of the procedural scenes."""
    if kind == "brick":
        return bricks(rng, PALETTE["brick"], courses=int(rng.integers(6, 12)))
    if kind in ("sandstone", "limestone", "granite"):
        return stone_blocks(rng, PALETTE[kind], courses=int(rng.integers(3, 6)))
    if kind == "marble":
        return stripes(rng, PALETTE["marble"], PALETTE["limestone"], bands=int(rng.integers(4, 10)))
    if kind in ("terracotta", "slate"):
        return roof_tiles(rng, PALETTE[kind], rows=int(rng.integers(8, 14)))
    if kind in ("ochre", "teal"):
        return plaster(rng, PALETTE[kind])
    if kind == "timber":
        return timber(rng, PALETTE[kind])
    raise KeyError(f"unknown material {kind!r}")
