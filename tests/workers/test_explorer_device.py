"""explorer.device=cpu flies exactly what the explorer flew before devices existed (networks
never moved, the default config): the same step records, bit for bit; Reconstruction keeps its
tensors and generator on the networks' device."""

import numpy as np
import torch

from models.device import resolve_device
from models.networks import Networks
from workers.explorer import Explorer
from workers.reconstruction import Reconstruction

from explorer_fixtures import castle, explorer_config, models_config


def _fly(config, networks):
    scene = castle()
    return Explorer(config, models_config(), networks, depth="network").run(scene, int(scene.start_poses[0]), seed=1)


def test_device_cpu_flies_bit_for_bit_as_the_default():
    models = models_config()
    default = _fly(explorer_config(steps=3, proxies=1500), Networks.fresh(models, 0))
    config = explorer_config(steps=3, proxies=1500, device="cpu")
    assert config.device == "cpu" and explorer_config().device == "auto"
    moved = _fly(config, Networks.fresh(models, 0).to(resolve_device(config.device)))
    assert len(default.records) == len(moved.records) == 3
    compared = 0
    for a, b in zip(default.records, moved.records):
        for name in vars(a):
            left, right = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
            assert left.dtype == right.dtype and left.shape == right.shape, name
            assert left.tobytes() == right.tobytes(), name
            compared += 1
    assert compared > 60
    assert np.any(np.asarray(default.records[-1].depth) > 0)            # the depth network did perceive
    np.testing.assert_array_equal(default.pose_indices, moved.pose_indices)


def test_reconstruction_lives_on_the_networks_device():
    scene = castle()
    networks = Networks.fresh(models_config(), 0).to("cpu")
    from workers.depth_source import GroundTruthDepth

    recon = Reconstruction(scene.box, scene.K, scene.height, scene.width, explorer_config(), models_config(),
                           networks, GroundTruthDepth(), seed=3)
    assert recon.device == networks.device == torch.device("cpu")
    assert recon.generator.device == recon.device and recon.K_torch.device == recon.device
