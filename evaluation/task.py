"""The `task=evaluate` body: fly every (scene, start, policy) item, write every output.

The launch layer (macarons_launch/evaluate.py) only composes and validates the config, then calls
``run_task`` (with its Ray actors as the `fly` when workers > 1).
"""

from __future__ import annotations

import sys
from pathlib import Path

from evaluation.config import EvaluationConfig
from evaluation.reports import write_reports
from evaluation.runner import Trajectory


def fly_in_process(scenes_config, config: EvaluationConfig, folder: Path, items, progress, worker=None) -> list:
    """Fly every item in this process, in order (workers=1); returns their ItemResults. worker:
    an EvaluationWorker writing into `folder` whose scenes are already built (a resume's), else
    a new one."""
    from evaluation.worker import EvaluationWorker

    if worker is None:
        worker = EvaluationWorker(scenes_config, config, folder)
    results = []
    with progress as advance:
        for item in items:
            advance(description=f"{scenes_config.scenes[item.scene_number].name} / {item.policy} / "
                                f"start {item.start_number}")
            results.append(worker.run(item, on_step=advance))
            progress.finished(results[-1].trajectory, len(results), len(items))
    return results


def run_task(scenes_config, config: EvaluationConfig, run_dir: Path, stream=None,
             fly=fly_in_process, reuse=None) -> tuple[list[Trajectory], dict]:
    """Evaluate config.policies on the configured scenes; write into run_dir:
    trajectories/*.json (one per run, as it finishes), results.json, results.md,
    coverage_<scene>.png and coverage_summary.png. Returns the trajectories and paths.

    fly(scenes_config, config, folder, items, progress) flies the items (evaluation.worker)
    and returns their ItemResults in any order: fly_in_process, or macarons_launch.evaluate's Ray
    actors for workers > 1. The results are put back in the serial order. reuse: a resumed
    evaluation's evaluation.reuse.Reuse (plan_reuse of these items): only its `to_fly` are
    flown, its `results` (rebuilt from their files) are reported with them."""
    from evaluation.learned_weights import announcements
    from evaluation.runner import Progress
    from evaluation.worker import evaluation_items

    run_dir = Path(run_dir)
    stream = sys.stdout if stream is None else stream
    for line in announcements(config):
        print(line, file=stream)
    print(f"{len(scenes_config.scenes)} scene(s), {config.n_starts} start(s), {len(config.policies)} "
          f"policies", file=stream)
    items = evaluation_items(len(scenes_config.scenes), config)
    reused, to_fly = [], items
    if reuse is not None:
        reused, to_fly = list(reuse.results), list(reuse.to_fly)
        print(reuse.line(), file=stream)
        warning = reuse.warning(config)
        if warning:
            print(warning, file=stream)
    progress = Progress(config.progress, len(to_fly) * config.steps, stream=stream)
    flown = fly(scenes_config, config, run_dir / "trajectories", to_fly, progress) if to_fly else []
    results = sorted([*reused, *flown], key=lambda result: result.item.order)
    if [r.item.order for r in results] != list(range(len(items))):
        raise RuntimeError(f"{len(results)} trajectories came back for {len(items)} asked")
    trajectories = [result.trajectory for result in results]
    records = {result.trajectory.scene_name: result.scene_record for result in results}
    from scenes.identity import scene_identity

    # Which scenes the learned policies' weights trained on is matched by these (seen / unseen).
    identities = {scene.name: scene_identity(scene) for scene in scenes_config.scenes}
    paths = write_reports(run_dir, trajectories, config, records,
                          resumed=None if reuse is None else reuse.summary(), scene_identities=identities)
    print(paths["table"].read_text(), file=stream)
    print(f"results in {run_dir}", file=stream)
    return trajectories, paths
