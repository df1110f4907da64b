"""Config validation: every bad value raises ConfigError naming its key."""

import numpy as np
import pytest
import trimesh

from macarons_config.errors import ConfigError
from scenes.config import PROJECT_ROOT, CameraConfig, SceneConfig, ScenesConfig
from scenes.loading import mesh_from_trimesh
from scenes.scene import build_scene, load_scenes


def _error(key, call, *args, **kwargs):
    with pytest.raises(ConfigError) as info:
        call(*args, **kwargs)
    assert info.value.key == key, str(info.value)
    return info.value


def test_camera_config_rejects_bad_image_size_and_fov():
    _error("camera.height", CameraConfig.from_dict, {"height": 0})
    _error("camera.width", CameraConfig.from_dict, {"width": -3})
    _error("camera.fov_deg", CameraConfig.from_dict, {"fov_deg": 0})
    _error("camera.widht", CameraConfig.from_dict, {"widht": 10})
    assert CameraConfig.from_dict({"height": 256, "width": 456}) == CameraConfig(256, 456, 60.0, 10_000)


def test_scene_entries_are_validated():
    _error("scene.procedural[0].family", ScenesConfig.from_dict, {"procedural": [{"family": "pyramid"}]})
    _error("scene.procedural[0]", ScenesConfig.from_dict, {"procedural": [{"seed": 1}]})
    _error("scene", ScenesConfig.from_dict, {"procedural": [], "files": []})
    _error("scene.settings.n_azimuths", ScenesConfig.from_dict,
           {"procedural": [{"family": "castle"}], "settings": {"n_azimuths": 0}})
    _error("scene.files[0].up_axis", ScenesConfig.from_dict, {"files": [{"path": "a.obj", "up_axis": "w"}]})
    _error("scene.settings.elevations_deg", ScenesConfig.from_dict,
           {"procedural": [{"family": "castle"}], "settings": {"elevations_deg": [0, 90]}})
    _error("scene.files[0].box", ScenesConfig.from_dict, {"files": [{"path": "a.obj", "box": [0, 0, 0, 1, -1, 1]}]})
    _error("scene.colour", ScenesConfig.from_dict, {"procedural": [{"family": "castle"}], "colour": 1})
    _error("scene", ScenesConfig.from_dict, {"procedural": [{"family": "castle"}, {"family": "castle"}]})


def test_pose_grid_too_small_to_have_neighbours():
    error = _error("scene.settings.grid_poses", ScenesConfig.from_dict,
                   {"procedural": [{"family": "temple"}], "settings": {"grid_poses": 120}})
    assert "too small to have neighbours" in error.problem
    _error("camera.grid_poses", ScenesConfig.from_dict, {"procedural": [{"family": "temple"}]},
           {"grid_poses": 50})


def test_file_paths_resolve_against_the_project_root(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = ScenesConfig.from_dict({"files": ["../shared/scenes/x.glb", {"path": "/abs/y.obj", "name": "why"}],
                                     "up_axis": "z", "ground": False})
    first, second = config.scenes
    assert first.path == str((PROJECT_ROOT / "../shared/scenes/x.glb").resolve())
    assert first.up_axis == "z" and first.ground is False and first.name == "x"
    assert second.path == "/abs/y.obj" and second.name == "why"


def test_scene_box_with_nothing_in_it():
    mesh = mesh_from_trimesh(trimesh.creation.box(extents=(1, 1, 1)))
    config = SceneConfig.from_dict({"path": "cube.obj", "box": [5, 5, 5, 6, 6, 6], "ground": False})
    error = _error("scene.box", build_scene, mesh, config, CameraConfig(36, 64, 60.0, 800))
    assert "contains none of the geometry" in error.problem
    inside = SceneConfig.from_dict({"path": "cube.obj", "box": [-0.25, -0.25, -0.25, 2, 2, 2], "ground": False})
    scene = build_scene(mesh, inside, CameraConfig(36, 64, 60.0, 800))
    np.testing.assert_allclose(scene.box.maximum, [2, 2, 2])


def test_missing_file_in_config_names_the_file(tmp_path):
    from scenes.mesh import MeshError

    config = ScenesConfig.from_dict({"files": [str(tmp_path / "absent.glb")]}, {"grid_poses": 800})
    with pytest.raises(MeshError, match="absent.glb"):
        load_scenes(config)


@pytest.mark.parametrize("preset,size", [("tiny", (36, 64)), ("cpu", (90, 160)), ("paper", (256, 456))])
@pytest.mark.parametrize("group", ["procedural", "monuments", "files"])
def test_hydra_scene_groups_compose_with_every_preset(preset, size, group, tmp_path, monkeypatch):
    from hydra import compose, initialize_config_dir

    from macarons_launch.config import plain_config

    monkeypatch.chdir(tmp_path)  # paths must not depend on the working directory
    overrides = [f"preset={preset}", f"scene={group}"]
    if group == "files":
        overrides.append("scene.files=[meshes/a.obj,/data/b.ply]")
    with initialize_config_dir(config_dir=str(PROJECT_ROOT / "conf"), version_base=None):
        cfg = compose("config", overrides=overrides)
    config = ScenesConfig.from_cfg(plain_config(cfg))
    assert (config.camera.height, config.camera.width, config.camera.fov_deg) == (*size, 60.0)
    if group == "procedural":
        assert {s.family for s in config.scenes} == {"castle", "temple", "village"}
    elif group == "monuments":
        assert len(config.scenes) == 8
        assert all(s.path.startswith(str(PROJECT_ROOT / "assets" / "monuments")) for s in config.scenes)
        assert all(s.ground and s.up_axis == "auto" for s in config.scenes)
    else:
        assert [s.path for s in config.scenes] == [str(PROJECT_ROOT / "meshes" / "a.obj"), "/data/b.ply"]
