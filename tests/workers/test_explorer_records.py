"""Step records: typed <-> memory record <-> Zarr store round trips, unchanged."""

from dataclasses import fields

import numpy as np
import torch
import pytest

from memory_store import MemoryStore, MemoryWriter, read_frames
from workers.explorer import Explorer
from models.networks import Networks
from macarons_contracts.step_record import (StepRecord, explorer_schema, macarons_store_settings, read_step,
                                            surface_capacity_of)

from explorer_fixtures import castle, explorer_config, models_config


def assert_same(a: StepRecord, b: StepRecord):
    for field in fields(StepRecord):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray):
            y = np.asarray(y)
            assert x.shape == y.shape, field.name
            assert x.dtype == y.dtype, field.name
            np.testing.assert_array_equal(x, y, err_msg=field.name)
        else:
            assert x == y, field.name


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    scene = castle()
    models = models_config()
    config = explorer_config(steps=3, proxies=600, occupancy_queries=64)
    schema = explorer_schema(config, models, scene.height, scene.width)
    settings = macarons_store_settings(config, scene.height, scene.width, slots_per_explorer=2,
                                       preset="test")
    store = MemoryStore.create(tmp_path_factory.mktemp("memory") / "memory.zarr", schema, settings)
    writer = MemoryWriter(store, explorer_id=3)
    explorer = Explorer(config, models, Networks.fresh(models, 0), explorer_id=3, writer=writer,
                        depth="ground_truth", weights_version=7)
    result = explorer.run(scene, int(scene.start_poses[1]), seed=5)
    return store, result, config, scene


def test_records_round_trip_through_the_memory_record(written):
    _, result, _, _ = written
    for record in result.records:
        assert_same(record, StepRecord.from_memory(record.to_memory()))


def test_records_round_trip_through_the_store(written):
    store, result, config, scene = written
    assert len(result.records) == config.steps
    for record in result.records:
        assert (record.explorer_id, record.weights_version) == (3, 7)
        assert_same(record, read_step(store, 3, 0, record.step))
    frame0 = read_frames(store, 3, 0, "rgb", 0, 1)[0]
    np.testing.assert_array_equal(frame0, result.start.rgb)
    proxies = store.open_array("explorer_003/slot_00/proxy_xyz")[...]
    np.testing.assert_array_equal(proxies, result.reconstruction.proxies.points.astype(np.float32))


def test_replayed_surface_state_matches_the_explorer(written):
    """The learner's view of S_t and S'_t, rebuilt from appended rows, is the explorer's."""
    store, result, _, _ = written
    records = [read_step(store, 3, 0, s) for s in range(len(result.records))]
    surface = np.concatenate([r.surface_xyz for r in records])
    filtered = np.concatenate([r.filtered_row for r in records])
    recon = result.reconstruction
    # S'_t point for point and in order; S_t itself is stored step by step in Z-order.
    np.testing.assert_array_equal(surface[filtered], recon.surface.filtered())
    assert len(surface) == recon.surface.count
    begin = 0
    for r in records:
        block = recon.surface.points[begin:begin + len(r.surface_xyz)]
        np.testing.assert_array_equal(np.sort(r.surface_xyz, axis=0), np.sort(block, axis=0))
        begin += len(r.surface_xyz)
    for r in records:
        assert 0 < r.inputs_filtered_rows[0] <= len(filtered)
        assert r.inputs_surface_rows[0] <= len(surface)


def test_schema_sizes_follow_the_config():
    models = models_config()
    config = explorer_config(steps=4, frames_per_step=3, proxies=123, occupancy_queries=45)
    schema = explorer_schema(config, models, 36, 64)
    assert schema["proxy_xyz"].row_shape == (123, 3)
    assert schema["query_history"].row_shape == (45, 13)
    assert schema["coverage_history"].row_shape == (13,) and schema["coverage_history"].own_rows
    assert schema["coverage_index"].capacity == 4 * 123
    assert schema["query_index"].row_shape == (45,)
    assert schema["coverage_target"].row_shape == (4,)
    assert schema["surface_xyz"].capacity == surface_capacity_of(config, 36, 64) == \
        (2 + 1 + 4 * 3) * int(0.1 * 36 * 64)


