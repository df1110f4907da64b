"""The stages a weights file records (macarons_contracts/training_record.py), worked out at export
from a learner checkpoint and the run folder it was written in.

This checkpoint's own stage: its track (the checkpoint's), its task (config.yaml's task_name), the
networks it updated (an update count above 0 and, for a run that started from a file
(learner.initial_weights), parameters that differ from that file's; the learner's counters start
at 0 whatever it starts from, so the counts are this stage's own), and the scenes its explorers
flew. A stage that started from a file comes after that file's stages.

Which scenes were flown: the scene names of the finished trajectories (metrics/trajectories.csv,
summary.json) and of the trajectories the memory holds (each memory slot names its scene when the
trajectory begins, so a trajectory cut short by the end of the run, whose steps the learner may
have replayed, counts too), looked up in the run's `scene` section (scenes.config.ScenesConfig:
file scenes by sha256, procedural ones by family and seed). A run with none of these records
counts every configured scene, and says so in the stage's `scenes_from`. A task=replay run flew
nothing: its scenes are those of the run that wrote the memory it replayed, found from
memory.url (<that run's folder>/memory.zarr, its config.yaml beside it) or given; when that
config cannot be found the export fails naming the file it looked for: a stage whose scenes are
unknown could not split an evaluation into seen and unseen scenes, which is what the record is for.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Mapping

import torch
import yaml

from macarons_contracts.training_record import NETWORKS, TrainingRecordError, TrainingStage, stages_of
from scenes.identity import SceneIdentity, SceneIdentityError, file_sha256, scene_identity


class StagesError(ValueError):
    """The stages cannot be worked out; the message names the file and what to pass instead."""


def read_run_config(path: Path) -> dict:
    """A run folder's config.yaml (the plain dict the launch layer saved: plain YAML)."""
    if not path.is_file():
        raise StagesError(f"{path}: no run config there")
    try:
        plain = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise StagesError(f"{path}: not a readable run config ({error})") from error
    if not isinstance(plain, dict):
        raise StagesError(f"{path}: a run config is a mapping, got {type(plain).__name__}")
    return plain


def _memory_url(plain: dict, run_folder: Path) -> str:
    return ((plain.get("memory") or {}).get("url")) or str(run_folder / "memory.zarr")


def memory_scene_names(url: str) -> set[str] | None:
    """The scenes named by the trajectories the memory holds (its slots' attrs); None when there
    is no memory at url (deleted or moved: the finished-trajectory records remain)."""
    from memory_store import MemoryStore, MemoryStoreError, NotAStoreError
    from memory_store.layout import slot_name

    names = set()
    try:
        store = MemoryStore.open(url, read_only=True)
        for explorer in store.explorer_ids():
            group = store.explorer_group(explorer)
            present = set(group.group_keys())
            for slot in range(store.settings.slots_per_explorer):
                if slot_name(slot) in present:
                    scene = group[slot_name(slot)].attrs.get("scene")
                    if scene is not None:
                        names.add(str(scene))
    except NotAStoreError:
        return None
    except MemoryStoreError as error:
        raise StagesError(f"{url}: the run's memory cannot be read for the scenes it holds ({error})") from error
    return names


def flown_scene_names(run_folder: Path, memory_url: str) -> tuple[set[str] | None, list[str]]:
    """(scene names the run's explorers flew, the records that said so); (None, []) when the run
    folder holds none of them."""
    names: set[str] = set()
    sources = []
    rows = run_folder / "metrics" / "trajectories.csv"
    if rows.is_file():
        with open(rows, newline="") as handle:
            names |= {row["scene"] for row in csv.DictReader(handle) if row.get("scene")}
        sources.append("metrics/trajectories.csv")
    summary = run_folder / "summary.json"
    if summary.is_file():
        try:
            trajectories = json.loads(summary.read_text()).get("trajectories") or []
        except (OSError, ValueError, AttributeError) as error:
            raise StagesError(f"{summary}: not a readable run summary ({error})") from error
        names |= {str(t["scene"]) for t in trajectories if isinstance(t, dict) and t.get("scene")}
        sources.append("summary.json")
    held = memory_scene_names(memory_url)
    if held is not None:
        names |= held
        sources.append("memory")
    return (names if sources else None), sources


def run_scenes(plain: dict, config_file: Path) -> tuple[tuple[SceneIdentity, ...], tuple[str, ...]]:
    """The identities of the scenes the run of config_file flew, and the records that said which."""
    from macarons_config.errors import ConfigError
    from scenes.config import ScenesConfig

    try:
        configured = ScenesConfig.from_cfg(plain).scenes
    except ConfigError as error:
        raise StagesError(f"{config_file}: {error}") from error
    run_folder = config_file.parent
    flown, sources = flown_scene_names(run_folder, _memory_url(plain, run_folder))
    if flown is None:
        chosen, sources = configured, [f"{config_file.name} (no record of flown trajectories: every configured scene)"]
    else:
        by_name = {scene.name: scene for scene in configured}
        strangers = sorted(flown - set(by_name))
        if strangers:
            raise StagesError(f"{run_folder}: trajectories were flown on {strangers}, which {config_file} does not "
                              f"configure (configured: {sorted(by_name)}): is it that run's config?")
        chosen = [scene for scene in configured if scene.name in flown]
    try:
        return tuple(scene_identity(scene) for scene in chosen), tuple(sources)
    except SceneIdentityError as error:
        raise StagesError(f"{error}; the weights record each trained-on file's sha256") from error


