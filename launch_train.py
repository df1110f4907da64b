"""task=train and task=replay: the supervisor of the distributed system (wiring only).

Reads the configuration into the rooms' typed configs (every error before Ray starts),
creates or opens the memory, starts one learner actor and `workers` explorer actors, watches
them (restarting dead ones, stopping at the budget or on Ctrl-C with a final checkpoint),
shows progress, writes metrics and a summary, and shuts Ray down (also between the jobs of a
-m sweep). The rooms stay plain classes: learner/service.py, workers/service.py.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from dataclasses import dataclass, replace
from pathlib import Path

from omegaconf import OmegaConf

from conf_errors import ConfigError
from launch_memory import open_memory


@dataclass(frozen=True)
class SystemPlan:
    """What a run does, fully validated: specs of the learner and explorers, budget, Ray."""

    run_dir: Path
    memory_url: str
    learner: object
    explorer: object
    workers: int
    budget: object
    ray_address: str | None
    ray_cpus: int | None
    poll_s: float
    progress: bool
    resumed: bool
    # The training track (workers.config.TRACKS): "rgb", or the "perfect_depth" ablation.
    track: str = "rgb"
    ray_log_to_console: bool = False


def _plain(node):
    return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node


def checked_initial_weights(given: str, models, preset: str | None) -> Path:
    """The absolute path of learner.initial_weights (as given, else relative to the repository),
    refused before Ray starts when it is missing or does not fit the configured models."""
    from models.networks import Networks
    from models.weights_file import WeightsFileError

    path = Path(given).expanduser()
    if not path.is_absolute() and not path.exists():
        path = Path(__file__).resolve().parent / path
    if not path.is_file():
        raise ConfigError("learner.initial_weights", f"no weights file at {given!r}")
    try:
        Networks.load(path, models, preset)
    except WeightsFileError as error:
        raise ConfigError("learner.initial_weights", str(error)) from error
    return path.resolve()


def plan_of(plain: dict, run_dir: Path, resumed: bool, task: str) -> SystemPlan:
    """Every room's config from the plain dict; raises ConfigError naming the key."""
    from evaluation.config import EvaluationConfig
    from evaluation.explorer_log import ExplorerGroundTruth
    from learner.config import BudgetConfig, LearnerConfig
    from learner.replay import replay_settings
    from learner.service import LearnerSpec
    from memory_store.config import MemoryConfig
    from models.config import ModelsConfig
    from scenes.config import ScenesConfig
    from workers.config import ExplorerConfig
    from workers.service import ExplorerSpec

    workers = plain.get("workers")
    if workers is None:
        workers = 1                      # training's default: one explorer
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < (1 if task == "train" else 0):
        raise ConfigError("workers", f"must be an integer >= 1 (explorers to run), got {workers!r}")
    seed = plain.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError("seed", f"must be an integer, got {seed!r}")
    learner_config = LearnerConfig.from_cfg(plain)
    models = ModelsConfig.from_cfg(plain)
    explorer = ExplorerConfig.from_cfg(plain)
    if learner_config.track != explorer.track:
        raise ConfigError("track", f"read as {learner_config.track!r} by the learner and {explorer.track!r} "
                                   f"by the explorers")
    memory = MemoryConfig.from_cfg(plain)
    scenes = ScenesConfig.from_cfg(plain)
    from launch import check_scene_files

    check_scene_files(scenes)
    if learner_config.augmentation.mirror_probability > 0 and models.history.azimuth_bins % 2:
        raise ConfigError("learner.augmentation.mirror_probability",
                          f"mirroring needs an even models.history.azimuth_bins, got {models.history.azimuth_bins}")
    budget = BudgetConfig.from_dict(plain.get("budget"))
    train = dict(plain.get("train") or {})
    ray_section = dict(plain.get("ray") or {})
    log_to_console = ray_section.get("log_to_console", False)
    if not isinstance(log_to_console, bool):
        raise ConfigError("ray.log_to_console", f"must be true or false, got {log_to_console!r}")
    cpus = ray_section.get("num_cpus")
    if cpus is not None and (isinstance(cpus, bool) or not isinstance(cpus, int) or cpus < 1):
        raise ConfigError("ray.num_cpus", f"must be an integer >= 1 or null, got {cpus!r}")
    for who in ("explorer", "learner"):
        value = ray_section.get(f"{who}_threads")
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ConfigError(f"ray.{who}_threads", f"must be an integer >= 1 or null (automatic), got {value!r}")
    threads = thread_counts(cpus or os.cpu_count() or 1, workers if task == "train" else 0,
                            learner_config.replay.frozen, ray_section.get("explorer_threads"),
                            ray_section.get("learner_threads"))
    # Ground truth the explorers log, never train on: the coverage curve (train.log_coverage)
    # and the learning diagnostics (evaluation.diagnostics_every), both by the evaluation's protocol.
    evaluation = None
    if task == "train" and (plain.get("evaluation") is not None or train.get("log_coverage", False)):
        evaluation = EvaluationConfig.from_dict(plain.get("evaluation"), policy="random", seed=seed)
    coverage = evaluation.coverage if evaluation is not None and train.get("log_coverage", False) else None
    diagnostics = evaluation.diagnostics if evaluation is not None else None
    ground_truth = None if coverage is None and diagnostics is None else ExplorerGroundTruth(
        coverage, diagnostics, seed, explorer.steps, explorer.sensor_range)
    url = memory.url or str(run_dir / "memory.zarr")
    fault = plain.get("fault")
    if fault is not None and not (isinstance(fault, dict) and {"explorer", "after_steps"} <= set(fault)):
        raise ConfigError("fault", f"must be null or {{explorer: i, after_steps: s}}, got {fault!r}")
    settings = replay_settings(explorer, models, scenes.camera, learner_config.augmentation)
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
                      ray_log_to_console=log_to_console,
                      poll_s=float(train.get("poll_s", 0.5)), progress=bool(train.get("progress", True)),
                      resumed=resumed, track=explorer.track)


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