def test_a_record_of_the_wrong_shape_is_refused_and_nothing_is_lost(written):
    store, result, config, scene = written
    writer = MemoryWriter(store, explorer_id=4)
    explorer = Explorer(config, models_config(), Networks.fresh(models_config(), 0), explorer_id=4,
                        writer=writer, depth="ground_truth")
    good = explorer.run(scene, int(scene.start_poses[0]), seed=2).records[0]
    bad = StepRecord(**{**{f.name: getattr(good, f.name) for f in fields(StepRecord)},
                        "trajectory": 1, "step": 0, "query_index": good.query_index[:-1]})
    writer.begin_trajectory(*_meta(writer, good, result))
    with pytest.raises(Exception, match="query_index"):
        writer.write_step(bad.to_memory())
    assert_same(good, read_step(store, 4, 0, 0))


def _meta(writer, good, result):
    from memory_store.records import TrajectoryMeta
    return (TrajectoryMeta(writer.explorer_id, "castle", 0, 0), result.start.slot_arrays(),
            result.start.frame0())


def test_carving_state_agrees_with_the_query_targets(written):
    _, result, _, _ = written
    occupied, known = result.reconstruction.proxies.pseudo_occupancy(0.95)
    last = result.records[-1]
    np.testing.assert_array_equal(last.proxy_carving, known.astype(np.uint8) + occupied)
    for record in result.records:
        index = record.query_index[:record.query_count[0]]
        np.testing.assert_array_equal(record.proxy_carving[index], 1 + record.query_occupancy[:len(index)])


def test_new_weights_reach_the_next_trajectory():
    scene = castle()
    models = models_config()
    explorer = Explorer(explorer_config(steps=1, proxies=300), models, Networks.fresh(models, 0))
    newer = Networks.fresh(models, 9).state_dicts()
    explorer.load_weights(newer, version=12)
    result = explorer.run(scene, int(scene.start_poses[0]), seed=0)
    assert result.records[0].weights_version == 12
    for name, tensor in newer["occupancy"].items():
        assert torch.equal(explorer.networks.occupancy.state_dict()[name], tensor)


def test_stored_surface_order_is_a_z_order_permutation_within_each_step():
    from workers.step_record import StoredSurfaceOrder, morton_codes

    rng = np.random.default_rng(0)
    order = StoredSurfaceOrder(np.zeros(3), np.ones(3), capacity=50)
    first, second = rng.random((20, 3)), rng.random((30, 3))
    a, b = order.add(0, first), order.add(20, second)
    assert sorted(a) == list(range(20)) and sorted(b) == list(range(30))
    assert np.all(np.diff(morton_codes(second[b], np.zeros(3), np.ones(3)).astype(np.int64)) >= 0)
    stored = np.concatenate([first[a], second[b]])
    rows = rng.permutation(50)[:17]                       # any S_t rows, e.g. S'_t's
    np.testing.assert_array_equal(stored[order.stored(rows)], np.concatenate([first, second])[rows])
    # Z-order: the code interleaves x, y, z bits (x lowest).
    codes = morton_codes(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]), np.zeros(3), np.ones(3), bits=1)
    assert codes.tolist() == [1, 2, 4]


def test_a_store_of_the_previous_schema_is_refused_with_what_differs(tmp_path):
    from dataclasses import replace as changed

    from memory_store import StoreMismatchError
    from memory_store import layout
    from memory_store.schema import LAYOUT_VERSION
    from macarons_contracts.step_record import SCHEMA_VERSION

    models = models_config()
    config = explorer_config(steps=2, proxies=50, occupancy_queries=8)
    schema = explorer_schema(config, models, 36, 64)
    settings = macarons_store_settings(config, 36, 64, slots_per_explorer=1)
    old = changed(schema, version=SCHEMA_VERSION - 1,
                  arrays=tuple(a for a in schema.arrays if a.name != "query_history"))
    store = MemoryStore.create(tmp_path / "old.zarr", old, settings)
    stamp = dict(store.root.attrs[layout.STAMP_KEY], layout_version=1)
    store.root.attrs[layout.STAMP_KEY] = stamp                # written by the previous layout too
    with pytest.raises(StoreMismatchError) as refused:
        MemoryStore.open(tmp_path / "old.zarr", schema, settings)
    message = str(refused.value)
    assert f"schema.version: store has {SCHEMA_VERSION - 1}, run has {SCHEMA_VERSION}" in message
    assert "schema.arrays.query_history: missing in the store" in message
    assert f"layout_version: store has 1, this code writes {LAYOUT_VERSION}" in message
