"""What a training or replay run does, read and checked in full before Ray starts: every
room's typed config from the plain dict, the learner's and the explorers' specs, the budget, how
Ray runs and how many torch threads each process gets (SystemPlan, plan_of)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from macarons_config.errors import ConfigError
from macarons_config.readers import Section, integer
from macarons_launch.config import ROOT
from macarons_launch.scene_checks import check_scene_files

if TYPE_CHECKING:  # the rooms (torch and all) are imported when a plan is made, not with this module
    from learner.config import BudgetConfig
    from learner.service import LearnerSpec
    from workers.service import ExplorerSpec


@dataclass(frozen=True)
class SystemPlan:
    """What a run does, fully validated: specs of the learner and explorers, budget, Ray."""

    run_dir: Path
    memory_url: str
    learner: LearnerSpec
    explorer: ExplorerSpec
    workers: int
    budget: BudgetConfig
    ray_address: str | None
    ray_cpus: int | None
    poll_s: float
    progress: bool
    resumed: bool
    # The training track (workers.config.TRACKS): "rgb", or the "perfect_depth" ablation.
    track: str = "rgb"
    ray_log_to_console: bool = False
    # What each actor asks Ray for (macarons_launch.devices.placement): {"num_gpus", "resources"}.
    learner_placement: dict = field(default_factory=dict)
    explorer_placement: dict = field(default_factory=dict)


def checked_initial_weights(given: str, models, preset: str | None) -> Path:
    """The absolute path of learner.initial_weights (as given, else relative to the repository),
    refused before Ray starts when it is missing or does not fit the configured models."""
    from models.networks import Networks
    from models.weights_file import WeightsFileError

    path = Path(given).expanduser()
    if not path.is_absolute() and not path.exists():
        path = ROOT / path
    if not path.is_file():
        raise ConfigError("learner.initial_weights", f"no weights file at {given!r}")
    try:
        Networks.load(path, models, preset)
    except WeightsFileError as error:
        raise ConfigError("learner.initial_weights", str(error)) from error
    return path.resolve()


def plan_of(plain: dict, run_dir: Path, resumed: bool, task: str) -> SystemPlan:
    """Every room's config from the plain dict; raises ConfigError naming the key."""
    from evaluation.explorer_log import ExplorerGroundTruth
    from learner.config import BudgetConfig, LearnerConfig
    from learner.replay import replay_settings
    from learner.service import LearnerSpec
    from memory_store.config import MemoryConfig
    from models.config import ModelsConfig
    from scenes.config import ScenesConfig
    from workers.config import ExplorerConfig
    from workers.service import ExplorerSpec

    workers, seed = _workers_and_seed(plain, task)
    learner_config = LearnerConfig.from_cfg(plain)
    models = ModelsConfig.from_cfg(plain)
    explorer = ExplorerConfig.from_cfg(plain)
    if learner_config.track != explorer.track:
        raise ConfigError("track", f"read as {learner_config.track!r} by the learner and {explorer.track!r} "
                                   f"by the explorers")
    memory = MemoryConfig.from_cfg(plain)
    scenes = ScenesConfig.from_cfg(plain)
    check_scene_files(scenes)
    if learner_config.augmentation.mirror_probability > 0 and models.history.azimuth_bins % 2:
        raise ConfigError("learner.augmentation.mirror_probability",
                          f"mirroring needs an even models.history.azimuth_bins, got {models.history.azimuth_bins}")
    budget = BudgetConfig.from_dict(plain.get("budget"))
    train = Section(plain.get("train"), "train")
    ray_section = _ray_section(plain)
    cpus = ray_section.get("num_cpus")
    threads = thread_counts(cpus or os.cpu_count() or 1, workers if task == "train" else 0,
                            learner_config.replay.frozen, ray_section.get("explorer_threads"),
                            ray_section.get("learner_threads"))
    coverage, diagnostics = _ground_truth(plain, train.boolean("log_coverage", False), task, seed)
    ground_truth = None if coverage is None and diagnostics is None else ExplorerGroundTruth(
        coverage, diagnostics, seed, explorer.steps, explorer.sensor_range,
        map_capacity=surface_capacity(explorer, scenes.camera.height, scenes.camera.width))
    url = memory.url or str(run_dir / "memory.zarr")
    fault = _fault(plain.get("fault"))
    if learner_config.coverage_distant_steps and explorer.coverage_proxies != "all":
        raise ConfigError("learner.coverage_distant_steps",
                          f"{learner_config.coverage_distant_steps} needs explorer.coverage_proxies=all (the steps "
                          f"must store every proxy a distant camera may draw), got {explorer.coverage_proxies!r}")
    settings = replay_settings(explorer, models, scenes.camera, learner_config.augmentation,
                               learner_config.coverage_distant_steps)
    if learner_config.initial_weights is not None:
        learner_config = replace(learner_config, initial_weights=str(
            checked_initial_weights(learner_config.initial_weights, models, plain.get("preset_name"))))
    learner_spec = LearnerSpec(config=learner_config, settings=settings, memory=memory, memory_url=url,
                               run_dir=str(run_dir), seed=seed, stop_when_caught_up=(task == "replay"),
                               threads=threads["learner"])
    explorer_spec = ExplorerSpec(explorer=explorer, models=models, memory=memory, scenes=scenes,
                                 memory_url=url, run_dir=str(run_dir), workers=max(workers, 1), seed=seed,
                                 ground_truth=ground_truth, fault=fault, threads=threads["explorer"],
                                 profile_dir=ray_section.get("profile_dir"))
    return SystemPlan(run_dir=run_dir, memory_url=url, learner=learner_spec, explorer=explorer_spec,
                      workers=workers, budget=budget, ray_address=ray_section.get("address"), ray_cpus=cpus,
                      ray_log_to_console=ray_section.get("log_to_console", False),
                      poll_s=train.number("poll_s", 0.5, low=0, low_open=True),
                      progress=train.boolean("progress", True),
                      resumed=resumed, track=explorer.track,
                      **_placements(ray_section, learner_config.device, explorer.device, workers, task))


