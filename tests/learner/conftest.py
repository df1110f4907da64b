"""A small real memory (one tiny-preset explorer, 3 steps on the tiny castle) shared by the tests."""

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from pathlib import Path

CONF = str(Path(__file__).resolve().parents[2] / "conf")


def tiny_config(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base=None):
        cfg = compose("config", overrides=["preset=tiny", *overrides])
    return OmegaConf.to_container(cfg, resolve=True)


@pytest.fixture(scope="session")
def compose_tiny():
    """tiny_config for test modules (importing `conftest` by name picks whichever conftest
    module pytest loaded first)."""
    return tiny_config


def empty_tiny_memory(directory, plain):
    """(scene, explorer config, models config, url, store): the first scene of a tiny-preset
    config and an empty memory for it under directory (2 slots per explorer)."""
    from macarons_contracts.step_record import explorer_schema, macarons_store_settings
    from memory_store import MemoryStore
    from models.config import ModelsConfig
    from scenes.config import ScenesConfig
    from scenes.scene import build_scene, scene_mesh_for
    from workers.config import ExplorerConfig

    scenes = ScenesConfig.from_cfg(plain)
    first = scenes.scenes[0]
    scene = build_scene(scene_mesh_for(first), first, scenes.camera, first.name)
    explorer_cfg, models = ExplorerConfig.from_cfg(plain), ModelsConfig.from_cfg(plain)
    url = str(directory / "memory.zarr")
    store = MemoryStore.create(url, explorer_schema(explorer_cfg, models, scene.height, scene.width),
                               macarons_store_settings(explorer_cfg, scene.height, scene.width, 2))
    return scene, explorer_cfg, models, url, store


@pytest.fixture(scope="session")
def tiny_memory(tmp_path_factory):
    from memory_store import MemoryWriter
    from workers.explorer import Explorer
    from models.networks import Networks
    from workers.reconstruction import Reconstruction

    plain = tiny_config("explorer.steps=3")
    scene, explorer_cfg, models, url, store = empty_tiny_memory(tmp_path_factory.mktemp("memory"), plain)
    networks = Networks.fresh(models, seed=0)
    captured = []
    original = Reconstruction.occupancy

    network = networks.occupancy.forward

    def capture(recon, world_T_cam):
        # What the explorer feeds the occupancy network (view space), to check the replay:
        # computed apart in float64, and ("fed") the very tensors the network was called with.
        from scenes.camera import invert_rigid
        cam_T_world = invert_rigid(world_T_cam)
        captured.append({"surface": recon.surface.filtered() @ cam_T_world[:3, :3].T + cam_T_world[:3, 3],
                         "proxies": recon.proxies.points @ cam_T_world[:3, :3].T + cam_T_world[:3, 3],
                         "world_T_cam": np.array(world_T_cam)})
        out = original(recon, world_T_cam)
        captured[-1]["features"] = out[1].numpy()
        return out

    def fed(query, surface, counts, features):
        captured[-1]["fed"] = {"query": query[0].clone(), "surface": surface[0].clone(),
                               "features": features[0].clone()}
        return network(query, surface, counts, features)

    Reconstruction.occupancy = capture
    networks.occupancy.forward = fed
    try:
        with MemoryWriter(store, 0) as writer:
            result = Explorer(explorer_cfg, models, networks, 0, writer, depth="ground_truth").run(
                scene, int(scene.start_poses[0]), seed=0)
    finally:
        Reconstruction.occupancy = original
        del networks.occupancy.forward
    return {"url": url, "plain": plain, "scene": scene, "result": result, "models": models,
            "explorer": explorer_cfg, "networks": networks, "captured": captured}