def train_task(cfg, overrides: list[str] | None = None) -> dict:
    """Run training; returns the summary (also written to <run_dir>/summary.json). overrides:
    the command line's (launch_run_folder.resolved_config)."""
    from launch_run_folder import resolved_config

    plain, run_dir, resumed = resolved_config(cfg, overrides)
    plan = plan_of(plain, run_dir, resumed, "train")
    return _run(plan, plain, "train", overrides)


def replay_task(cfg, overrides: list[str] | None = None) -> dict:
    from launch_run_folder import resolved_config

    plain, run_dir, resumed = resolved_config(cfg, overrides)
    if not (plain.get("memory") or {}).get("url") and not resumed:
        raise ConfigError("memory.url", "task=replay needs an existing memory: memory.url=<path to memory.zarr>")
    plan = plan_of(plain, run_dir, resumed, "replay")
    return _run(plan, plain, "replay", overrides)


def _checks(plan: SystemPlan, task: str) -> tuple[dict | None, Path, bool]:
    """Everything that can refuse the run, read-only, under the run folder's lock: (learner
    checkpoint state or None, its path, whether the trajectories budget is already spent)."""
    from memory_store.errors import MemoryStoreError

    try:
        open_memory(plan, task, write=False)
    except MemoryStoreError as error:
        raise ConfigError("memory.url", str(error)) from error
    checkpoint = plan.run_dir / "checkpoints" / "latest.pt"
    state = None
    if checkpoint.exists():
        from learner.checkpoint import CheckpointError, load_checkpoint

        try:
            state = load_checkpoint(checkpoint)
        except CheckpointError as error:
            raise ConfigError("resume", f"the run's learner checkpoint cannot be continued: {error}") from error
        # Checkpoints written before tracks existed were all RGB-only.
        if state.get("track", "rgb") != plan.track:
            raise ConfigError("track", f"the learner checkpoint {checkpoint} was trained in track "
                                       f"{state.get('track', 'rgb')!r}, this run's track is {plan.track!r}: "
                                       f"a run keeps its track (use another run_dir)")
    spent = False
    if task == "train" and plan.budget.trajectories is not None:
        from launch_supervisor import finished_trajectories, remaining_trajectories

        finished = finished_trajectories(plan.run_dir)
        spent = not any(remaining_trajectories(plan.budget.trajectories, plan.workers, finished).values())
    if task == "train" and not spent:
        from launch import check_scenes

        check_scenes(plan.explorer.scenes)
    return state, checkpoint, spent


def _run(plan: SystemPlan, plain: dict, task: str, overrides: list[str] | None = None) -> dict:
    """Claim the run folder, check, and only then write into it and run."""
    from launch_run_folder import Claim

    claim = Claim(plan.run_dir, plan.memory_url if task == "train" else None, "resume" if plan.resumed else "run_dir")
    try:
        checked = _checks(plan, task)
    except BaseException:
        claim.refuse()
        raise
    try:
        for line in claim.accept():
            print(line, flush=True)
        return _accepted(plan, plain, task, overrides, *checked)
    finally:
        claim.release()