def _workers_and_seed(plain: dict, task: str) -> tuple[int, int]:
    """workers: explorers to run (training's default: one; task=replay runs none); seed."""
    top = Section(plain, "")
    workers = top.optional(integer, "workers", minimum=1 if task == "train" else 0)
    return (1 if workers is None else workers), top.integer("seed", 0)


def _fault(fault) -> dict | None:
    """The `fault` key (tests): null, or {explorer: i, after_steps: s}."""
    if fault is not None and not (isinstance(fault, dict) and {"explorer", "after_steps"} <= set(fault)):
        raise ConfigError("fault", f"must be null or {{explorer: i, after_steps: s}}, got {fault!r}")
    return fault


def _placements(ray_section: dict, learner_device: str, explorer_device: str, workers: int, task: str) -> dict:
    """The learner's and the explorers' Ray requests; the learner shares the GPUs with the
    explorers of a training run (task=replay: it has them alone)."""
    from macarons_launch.devices import placement

    actors = 1 + (workers if task == "train" else 0)
    joined = bool(ray_section.get("address"))
    return {"learner_placement": placement("learner", learner_device, ray_section, actors, joined),
            "explorer_placement": placement("explorer", explorer_device, ray_section, actors, joined)
            if task == "train" else {}}


def _ray_section(plain: dict) -> dict:
    """The `ray` section, checked: log_to_console true or false; num_cpus and the thread counts
    integers >= 1 or null (automatic)."""
    ray_section = Section(plain.get("ray"), "ray")
    ray_section.boolean("log_to_console", False)
    for key in ("num_cpus", "explorer_threads", "learner_threads"):
        ray_section.optional(integer, key, minimum=1)
    return ray_section.values


def _ground_truth(plain: dict, log_coverage: bool, task: str, seed: int):
    """Ground truth the explorers log, never train on: (the coverage curve's settings when
    train.log_coverage, the learning diagnostics' settings when evaluation.diagnostics_every
    asks for them), both by the evaluation's protocol; None for what is not logged."""
    from evaluation.config import EvaluationConfig

    evaluation = None
    if task == "train" and (plain.get("evaluation") is not None or log_coverage):
        evaluation = EvaluationConfig.from_dict(plain.get("evaluation"), policy="random", seed=seed)
    coverage = evaluation.coverage if evaluation is not None and log_coverage else None
    diagnostics = evaluation.diagnostics if evaluation is not None else None
    return coverage, diagnostics


def surface_capacity(explorer, height: int, width: int) -> int:
    """The rows an explorer's S_t may hold (workers.reconstruction.Reconstruction's own rule)."""
    frames = explorer.initial_frames + 1 + explorer.steps * explorer.frames_per_step
    return explorer.surface_capacity or frames * int(explorer.point_fraction * height * width)


def thread_counts(cpus: int, workers: int, frozen: bool, explorer: int | None = None,
                  learner: int | None = None) -> dict[str, int]:
    """Torch threads per explorer process and for the learner; None: automatic. The cores are
    shared out so that no thread waits for a core: each explorer gets cpus // (explorers, plus
    the learner when it trains), and a training learner the cores the explorers leave. More
    threads than cores costs more than it gives: OpenMP threads spin waiting for one another
    (measured: 2 explorers x 2 threads on 2 cores fly 10% slower than 2 x 1)."""
    busy = workers + (0 if frozen else 1)
    explorer = explorer or max(1, cpus // max(busy, 1))
    learner = learner or (1 if frozen else max(1, cpus - workers * explorer))
    return {"explorer": explorer, "learner": learner}
