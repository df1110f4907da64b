"""The occupancy and coverage networks' inputs in the view space of a camera, built one way.

The networks see the proxies, S'_t and the proxies' camera-history features in the view
space of the camera a decision is made from (docs/models.md). Acting (workers/reconstruction.py:
the explorer and the evaluation's planner), replay (learner/replay.py) and the learner's cube
initialisation (learner/learner.py) all build them with view_inputs, so that replay feeds the
networks what acting fed them by construction, not by copying
(tests/learner/test_view_inputs.py feeds both paths the same record and compares the tensors).

The caller chooses cam_T_world (4, 4), the world-to-view transform (float64: the inverse of
the camera's normalised pose, composed with a replay augmentation if any), and the world-space
inputs (the augmentations of replay transform them before they come here). Everything after
that is float32: points @ rotation.T + translation, and encode_history with the rotation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .camera_history import encode_history
from .config import HistoryConfig


@dataclass(frozen=True)
class ViewInputs:
    """rotation (3, 3), translation (3,): cam_T_world in float32; query (P, 3): the proxies in
    view space; features (P, sh_degrees**2): their camera-history features in view space (None
    when no history was given); surface (S, 3): S'_t in view space (None when not given)."""

    rotation: torch.Tensor
    translation: torch.Tensor
    query: torch.Tensor
    features: torch.Tensor | None = None
    surface: torch.Tensor | None = None


def view_transform(cam_T_world: np.ndarray, device=None) -> tuple[torch.Tensor, torch.Tensor]:
    """(rotation (3, 3), translation (3,)) float32 of a rigid transform (4, 4), on `device`
    (None: the CPU)."""
    cam_T_world = np.asarray(cam_T_world)
    return (torch.from_numpy(cam_T_world[:3, :3].astype(np.float32)).to(device),
            torch.from_numpy(cam_T_world[:3, 3].astype(np.float32)).to(device))


def to_view(points, rotation: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """(N, 3) points (array or tensor) in view space, float32, on the rotation's device."""
    if isinstance(points, torch.Tensor):
        points = points.to(device=rotation.device, dtype=torch.float32)
    else:
        points = torch.from_numpy(np.asarray(points).astype(np.float32)).to(rotation.device)
    return points @ rotation.T + translation


def view_inputs(cam_T_world: np.ndarray, proxies, history: torch.Tensor | None = None,
                history_config: HistoryConfig | None = None, surface=None, device=None) -> ViewInputs:
    """The networks' inputs in the view space of cam_T_world (4, 4).

    proxies (P, 3) and surface (S, 3) world-space points (arrays or tensors, normalised units);
    history (P, E*A) bool camera histories of the proxies in world axes, encoded with
    history_config (models.config.HistoryConfig) as spherical-harmonic features. Every tensor of
    the result is on `device` (None: the CPU), where the networks that read them are."""
    rotation, translation = view_transform(cam_T_world, device)
    features = None
    if history is not None:
        if history_config is None:
            raise ValueError("encoding camera histories needs the history config")
        features = encode_history(history.to(rotation.device), rotation, history_config.sh_degrees,
                                  history_config.elevation_bins, history_config.azimuth_bins)
    return ViewInputs(rotation=rotation, translation=translation, query=to_view(proxies, rotation, translation),
                      features=features,
                      surface=None if surface is None else to_view(surface, rotation, translation))