def _accepted(plan: SystemPlan, plain: dict, task: str, overrides, state, checkpoint: Path, spent: bool) -> dict:
    from launch_run_folder import OVERRIDES
    from memory_store.errors import MemoryStoreError

    (plan.run_dir / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(plain)))
    if overrides is not None and not plan.resumed and not (plan.run_dir / OVERRIDES).exists():
        # The command that made the run: a resume's overrides are read as changes to it (a
        # resume's own do not make the run's config, so a run without the file stays without).
        (plan.run_dir / OVERRIDES).write_text(OmegaConf.to_yaml(OmegaConf.create(list(overrides))))
    try:
        store = open_memory(plan, task)
    except MemoryStoreError as error:
        raise ConfigError("memory.url", str(error)) from error
    inserted_before = _inserted(store)
    print(track_line(plan, plain), flush=True)
    if spent:
        from launch_supervisor import finished_trajectories, trajectory_rows

        # The run's budget was spent in earlier sessions: no Ray, no new trajectory.
        finished = finished_trajectories(plan.run_dir)
        return _finish({"reason": "budget already reached", "seconds": 0.0, "task": task,
                        "finished_trajectories": {str(k): v for k, v in sorted(finished.items())},
                        "learner": _checkpoint_status(state, checkpoint), "explorers": {},
                        "restarts": {"learner": 0, "explorers": {}},
                        "trajectories": trajectory_rows(plan.run_dir)}, plan, store, inserted_before)
    import signal

    import ray

    # Ctrl-C must reach the supervisor (a background shell start ignores SIGINT otherwise);
    # it then stops the run cleanly with a final checkpoint.
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
    # A Ray already running in this process (tests, notebooks) is used and left running.
    owned = not ray.is_initialized()
    # A Ray this run starts on this host is the run's: what runs below this driver before it
    # starts is not (launch_processes.ProcessRecord).
    before_ray = None
    if owned and not plan.ray_address:
        from launch_processes import descendants

        before_ray = descendants(os.getpid())
    if owned and plan.ray_address:
        ray.init(address=plan.ray_address, include_dashboard=False, configure_logging=plan.ray_log_to_console)
    elif owned:
        start_local_ray(plan.ray_cpus or os.cpu_count(), configure_logging=plan.ray_log_to_console)
    ray_log = ray_log_file(plan.run_dir) if owned else None
    # Its processes are recorded in the run folder, so that a launch after a crash of this
    # driver can stop what it left.
    processes = None
    if before_ray is not None:
        from launch_processes import ProcessRecord

        processes = ProcessRecord(plan.run_dir, before_ray)
        processes.refresh()
    try:
        from launch_supervisor import Supervisor

        summary = Supervisor(plan, task, processes).run()
    finally:
        if owned:
            ray.shutdown()
        close_ray_log(ray_log)
        if processes is not None:
            processes.remove()
    return _finish(summary, plan, store, inserted_before)


def close_ray_log(handler: logging.Handler | None) -> None:
    """Detach and close what ray_log_file returned (None: nothing to do)."""
    if handler is not None:
        logging.getLogger("ray").removeHandler(handler)
        handler.close()


def ray_log_file(run_dir: Path) -> logging.Handler:
    """Ray's own log lines of the driver (its "ray" logger: cluster start, warnings) go to
    <run_dir>/logs/ray.log instead of the console, which keeps the run's own lines; Ray was
    started with configure_logging off, so it printed none (ray.log_to_console=true keeps them on
    the console as well). Returns the handler, removed when the run ends (the next job of a
    sweep writes its own folder's)."""
    import ray

    folder = Path(run_dir) / "logs"
    folder.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(folder / "ray.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logger = logging.getLogger("ray")
    logger.addHandler(handler)
    if logger.level == logging.NOTSET or logger.level > logging.INFO:
        logger.setLevel(logging.INFO)
    context = ray.get_runtime_context()
    logger.info("Ray %s, node %s, gcs %s (session %s)", ray.__version__, ray.util.get_node_ip_address(),
                context.gcs_address, getattr(ray._private.worker.global_worker.node, "session_name", "?"))
    return handler


LOOPBACK = "127.0.0.1"


def start_local_ray(num_cpus: int, configure_logging: bool = True) -> None:
    """Start the run's own Ray on this machine (ray.address null), every server of it bound to
    the loopback interface: the GCS, the raylet (node and object managers), the driver's and
    the workers' core workers, the dashboard and runtime-env agents. Another host reaches none
    of them; a cluster is joined with ray.address (docs/system.md, Safety and failure)."""
    import ray
    from ray._private import ray_constants

    # Ray binds its servers to the node's address, but replaces a loopback address given as
    # the node's with the machine's outward one unless it holds that no cluster can form (its
    # switch for Windows and macOS, read at import into ENABLE_RAY_CLUSTER). Set for this
    # start only: once started, Ray takes the node's address from the node.
    switch = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        # "local": a new Ray of the run's own, never one that RAY_ADDRESS or a `ray start`
        # on this machine points at. Ray's own metrics are not used here; collecting them
        # costs its agents CPU beside the explorers.
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, dashboard_host=LOOPBACK,
                 configure_logging=configure_logging,
                 _node_ip_address=LOOPBACK, _system_config={"enable_metrics_collection": False})
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = switch
    node = ray.util.get_node_ip_address()
    if node != LOOPBACK:  # a Ray that resolves addresses otherwise: refuse rather than listen outward
        ray.shutdown()
        raise RuntimeError(f"the run's local Ray started on {node}, not on the loopback interface {LOOPBACK}; "
                           f"this Ray version ({ray.__version__}) needs another way to keep it local")