def memory_writer_config(plain: dict, config_file: Path, given: str | Path | None) -> tuple[Path, dict]:
    """The config.yaml of the run that wrote the memory a task=replay run replayed: `given`, else
    beside the local memory.url."""
    if given is not None:
        path = Path(given)
    else:
        url = (plain.get("memory") or {}).get("url")
        if not url or "://" in str(url):
            raise StagesError(f"{config_file}: a task=replay run whose memory.url is {url!r}: the config of the run "
                              f"that wrote that memory cannot be found from it; pass --memory-run-config <that "
                              f"run's config.yaml> (its scenes are the ones these weights learned from)")
        path = Path(url).expanduser().resolve().parent / "config.yaml"
    if not path.is_file():
        raise StagesError(f"{path}: no config.yaml of the run that wrote the replayed memory there (the scenes "
                          f"these weights learned from are that run's); pass --memory-run-config <that run's "
                          f"config.yaml>")
    writer = read_run_config(path)
    if writer.get("task_name", "train") != "train":
        raise StagesError(f"{path}: a task={writer.get('task_name')} run, but only task=train runs write a memory: "
                          f"pass --memory-run-config <the config.yaml of the run that wrote it>")
    return path, writer


def earlier_stages(state: dict, given: str | Path | None) -> tuple[tuple[TrainingStage, ...], dict | None, dict | None]:
    """(the stages of the file the run started from, its {"file", "sha256"}, its state dicts);
    ((), None, None) for a run from fresh networks. given: where that file is now, when it has
    moved since the run (the checkpoint's started_from is where it was)."""
    from learner.checkpoint import CheckpointError, load_checkpoint
    from models.weights_file import read_weights

    recorded = state.get("started_from")
    if recorded is None and given is None:
        return (), None, None
    path = Path(given if given is not None else recorded)
    if not path.is_file():
        raise StagesError(f"{path}: the weights file the run started from (learner.initial_weights) is not there; its "
                          f"stages come before this one: pass --started-from <that file>")
    digest = file_sha256(path)
    expected = state.get("started_from_sha256")
    if expected is not None and digest != expected:
        raise StagesError(f"{path} is not the file the run started from: sha256 {digest}, the checkpoint recorded "
                          f"{expected}; pass --started-from <that file>")
    try:
        models, metadata = read_weights(path)
    except (ValueError, FileNotFoundError) as error:
        raise StagesError(str(error)) from error
    try:
        # A learner checkpoint holds no record of stages: it reads as one unrecorded stage of its track.
        checkpoint = load_checkpoint(path)
        stages: tuple[TrainingStage, ...] = stages_of({"track": checkpoint.get("track", "rgb")}, str(path))
    except CheckpointError:
        try:
            stages = stages_of(metadata, str(path))
        except TrainingRecordError as error:
            raise StagesError(str(error)) from error
    return stages, {"file": path.name, "sha256": digest}, models


def updated_networks(updates: Mapping[str, int], models: Mapping[str, Mapping[str, torch.Tensor]],
                     start: Mapping[str, Mapping[str, torch.Tensor]] | None,
                     parameters: Mapping[str, set]) -> tuple[str, ...]:
    """The networks this stage updated: counted updates, and parameters moved away from the file
    it started from (an update whose batch had nothing to teach counts but steps nothing)."""
    out = []
    for name in NETWORKS:
        if int(updates.get(name, 0)) <= 0:
            continue
        if start is not None and all(torch.equal(models[name][key].float(), start[name][key].float())
                                     for key in parameters[name] if key in start[name]):
            continue
        out.append(name)
    return tuple(out)


def checkpoint_stages(state: dict, plain: dict, config_file: Path, parameters: Mapping[str, set],
                      started_from: str | Path | None = None,
                      memory_run_config: str | Path | None = None) -> tuple[TrainingStage, ...]:
    """Every stage behind the checkpoint's networks, oldest first: the started-from file's, then
    this run's (module docstring). state: the learner checkpoint; plain: its run's config.yaml
    (config_file); parameters: network -> its parameter names."""
    task = plain.get("task_name", "train")
    if task not in ("train", "replay"):
        raise StagesError(f"{config_file}: task_name {task!r}: weights are trained by task=train or task=replay")
    if task == "replay":
        scenes_file, scenes_plain = memory_writer_config(plain, config_file, memory_run_config)
    else:
        scenes_file, scenes_plain = config_file, plain
    scenes, sources = run_scenes(scenes_plain, scenes_file)
    before, started, start_models = earlier_stages(state, started_from)
    updates = {name: int(state["updates"].get(name, 0)) for name in NETWORKS}
    own = TrainingStage(
        recorded=True, track=state.get("track", "rgb"), task=task,
        networks=updated_networks(updates, state["models"], start_models, parameters), updates=updates,
        cube_initialisation=bool(state.get("initialised")) and started is None, started_from=started,
        scenes=scenes, scenes_from=tuple(f"{scenes_file.parent.name}/{source}" for source in sources))
    return (*before, own)
