"""Replay as in the paper, on a memory written by real explorers: every batch is the newly
acquired data (the newest item of each explorer) plus `learner.batch` uniform draws over every
kept item; the uniform draws are uniform; the learner trains on what it logs in replay.csv."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats

import memory_store.sampler as sampler_module
from macarons_config.errors import ConfigError
from learner.config import LearnerConfig
from learner.learner import Learner
from learner.replay import LOSSES, coverage_targets, replay_settings, sampling_kinds
from memory_store import MemorySampler, MemoryStore, SamplingKind
from memory_store.batch import item_count, item_index
from memory_store.config import MemoryConfig
from scenes.config import CameraConfig

STEPS = {0: (6, 6), 1: (3,)}      # explorer -> steps of each of its trajectories, in flight order
NETWORKS = ("depth", "occupancy", "coverage")


@pytest.fixture(scope="module")
def flown(compose_tiny, tmp_path_factory):
    """Two tiny-preset explorers on the tiny castle (explorer 0: two trajectories of 6 steps,
    explorer 1: one of 3), real Explorer and MemoryWriter. After each committed step a
    prefetching sampler (the learner's) draws one batch of every kind that has an item."""
    from memory_store import MemoryWriter
    from models.config import ModelsConfig
    from scenes.config import ScenesConfig
    from scenes.scene import build_scene, scene_mesh_for
    from workers.config import ExplorerConfig
    from workers.explorer import Explorer
    from models.networks import Networks
    from macarons_contracts.step_record import explorer_schema, macarons_store_settings

    plain = compose_tiny(f"explorer.steps={max(max(s) for s in STEPS.values())}")
    scenes = ScenesConfig.from_cfg(plain)
    first = scenes.scenes[0]
    scene = build_scene(scene_mesh_for(first), first, scenes.camera, first.name)
    explorer_cfg, models = ExplorerConfig.from_cfg(plain), ModelsConfig.from_cfg(plain)
    memory = MemoryConfig.from_cfg(plain)
    url = str(tmp_path_factory.mktemp("flown") / "memory.zarr")
    store = MemoryStore.create(url, explorer_schema(explorer_cfg, models, scene.height, scene.width),
                               macarons_store_settings(explorer_cfg, scene.height, scene.width,
                                                       memory.slots_per_explorer))
    config = LearnerConfig.from_dict(plain["learner"], plain["replay"])
    kinds = sampling_kinds(models.depth.num_sources)
    networks = Networks.fresh(models, seed=0)
    sampler = MemorySampler.from_config(store, kinds, memory, seed=5)
    after_commit = []                   # (explorer, trajectory, step, {kind: Batch})

    def sample_after(explorer):
        def on_step(record):
            views = sampler.committed_views()
            batches = {name: sampler.sample(name, config.batch[name]) for name, kind in kinds.items()
                       if any(item_count(kind, v.committed, store.settings.frames_per_step) for v in views)}
            after_commit.append((explorer, record.trajectory, record.step, batches))
        return on_step

    # Every writer exists before the first flight, as in a run (the sampler lists explorers
    # at most once a second).
    writers = {explorer: MemoryWriter(store, explorer) for explorer in STEPS}
    try:
        for explorer, lengths in STEPS.items():
            for k, steps in enumerate(lengths):
                Explorer(replace(explorer_cfg, steps=steps), models, networks, explorer, writers[explorer],
                         depth="ground_truth", on_step=sample_after(explorer)).run(
                    scene, int(scene.start_poses[(explorer + k) % len(scene.start_poses)]), seed=10 * explorer + k)
    finally:
        sampler.close()
        for writer in writers.values():
            writer.close()
    return {"url": url, "plain": plain, "config": config, "kinds": kinds, "models": models,
            "explorer": explorer_cfg, "after_commit": after_commit, "frames_per_step": explorer_cfg.frames_per_step}


def _universe(flown, name):
    """Every item of a kind in the flown memory, as (explorer, trajectory, step or target frame),
    from the flight plan alone."""
    kind, n = flown["kinds"][name], flown["frames_per_step"]
    return {(e, t, item_index(kind, o)) for e, lengths in STEPS.items() for t, steps in enumerate(lengths)
            for o in range(item_count(kind, steps, n))}


def _key(batch, i, name):
    index = batch.ids.frame if name == "depth" else batch.ids.step
    return int(batch.ids.explorer_id[i]), int(batch.ids.trajectory[i]), int(index[i])


def _sampler(flown, seed=0, prefetch_depth=0, light=False):
    """The learner's kinds; light: the same items (same mode and window) reading one small
    array each, for tests that draw thousands of items and check only where they come from."""
    kinds = flown["kinds"]
    if light:
        kinds = {name: SamplingKind(k.mode, ("world_T_cam",) if k.mode == "window" else ("query_count",),
                                    k.previous, k.following) for name, k in kinds.items()}
    return MemorySampler(MemoryStore.open(flown["url"], read_only=True), kinds, seed=seed,
                         prefetch_depth=prefetch_depth)


def test_the_batch_after_a_commit_holds_that_step_and_every_inserted_step_is_replayed(flown):
    n = flown["frames_per_step"]
    replayed = {name: set() for name in NETWORKS}
    for explorer, trajectory, step, batches in flown["after_commit"]:
        for name, batch in batches.items():
            newest = [_key(batch, i, name) for i in range(batch.size) if batch.ids.newest[i]]
            assert batch.size == len(newest) + flown["config"].batch[name]
            assert batch.ids.newest[:len(newest)].all() and not batch.ids.newest[len(newest):].any()
            mine = [k for k in newest if k[0] == explorer]
            if name == "depth":
                # The newest window targets the last frame whose next frame is committed;
                # a trajectory's step 0 offers none yet (the window reaches back m frames).
                if step >= 1:
                    assert mine == [(explorer, trajectory, (step + 1) * n - 1)]
                    assert batch.ids.step[newest.index(mine[0])] == step
            else:
                assert mine == [(explorer, trajectory, step)]
            replayed[name] |= {_key(batch, i, name) for i in range(batch.size)}
    assert len(flown["after_commit"]) == sum(sum(s) for s in STEPS.values())
    for name in ("occupancy", "coverage"):
        assert replayed[name] == _universe(flown, name)
    # After the flight, at the preset's batch sizes, the uniform draws alone reach every item.
    sampler = _sampler(flown, seed=1, light=True)
    for name in NETWORKS:
        drawn = set()
        for _ in range(300):
            batch = sampler.sample(name, flown["config"].batch[name])
            drawn |= {_key(batch, i, name) for i in range(batch.size) if not batch.ids.newest[i]}
        assert drawn == _universe(flown, name), name


def _slot_uniform(rng, kind, views, draws, frames_per_step):
    """A deliberately biased sampler: a slot uniformly, then one of its items uniformly."""
    views = [v for v in views if item_count(kind, v.committed, frames_per_step)]
    picked = rng.integers(0, len(views), size=draws)
    return [(views[p], item_index(kind, int(rng.integers(0, item_count(kind, views[p].committed, frames_per_step)))),
             False) for p in picked]


@pytest.mark.parametrize("name", ["occupancy", "depth"])
def test_uniform_draws_pass_a_chi_square_test_a_slot_uniform_sampler_fails(flown, name, monkeypatch):
    universe = sorted(_universe(flown, name))

    def counts():
        sampler = _sampler(flown, seed=3, light=True)
        observed = dict.fromkeys(universe, 0)
        for _ in range(len(universe)):               # 50 expected draws per item
            batch = sampler.sample(name, 50)
            for i in range(batch.size):
                if not batch.ids.newest[i]:
                    observed[_key(batch, i, name)] += 1     # KeyError: not an item of the memory
        return np.array([observed[k] for k in universe])

    uniform = counts()
    assert uniform.sum() == 50 * len(universe) and uniform.min() > 0
    assert stats.chisquare(uniform).pvalue > 1e-3
    monkeypatch.setattr(sampler_module, "uniform_items", _slot_uniform)
    biased = counts()
    assert biased.sum() == 50 * len(universe)
    assert stats.chisquare(biased).pvalue < 1e-3


def _learner(flown, replay=None, learner=None, prefetch_depth=0, seed=0):
    plain = flown["plain"]
    config = LearnerConfig.from_dict({**plain["learner"], **(learner or {})}, replay or plain["replay"])
    settings = replay_settings(flown["explorer"], flown["models"], CameraConfig.from_dict(plain["camera"]), None)
    return Learner(config, settings, _sampler(flown, seed, prefetch_depth), seed=0), settings


@pytest.mark.parametrize("batch", [None, {"depth": 3, "occupancy": 2, "coverage": 2}])
def test_each_update_trains_on_the_newest_of_both_explorers_plus_batch_uniform_draws(flown, batch):
    learner, _ = _learner(flown, learner=None if batch is None else {"batch": batch})
    try:
        for name in NETWORKS:
            result = learner.update(name)
            assert result.loss is not None and np.isfinite(result.loss)
            ids = result.items
            assert len(ids.explorer_id) == 2 + learner.config.batch[name]
            assert ids.newest.tolist() == [True, True] + [False] * learner.config.batch[name]
            assert ids.explorer_id[:2].tolist() == [0, 1]
    finally:
        learner.sampler.close()


@pytest.mark.parametrize("name", ["occupancy", "coverage"])
def test_a_batch_loss_is_the_mean_of_its_items_losses(flown, name):
    """Larger batches: each item's ragged rows (S'_t, coverage rows) are its own, and the batch
    loss is the mean over the items that have one. Which items teach nothing (coverage targets
    all zero, no occupancy query) depends on the exact flight, which floating point and library
    versions move: the test draws batches until one holds at least two items with a loss and
    checks that exactly the items without one have nothing to teach."""
    learner, settings = _learner(flown)
    sampler = learner.sampler
    net = getattr(learner.networks, name)
    for _ in range(20):
        batch = sampler.sample(name, 4)
        generator = torch.Generator().manual_seed(0)        # consumed item after item in both
        alone = [LOSSES[name](net, sampler.read(name, *_key(batch, i, name)), settings, generator)
                 for i in range(batch.size)]
        if sum(a is not None for a in alone) >= 2:
            break
    assert batch.size == 6 and sum(a is not None for a in alone) >= 2
    for i, a in enumerate(alone):
        assert (a is None) == (not _teaches(batch, i, name)), i
    together = LOSSES[name](net, batch, settings, torch.Generator().manual_seed(0))
    torch.testing.assert_close(together, torch.stack([a for a in alone if a is not None]).mean(),
                               rtol=1e-5, atol=1e-6)


def _teaches(batch, i, name) -> bool:
    """Whether item i has a loss, read from its arrays alone (not through the loss)."""
    if name == "coverage":
        return bool(np.any(coverage_targets(batch, i) > 0))
    filtered = batch.ragged["filtered_row"].item(i)[:int(batch.arrays["inputs_filtered_rows"][i][0])]
    return int(batch.arrays["query_count"][i][0]) > 0 and len(filtered) > 0


def test_three_occupancy_updates_per_insert_draw_three_different_batches(flown):
    """replay.occupancy=3 through the learner's prefetching sampler: the generator advances
    once per update, exactly as three batches built one after the other."""
    learner, _ = _learner(flown, replay={"depth": 0, "occupancy": 3, "coverage": 0},
                          learner={"batch": {"depth": 2, "occupancy": 4, "coverage": 1}}, prefetch_depth=2, seed=8)
    try:
        results = []
        while (result := learner.train_step(inserts=1)) is not None:
            results.append(result)
    finally:
        learner.sampler.close()
    assert [(r.network, r.update) for r in results] == [("occupancy", 1), ("occupancy", 2), ("occupancy", 3)]
    draws = [tuple(zip(r.items.explorer_id[~r.items.newest].tolist(), r.items.trajectory[~r.items.newest].tolist(),
                       r.items.step[~r.items.newest].tolist())) for r in results]
    assert len(set(draws)) == 3
    built = _sampler(flown, seed=8)
    expected = []
    for _ in range(3):
        b = built.sample("occupancy", 4)
        expected.append(tuple(zip(b.ids.explorer_id[~b.ids.newest].tolist(), b.ids.trajectory[~b.ids.newest].tolist(),
                                  b.ids.step[~b.ids.newest].tolist())))
    assert draws == expected


def test_every_preset_has_a_uniform_draw_per_batch_and_batch_zero_is_refused():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    conf = str(Path(__file__).resolve().parents[2] / "conf")
    for preset in ("tiny", "cpu", "paper"):
        with initialize_config_dir(config_dir=conf, version_base=None):
            plain = OmegaConf.to_container(compose("config", overrides=[f"preset={preset}"]), resolve=True)
        config = LearnerConfig.from_dict(plain["learner"], plain["replay"])
        assert all(config.batch[n] >= 1 for n in NETWORKS), preset
    for name in NETWORKS:
        with pytest.raises(ConfigError, match=f"learner.batch.{name}"):
            LearnerConfig.from_dict({"batch": {name: 0}})