def track_line(plan: SystemPlan, plain: dict) -> str:
    """The console line that names the run's track (and what the perfect-depth track changes)."""
    if plan.track == "rgb":
        return "track rgb: explorers perceive depth with the depth network (RGB only)"
    asked = (plain.get("replay") or {}).get("depth")
    return (f"track perfect_depth (ablation, the paper's MACARONS-NBV setting): explorers perceive the "
            f"renderer's depth; the depth network is not trained (replay.depth {asked} -> 0), occupancy "
            f"and coverage learn from perfect depth")


def _finish(summary: dict, plan: SystemPlan, store, inserted_before: int) -> dict:
    summary["track"] = plan.track
    summary["inserted_steps_before"] = inserted_before
    summary["explorer_threads"] = plan.explorer.threads
    summary["inserted_steps"] = _inserted(store)
    aucs = [t["auc"] for t in summary["trajectories"] if t.get("auc") is not None]
    summary["objective"] = float(sum(aucs[-plan.workers:]) / len(aucs[-plan.workers:])) if aucs else None
    from launch_supervisor import last_diagnostics

    summary["diagnostics"] = last_diagnostics(summary["trajectories"])
    (plan.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    _print_summary(summary, plan)
    return summary


def _checkpoint_status(state: dict | None, path: Path) -> dict | None:
    """The learner's counters as its checkpoint holds them (what a stopped learner would say)."""
    if state is None:
        return None
    return {"updates": dict(state["updates"]), "version": int(state["version"]),
            "last_loss": dict(state.get("last_loss") or {}), "checkpoint": str(path)}


def _inserted(store) -> int:
    return int(sum(s.inserted_steps for s in store.stats(with_bytes=False).values()))


def _print_summary(summary: dict, plan: SystemPlan) -> None:
    learner = summary.get("learner") or {}
    lines = [f"run finished ({summary['reason']}) in {summary['seconds']:.0f} s, track {plan.track}",
             f"  trajectories finished per explorer, all sessions of the run: "
             f"{summary.get('finished_trajectories') or {}}",
             f"  steps committed: {summary['inserted_steps']} (this run: "
             f"{summary['inserted_steps'] - summary['inserted_steps_before']})",
             f"  updates: {learner.get('updates')}  weights version {learner.get('version')}",
             f"  last losses: {learner.get('last_loss')}"]
    aucs = [t["auc"] for t in summary["trajectories"] if t.get("auc") is not None]
    if aucs:
        lines.append("  AUC of the last training trajectories (ground truth): "
                     + ", ".join(f"{a:.3f}" for a in aucs[-plan.workers:]))
    diagnostics = summary.get("diagnostics")
    if diagnostics:
        lines.append("  learning diagnostics of each explorer's last trajectory (ground truth, mean): "
                     + ", ".join(f"{key} {'-' if value is None else f'{value:.3f}'}"
                                 for key, value in diagnostics.items()))
    memory = summary.get("memory")
    if memory:
        lines.append(f"  memory: {memory['committed_steps']} steps in {memory['trajectories']} kept trajectories, "
                     f"{memory['bytes'] / 2**20:.1f} MiB")
    lines.append(f"  written to {plan.run_dir} (memory {plan.memory_url}, checkpoints/, metrics/, "
                 f"tensorboard/, summary.json)")
    print("\n".join(lines))
