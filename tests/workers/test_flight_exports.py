"""A learned trajectory's exports, written by the evaluation worker beside its file: they load back
with trimesh, hold every row of the planner's S_t (flown again here), and the GLB's path runs
through the trajectory's frames."""

import json

import numpy as np
import pytest
import trimesh
from PIL import Image

from evaluation.baselines import make_policy
from evaluation.config import EvaluationConfig
from evaluation.runner import run_trajectory, start_poses, trajectory_seed
from evaluation.worker import EvaluationItem, EvaluationWorker
from scenes.camera import up_vector
from scenes.config import ScenesConfig
from workers.planner import PlannerSettings

from explorer_fixtures import tiny_preset

POLICY = "macarons_perfect_depth_untrained"


def _config(**extra):
    cfg = tiny_preset()
    cfg["evaluation"] = {**cfg["evaluation"], "n_starts": 1, "steps": 5, **extra}
    cfg["policy"] = [POLICY, "random"]
    cfg["margin"] = {"schedule": "arctan"}
    return EvaluationConfig.from_cfg(cfg, planners=PlannerSettings.from_cfg)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("exports")
    scenes = ScenesConfig.from_dict({"procedural": [{"family": "castle", "seed": 0}]}, tiny_preset()["camera"])
    config = _config()
    worker = EvaluationWorker(scenes, config, folder)
    result = worker.run(EvaluationItem(0, 0, 0, POLICY))
    baseline = worker.run(EvaluationItem(1, 0, 0, "random"))
    scene, points, _ = worker.scene(0)
    # The same item flown again, its planner kept: the S_t the exports must hold.
    policy = make_policy(POLICY, config)
    again = run_trajectory(scene, policy, points, int(start_poses(scene, 1)[0]), config,
                           trajectory_seed(config.seed, 0, 0), 0)
    np.testing.assert_array_equal(again.pose_indices, result.trajectory.pose_indices)
    surface = policy.reconstruction.surface
    return folder, scene, result.trajectory, baseline.trajectory, surface.points[:surface.count] * scene.box.diagonal


def test_the_files_and_their_record(exported):
    folder, _, trajectory, baseline, cloud = exported
    assert trajectory.surface_map is None                       # the map stays with the worker
    record = json.loads((folder / "castle_0__macarons_perfect_depth_untrained__start00.json").read_text())
    exports = record["exports"]
    assert exports["points"] == len(cloud) > 0
    for kind in ("ply", "glb", "png", "gif"):
        assert exports[kind] == f"castle_0__{POLICY}__start00.{kind}"
        assert (folder / exports[kind]).stat().st_size == exports["bytes"][kind]
    assert baseline.exports is None and not list(folder.glob("*random*.ply"))      # baselines have no map
    image = Image.open(folder / exports["png"])
    assert image.size[0] > 300 and len(np.unique(np.asarray(image.convert("RGB")).reshape(-1, 3), axis=0)) > 50


def test_the_ply_holds_s_t_with_its_colours(exported):
    folder, _, trajectory, _, cloud = exported
    ply = trimesh.load(folder / trajectory.exports["ply"])
    assert isinstance(ply, trimesh.PointCloud) and len(ply.vertices) == len(cloud)
    np.testing.assert_allclose(ply.vertices, cloud, rtol=0, atol=1e-5 * np.abs(cloud).max())
    colours = np.asarray(ply.colors)[:, :3]
    assert colours.shape == (len(cloud), 3) and len(np.unique(colours, axis=0)) > 10


def test_the_glb_holds_the_mesh_the_path_the_frustums_and_the_map(exported):
    folder, scene, trajectory, _, cloud = exported
    glb = trimesh.load(folder / trajectory.exports["glb"])
    assert set(glb.geometry) == {"scene_mesh", "camera_path", "frustums", "map"}
    assert len(glb.geometry["scene_mesh"].faces) == len(scene.surface_triangles())     # the ground left out
    assert len(glb.geometry["map"].vertices) == len(cloud) == trajectory.exports["glb_points"]   # < GLB_POINTS
    # glTF keeps lines as segments: the path's chain of segment ends is every frame, in flight order.
    path = glb.geometry["camera_path"].vertices
    chain = np.concatenate([path[0::2], path[-1:]])
    positions = trajectory.frame_world_T_cam[:, :3, 3]
    assert len(chain) == len(positions) == 1 + 5 * 2
    np.testing.assert_allclose(chain, positions, atol=1e-5 * np.abs(positions).max())
    assert len(glb.geometry["frustums"].vertices) == 2 * 8 * len(trajectory.pose_indices)
    # The castle is z-up: the node turns it to glTF's +y up.
    transform, _ = glb.graph.get("map")
    np.testing.assert_allclose(transform[:3, :3] @ up_vector(scene.up_axis), [0, 1, 0], atol=1e-12)


def test_the_gif_shows_each_perceived_pose_frame_beside_its_depths(exported):
    folder, scene, trajectory, _, _ = exported
    gif = Image.open(folder / trajectory.exports["gif"])
    # The planner perceives the start frame and each flight's pose frame but the last's.
    assert gif.n_frames == len(trajectory.pose_indices) - 1 == 5
    assert gif.size == (3 * scene.width, scene.height)
    for number in (0, 4):
        gif.seek(number)
        shown = np.asarray(gif.convert("RGB"), dtype=np.float64)
        frame = scene.render_pose(int(trajectory.pose_indices[number]))
        assert np.abs(shown[:, :scene.width] - frame.rgb).mean() < 12          # 256 colours a frame
        truth = shown[:, 2 * scene.width:]
        assert np.all(truth[~frame.mask] == 0) and truth[frame.mask].max() > 0   # no hit: black
        # Perfect depth: the perceived depth is the renderer's.
        assert np.abs(shown[:, scene.width:2 * scene.width] - truth).mean() < 2


def test_export_off_writes_none(tmp_path):
    scenes = ScenesConfig.from_dict({"procedural": [{"family": "castle", "seed": 0}]}, tiny_preset()["camera"])
    worker = EvaluationWorker(scenes, _config(export=False, steps=2), tmp_path)
    result = worker.run(EvaluationItem(0, 0, 0, POLICY))
    assert result.trajectory.exports is None and not list(tmp_path.glob("*.ply"))
    assert result.trajectory.diagnostics["reconstruction"]["final"]["points"] > 0
