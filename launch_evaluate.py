"""task=evaluate over N Ray actors (workers > 1): the items of evaluation.worker spread over
evaluation/actor.py's actors, each given its next item as soon as it returns one. Wiring only;
what an item is and how it is flown lives in the evaluation room."""

from __future__ import annotations

import os


def fly_on_ray(workers: int, run_dir):
    """A `fly` for evaluation.task.run_task that uses `workers` actors of a local Ray of this
    run's own (on the loopback interface; Ray's log lines to <run_dir>/logs/ray.log), or of the
    Ray already running in this process."""

    def fly(scenes_config, config, folder, items, progress):
        import ray

        from evaluation.actor import remote_evaluator
        from launch_train import close_ray_log, ray_log_file, start_local_ray

        owned = not ray.is_initialized()
        if owned:
            start_local_ray(max(workers, os.cpu_count() or 1), configure_logging=False)
        log = ray_log_file(run_dir) if owned else None
        try:
            actors = [remote_evaluator(scenes_config, config, str(folder)) for _ in range(min(workers, len(items)))]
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
