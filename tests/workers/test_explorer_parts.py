"""Explorer parts: config validation, surface cells, histories behind a wall (the RGB-only
guard is tests/workers/test_rgb_only_guard.py)."""

import numpy as np
import pytest

from macarons_config.errors import ConfigError
from scenes.camera import intrinsics
from models.camera_history import pack_history, unpack_history
from models.networks import Networks
from workers.config import ExplorerConfig
from workers.proxies import ProxyState
from workers.surface_cloud import SurfaceCloud, cell_grid_shape

from explorer_fixtures import castle, explorer_config, models_config


@pytest.mark.parametrize("key, value", [
    ("frames_per_step", 0), ("carving_threshold", 0.0), ("carving_threshold", 1.5),
    ("carving_tolerance", -0.1), ("proxies", 0), ("epsilon", -1.0), ("steps", 1.5),
    ("sensor_range", 0.0), ("initial_frames", 0),
])
def test_invalid_explorer_values_name_their_key(key, value):
    with pytest.raises(ConfigError, match=f"explorer.{key}"):
        ExplorerConfig.from_dict({key: value})


def test_unknown_keys_and_bad_margins_are_refused():
    with pytest.raises(ConfigError, match="explorer.frames"):
        ExplorerConfig.from_dict({"frames": 3})
    with pytest.raises(ConfigError, match="margin.end_fraction"):
        ExplorerConfig.from_dict({}, {"end_fraction": -0.5})
    with pytest.raises(ConfigError, match="margin.schedule"):
        ExplorerConfig.from_dict({}, {"schedule": "cubic"})
    assert ExplorerConfig.from_dict({"carving_threshold": 1.0}).carving_threshold == 1.0


def test_cell_grid_follows_the_box_shape():
    shape = cell_grid_shape(np.array([4.0, 2.0, 1.0]), 64)
    np.testing.assert_array_equal(shape, [8, 4, 2])


def test_cells_cap_dense_regions_and_fill_sparse_ones_first():
    cloud = SurfaceCloud(np.zeros(3), np.ones(3), cells=8, cell_capacity=10, epsilon=0.01,
                         capacity=1000, seed=0)
    rng = np.random.default_rng(0)
    dense = rng.uniform(0.0, 0.5, (300, 3))          # one cell (of 2 x 2 x 2)
    sparse = rng.uniform(0.5, 1.0, (5, 3))           # the opposite cell
    cloud.add(dense, 0)
    cloud.add(sparse, 1)
    joined = cloud.offer(limit=8)
    # Round-robin, least-filled first: the 8 first go 4 / 4 to the two non-empty cells.
    assert len(joined) == 8
    assert np.sum(cloud.points[joined, 0] >= 0.5) == 4
    cloud.offer(limit=None)
    assert len(cloud.filtered_rows) == 10 + 5
    assert np.all(cloud.cell_counts <= 10)
    assert len(np.unique(cloud.filtered_rows)) == len(cloud.filtered_rows)
    assert cloud.pending.size == 0


def test_coverage_gain_counts_new_surface_at_a_uniform_density():
    cloud = SurfaceCloud(np.zeros(3), np.ones(3), cells=8, cell_capacity=10, epsilon=0.1,
                         capacity=10000, seed=0)
    grid = np.stack(np.meshgrid(np.linspace(0.05, 0.45, 5), np.linspace(0.05, 0.45, 5)), -1).reshape(-1, 2)
    patch = np.c_[grid, np.full(len(grid), 0.5)]            # 0.4 x 0.4 patch, 0.1 apart
    dense = np.c_[np.random.default_rng(1).uniform(0.0, 0.5, (2000, 2)), np.full(2000, 0.5)]
    # The same area seen densely or sparsely counts about the same (5 x 5 cells of 0.1).
    assert cloud.coverage_gain(patch) == 25
    assert 25 <= cloud.coverage_gain(dense) <= 36
    cloud.add(patch, 0)
    assert cloud.coverage_gain(patch + [0, 0, 0.05]) == 0       # within epsilon: not new
    assert cloud.coverage_gain(patch + [0.5, 0, 0]) == 25       # elsewhere: new
    assert cloud.coverage_gain(patch + [0, 0, 2.0]) == 0        # outside the box


def test_camera_history_of_a_point_behind_a_wall_does_not_record_the_camera():
    K = intrinsics(40, 60, 60.0)
    points = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 8.0], [0.0, 0.0, 5.0]])
    proxies = ProxyState(points)
    wall = np.full((40, 60), 5.0, dtype=np.float32)
    proxies.integrate([wall], [np.eye(4)], K, sensor_range=50.0, carving_tolerance=0.1,
                      history_tolerance=0.1)
    recorded = proxies.history.any(dim=1).numpy()
    np.testing.assert_array_equal(recorded, [True, False, True])
    np.testing.assert_array_equal(proxies.n_in_view, [1, 1, 1])
    np.testing.assert_array_equal(proxies.n_behind, [0, 1, 1])
    np.testing.assert_array_equal(unpack_history(pack_history(proxies.history), 98), proxies.history)


@pytest.mark.parametrize("preset", ["tiny", "cpu", "paper"])
@pytest.mark.parametrize("margin", ["arctan", "linear", "constant"])
def test_presets_and_margin_group_compose(preset, margin):
    from hydra import compose, initialize_config_dir

    from explorer_fixtures import ROOT
    from macarons_launch.config import plain_config
    from workers.margins import carving_margin

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        cfg = compose("config", overrides=[f"preset={preset}", f"margin={margin}"])
    config = ExplorerConfig.from_cfg(plain_config(cfg))
    assert config.margin.schedule == margin
    margins = [carving_margin(config.margin, s, config.steps, 2.0) for s in range(config.steps)]
    assert np.all(np.diff(margins) >= -1e-12)
    assert 0 <= min(margins) and max(margins) <= 2.0 * config.margin.end_fraction + 1e-12


def test_a_limited_offer_does_not_drop_points_that_still_fit():
    cloud = SurfaceCloud(np.zeros(3), np.ones(3), cells=1, cell_capacity=100, epsilon=0.01,
                         capacity=1000, seed=0)
    cloud.add(np.random.default_rng(2).uniform(0, 1, (500, 3)), 0)
    for _ in range(4):
        cloud.offer(limit=20)
    assert len(cloud.filtered_rows) == 80 and cloud.pending.size == 420
    cloud.offer(limit=None)
    assert len(cloud.filtered_rows) == 100 and cloud.pending.size == 0


class ConstantDepth:
    """A depth source seeing the same depth everywhere (a stand-in for sky at the far plane)."""

    needs_sources = False
    reads_ground_truth = False

    def __init__(self, value, far_limit):
        self.value, self.far_limit = value, far_limit

    def depth(self, frame, world_T_cam, sources, K, scale):
        return np.full(frame.rgb.shape[:2], self.value, dtype=np.float32)


@pytest.mark.parametrize("value, expect_points", [(0.99, False), (0.3, True)])
def test_far_plane_depth_says_nothing(value, expect_points):
    from workers.reconstruction import Reconstruction

    scene = castle()
    models = models_config()
    recon = Reconstruction(scene.box, scene.K, scene.height, scene.width, explorer_config(proxies=3000),
                           models, Networks.fresh(models, 0), ConstantDepth(value, 0.98), seed=0)
    seen = recon.perceive(scene.render_pose(int(scene.start_poses[0])))
    recon.integrate([seen])
    assert (len(seen.points) > 0) == expect_points
    assert (recon.proxies.n_in_view.sum() > 0) == expect_points
