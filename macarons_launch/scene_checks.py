"""The scenes a run will use, checked before Ray starts (and before the first slow scene build
for the files): an invalid scene stops the run with the scene named, as a configuration error."""

from __future__ import annotations

import sys
from pathlib import Path

from macarons_config.errors import ConfigError


def check_scene_files(scenes_config) -> None:
    """Every scene file exists, checked before the first (slow) scene is built."""
    for scene in scenes_config.scenes:
        if scene.source == "file" and not Path(scene.path).is_file():
            raise ConfigError("scene.files", f"scene {scene.name!r}: file not found: {scene.path}")


def check_scenes(scenes_config, stream=sys.stdout) -> None:
    """Every scene built once before a training run starts Ray (as task=evaluate loads them all
    before it flies): a mesh file that cannot be read, or scene settings that leave no usable
    pose, stop the run here with the scene named, not inside an explorer after Ray and the
    learner have started and left a memory and a checkpoint behind. One scene at a time, each
    dropped after its check (the explorers build their own)."""
    from scenes.mesh import MeshError
    from scenes.scene import build_scene, scene_mesh_for

    check_scene_files(scenes_config)
    print(f"checking {len(scenes_config.scenes)} scene(s) before Ray starts", file=stream, flush=True)
    for scene in scenes_config.scenes:
        try:
            build_scene(scene_mesh_for(scene), scene, scenes_config.camera, scene.name)
        except (MeshError, ConfigError):
            raise
        except ValueError as error:          # no usable pose: the scene's settings
            raise ConfigError("scene.settings", str(error)) from error
