"""A learned trajectory's flight as an animated GIF (an export, evaluation/exports.py): one frame per
pose frame the planner perceived, its RGB beside the depth the planner perceived it with (the
depth network's, or the renderer's for the perfect-depth planners) and the renderer's true depth,
both coloured on one scale (0 to the sensor range; black: no depth, or none predicted yet).

The recorder keeps the pose frames only (the interpolated ones would quadruple the file at the
paper's 4 frames a step); the planner never perceives its last flight, so the last pose is not in
it. Nothing flows back into the trajectory.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

# Milliseconds each frame of the GIF shows.
FRAME_MS = 150


class FlightFrames:
    """The pose frames of one flight as the planner perceived them. scale: the box diagonal
    (perceived depth is normalised); depth_range: the colour scale's top, world units.

    rgb (n, H, W, 3) uint8, predicted (n, H, W) float32 world units (NaN where none), truth (n, H,
    W) float32 (NaN where the renderer's ray missed): lists, one entry per recorded frame."""

    def __init__(self, scale: float, depth_range: float):
        self.scale = float(scale)
        self.depth_range = float(depth_range)
        self.rgb: list[np.ndarray] = []
        self.predicted: list[np.ndarray] = []
        self.truth: list[np.ndarray] = []

    def add(self, frame, perceived) -> None:
        """A pose frame (scenes.types.Frame, with the renderer's depth and mask) and what the
        planner perceived of it (workers.reconstruction.Perceived)."""
        shape = np.shape(frame.depth)
        predicted = (np.full(shape, np.nan, dtype=np.float32) if perceived.depth is None
                     else np.asarray(perceived.depth, dtype=np.float32) * np.float32(self.scale))
        self.rgb.append(np.asarray(frame.rgb, dtype=np.uint8))
        self.predicted.append(predicted)
        self.truth.append(np.where(frame.mask, frame.depth, np.nan).astype(np.float32))

    def __len__(self) -> int:
        return len(self.rgb)


def depth_colours(depth: np.ndarray, depth_range: float) -> np.ndarray:
    """(H, W, 3) uint8: depth (H, W) through the viridis colour map over [0, depth_range]; black
    where it is undefined (NaN), not positive or beyond the range."""
    from matplotlib import colormaps

    depth = np.asarray(depth, dtype=np.float64)
    defined = np.isfinite(depth) & (depth > 0) & (depth <= depth_range)
    scaled = np.clip(np.nan_to_num(depth / depth_range), 0.0, 1.0)
    colours = (colormaps["viridis"](scaled)[..., :3] * 255).astype(np.uint8)
    colours[~defined] = 0
    return colours


def panel(flight: FlightFrames, number: int) -> np.ndarray:
    """(H, 3 W, 3) uint8: frame `number`'s RGB, perceived depth and true depth side by side."""
    return np.concatenate([flight.rgb[number], depth_colours(flight.predicted[number], flight.depth_range),
                           depth_colours(flight.truth[number], flight.depth_range)], axis=1)


def gif_bytes(flight: FlightFrames) -> bytes:
    """The animated GIF of every recorded frame (panel), looping; empty bytes when there is none."""
    if not len(flight):
        return b""
    images = [Image.fromarray(panel(flight, number)) for number in range(len(flight))]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=FRAME_MS, loop=0,
                   optimize=False)
    return buffer.getvalue()
