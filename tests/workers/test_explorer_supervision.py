"""Self-supervision built along a trajectory with ground-truth depth, checked against the mesh."""

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import spearmanr

from evaluation.config import EvaluationConfig
from evaluation.coverage import CoverageLengths, CoverageTracker
from evaluation.surface_points import sample_surface_points
from scenes.camera import project
from workers.margins import carving_margin

from explorer_fixtures import TOLERANCE, castle, explorer_config, ground_truth_run, models_config, world_pose
from workers.explorer import Explorer
from models.networks import Networks


def seen_free(scene, points_world, pose_indices, sensor_range):
    """(P,) bool: some pose frame of the trajectory sees the point in front of its
    ground-truth surface (by more than the carving tolerance): observed free space."""
    free = np.zeros(len(points_world), dtype=bool)
    for index in pose_indices:
        frame = scene.render_pose(int(index))
        uv, z = project(points_world, frame.world_T_cam, scene.K)
        finite = np.all(np.isfinite(uv), axis=1)
        u = np.floor(np.where(finite, uv[:, 0], -1)).astype(int)
        v = np.floor(np.where(finite, uv[:, 1], -1)).astype(int)
        ok = finite & (z > 0) & (u >= 0) & (u < scene.width) & (v >= 0) & (v < scene.height) & \
            (z <= sensor_range)
        surface = np.where(ok, frame.depth[np.clip(v, 0, scene.height - 1), np.clip(u, 0, scene.width - 1)], 0)
        free |= ok & (surface > 0) & (z < surface - TOLERANCE * scene.box.diagonal)
    return free


def test_carved_occupancy_agrees_with_the_mesh_in_the_covered_region():
    scene, result = ground_truth_run()
    recon = result.reconstruction
    occupied, known = recon.proxies.pseudo_occupancy(0.95)
    points_world = recon.proxies.points * recon.scale
    inside = scene.inside(points_world)
    covered = inside | seen_free(scene, points_world, result.pose_indices, recon.scale)
    chosen = occupied & covered
    precision = inside[chosen].mean()
    recall = (occupied & inside).sum() / inside.sum()
    print(f"occupied in covered region: {chosen.sum()}, precision {precision:.3f}, recall {recall:.3f}")
    assert chosen.sum() > 100
    assert precision > 0.9
    assert recall > 0.8


def test_supervised_queries_are_known_and_within_the_margin_of_new_surface():
    scene, result = ground_truth_run()
    recon = result.reconstruction
    cfg = recon.config
    surface_rows = 0
    for record in result.records:
        count = int(record.query_count[0])
        index = record.query_index[:count]
        assert np.all(record.query_index[count:] == -1)
        margin = carving_margin(cfg.margin, record.step, cfg.steps, recon.box_longest_side)
        assert record.margin[0] == np.float32(margin)
        new_rows = record.surface_xyz if record.step else record.surface_xyz[int(record.inputs_surface_rows[0]):]
        surface_rows += len(record.surface_xyz)
        if count:
            distance, _ = cKDTree(new_rows).query(recon.proxies.points[index])
            assert distance.max() <= margin + 1e-6
        assert count <= cfg.occupancy_queries
    assert surface_rows == recon.surface.count
    assert result.records[-1].query_count[0] > 0


def test_pseudo_coverage_gains_rank_like_the_true_gains():
    # A rank correlation over a few dozen cameras, whose value depends on the path the fresh
    # planner happens to fly, and that path on the machine and library versions: 0.867 and 0.794
    # on 12-step paths of two network initialisations, 0.78 on this 24-step one on one install,
    # 0.631 on another (numpy 2.4.6, scipy 1.17.1; 48 cameras, sampling error ~0.07). A wrong
    # count gives ~0, so the bound sits well below every measured value and well above that.
    scene = castle()
    models = models_config()
    explorer = Explorer(explorer_config(steps=24), models, Networks.fresh(models, 0), depth="ground_truth")
    result = explorer.run(scene, int(scene.start_poses[0]), seed=1)
    recon = result.reconstruction
    config = EvaluationConfig.from_dict(dict(n_points=4000, steps=1, n_starts=1, frames_per_step=2,
                                             sensor_range=1.0, depth_tolerance=0.005,
                                             cover_distance=0.03, voxel_cells=16, ray_stride=4),
                                        policy="random")
    points = sample_surface_points(scene.surface_triangles(), scene.box, 4000, 0, inside=scene.inside)
    tracker = CoverageTracker(points.points, scene.K,
                              CoverageLengths.from_config(config.coverage, scene.box.diagonal),
                              config.coverage.variant, points.outward)
    start = scene.render_pose(int(result.pose_indices[0]))
    tracker.add(start.depth, start.world_T_cam)
    true, pseudo = [], []
    for record in result.records:
        assert record.coverage_target[0] == 0
        frames = [scene.render(world_pose(p, recon.scale)) for p in record.world_T_cam]
        for frame, target in zip(frames, record.coverage_target[1:]):
            true.append(tracker.gain(frame.depth, frame.world_T_cam))
            pseudo.append(target)
        for frame in frames:
            tracker.add(frame.depth, frame.world_T_cam)
    rho = spearmanr(true, pseudo).statistic
    print(f"Spearman over {len(true)} cameras: {rho:.3f}")
    assert rho > 0.45
