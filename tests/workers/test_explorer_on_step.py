"""The explorer's per-step hook (used by the distributed system): called once per step, in
order; weights loaded from it apply from the next step; raising from it ends the run."""

import pytest
import torch

from workers.explorer import Explorer
from models.networks import Networks

from explorer_fixtures import castle, explorer_config, models_config


class Stop(Exception):
    pass


def test_on_step_sees_each_step_and_swaps_weights_mid_trajectory():
    scene, models = castle(), models_config()
    other = Networks.fresh(models, seed=5).state_dicts()
    seen = []
    explorer = Explorer(explorer_config(steps=4, proxies=1000), models, Networks.fresh(models, 0),
                        depth="ground_truth")

    def on_step(record):
        seen.append((record.step, record.weights_version))
        if record.step == 1:
            explorer.load_weights(other, version=7)

    explorer.on_step = on_step
    result = explorer.run(scene, int(scene.start_poses[0]), seed=0)
    assert seen == [(0, 0), (1, 0), (2, 7), (3, 7)]
    assert [r.weights_version for r in result.records] == [0, 0, 7, 7]
    loaded = explorer.networks.occupancy.state_dict()
    assert all(torch.equal(loaded[k], other["occupancy"][k]) for k in loaded)


def test_raising_from_on_step_ends_the_run():
    scene, models = castle(), models_config()
    seen = []

    def on_step(record):
        seen.append(record.step)
        if record.step == 1:
            raise Stop()

    explorer = Explorer(explorer_config(steps=4, proxies=1000), models, Networks.fresh(models, 0),
                        depth="ground_truth", on_step=on_step)
    with pytest.raises(Stop):
        explorer.run(scene, int(scene.start_poses[0]), seed=0)
    assert seen == [0, 1]
