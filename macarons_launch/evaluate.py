"""task=evaluate: the evaluation's config read and checked, the run folder's config.yaml
written, and evaluation.task.run_task called, in this process (workers=1) or over N Ray actors
(workers > 1: the items of evaluation.worker spread over evaluation/actor.py's actors, each given
its next item as soon as it returns one). `resume=<evaluation folder>` continues that evaluation
with its own config.yaml (run_folder.resolved_evaluation: it may change only its starts,
policies, workers and progress bar) and reuses the trajectory files that match
(evaluation/reuse.py), all checked before anything is written. Wiring only; what an item is and
how it is flown lives in the evaluation room."""

from __future__ import annotations

import os
from functools import partial

from omegaconf import DictConfig, OmegaConf

from macarons_config.errors import ConfigError
from macarons_config.readers import integer, optional
from macarons_config.safe_files import make_folder, write_atomic
from macarons_launch.config import plain_config, run_dir_of
from macarons_launch.scene_checks import check_scene_files


def evaluate_task(cfg: DictConfig, overrides=None) -> None:
    from evaluation.config import EvaluationConfig
    from macarons_launch.run_folder import OVERRIDES, check_links, resolved_evaluation
    from scenes.config import ScenesConfig
    from workers.planner import PlannerSettings

    resumed = cfg.get("resume") is not None
    if resumed:
        plain, run_dir = resolved_evaluation(cfg, overrides)
    else:
        plain, run_dir = plain_config(cfg), run_dir_of(cfg)
    config = EvaluationConfig.from_cfg(plain, planners=PlannerSettings.from_cfg)
    scenes_config = ScenesConfig.from_cfg(plain)
    check_scene_files(scenes_config)
    check_links(run_dir, "resume" if resumed else "run_dir")
    saved = run_dir / "config.yaml"
    other = OmegaConf.load(saved).get("task_name") if saved.is_file() else None
    if other not in (None, "evaluate"):
        raise ConfigError("run_dir", f"{run_dir} holds a task={other} run; an evaluation would overwrite its "
                                     f"config.yaml: use another run_dir")
    flown = sorted((run_dir / "trajectories").glob("*.json")) if not resumed else []
    if flown:
        # A new evaluation would write over the files of this one, one by one as it flies.
        raise ConfigError("run_dir", f"{run_dir} holds an evaluation ({len(flown)} trajectory files); continue or "
                                     f"extend it with resume={run_dir} (it may change evaluation.n_starts, policy, "
                                     f"workers, evaluation.progress), or use another run_dir")
    workers = optional(integer, plain.get("workers"), "workers", minimum=1)
    if workers is None:
        workers = os.cpu_count() or 1           # evaluation's default: every core
    reuse = None
    if resumed:
        from evaluation.reuse import plan_reuse
        from evaluation.worker import evaluation_items

        # Every existing trajectory file is checked before anything is written.
        reuse = plan_reuse(scenes_config, config, run_dir / "trajectories",
                           evaluation_items(len(scenes_config.scenes), config))
    make_folder(run_dir)
    write_atomic(run_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(plain)))
    if overrides is not None and not resumed:
        # The command that made the evaluation: a resume's overrides are read as changes to it.
        write_atomic(run_dir / OVERRIDES, OmegaConf.to_yaml(OmegaConf.create(list(overrides))))

    from evaluation.task import fly_in_process, run_task
    from macarons_launch.devices import placement

    # The learned planners fly on explorer.device; each Ray actor asks for its share of the GPUs.
    device = config.planner.explorer.device if config.planner is not None else "cpu"
    evaluator = placement("explorer", device, dict(plain.get("ray") or {}), workers, joined=False)
    if workers == 1:
        fly = fly_in_process if reuse is None else partial(fly_in_process, worker=reuse.worker)
        run_task(scenes_config, config, run_dir, fly=fly, reuse=reuse)
    else:
        print(f"evaluation over {workers} Ray actors", flush=True)
        run_task(scenes_config, config, run_dir, fly=fly_on_ray(workers, run_dir, evaluator),
                 reuse=None if reuse is None else reuse.without_worker())


def fly_on_ray(workers: int, run_dir, placement: dict | None = None):
    """A `fly` for evaluation.task.run_task that uses `workers` actors of a local Ray of this
    run's own (on the loopback interface; Ray's log lines to <run_dir>/logs/ray.log), or of the
    Ray already running in this process; placement: what each actor asks Ray for
    (macarons_launch.devices.placement)."""

    def fly(scenes_config, config, folder, items, progress):
        import ray

        from evaluation.actor import remote_evaluator
        from macarons_launch.ray_local import close_ray_log, ray_log_file, start_local_ray

        owned = not ray.is_initialized()
        if owned:
            start_local_ray(max(workers, os.cpu_count() or 1), configure_logging=False)
        log = ray_log_file(run_dir) if owned else None
        try:
            actors = [remote_evaluator(scenes_config, config, str(folder), placement)
                      for _ in range(min(workers, len(items)))]
            queue, pending, results = list(items), {}, []

            def submit(actor):
                if queue:
                    pending[actor.run.remote(queue.pop(0))] = actor

            with progress:
                for actor in actors:
                    submit(actor)
                while pending:
                    ready, _ = ray.wait(list(pending), num_returns=1, timeout=5.0)
                    progress.beat(len(results), len(items))
                    for ref in ready:
                        actor = pending.pop(ref)
                        result = ray.get(ref)
                        results.append(result)
                        trajectory = result.trajectory
                        progress.trajectory_done(config.steps, f"{trajectory.scene_name} / {trajectory.policy} / "
                                                               f"start {trajectory.start_number}")
                        progress.finished(trajectory, len(results), len(items))
                        submit(actor)
            return results
        finally:
            if owned:
                ray.shutdown()
            close_ray_log(log)

    return fly
