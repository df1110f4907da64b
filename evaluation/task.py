"""The `task=evaluate` body: load scenes, fly every policy, write every output.

launch.py only composes and validates the config, then calls ``run``.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Sequence

from evaluation.config import EvaluationConfig
from evaluation.reports import write_reports, write_trajectory
from evaluation.runner import Trajectory, evaluate


def scene_record(scene) -> dict:
    """What a trajectory file needs to rebuild the scene: its description plus
    the scene and camera settings it was built from (when the Scene has them)."""
    record = dict(scene.description())
    for attribute in ("config", "camera"):
        value = getattr(scene, attribute, None)
        if is_dataclass(value):
            record[f"{attribute}_settings"] = asdict(value)
    return record


def run(scenes: Sequence, config: EvaluationConfig, run_dir: Path,
        stream=sys.stdout) -> tuple[list[Trajectory], dict]:
    """Evaluate config.policies on the scenes; write into run_dir:
    trajectories/*.json (one per run, as it finishes), results.json,
    results.md and coverage_<scene>.png. Returns the trajectories and paths."""
    run_dir = Path(run_dir)
    folder = run_dir / "trajectories"
    records = {scene.name: scene_record(scene) for scene in scenes}

    def keep(trajectory: Trajectory, scene, points) -> None:
        if config.write_trajectories:
            write_trajectory(folder, trajectory, scene, config, len(points),
                             scene_entry=records[scene.name])

    from evaluation.learned_weights import announcements

    for line in announcements(config):
        print(line, file=stream)
    trajectories = evaluate(scenes, config, on_trajectory=keep)
    paths = write_reports(run_dir, trajectories, config, records)
    print(paths["table"].read_text(), file=stream)
    print(f"results in {run_dir}", file=stream)
    return trajectories, paths


def run_task(scenes_config, config: EvaluationConfig, run_dir: Path,
             stream=sys.stdout) -> tuple[list[Trajectory], dict]:
    """Load the configured scenes (scenes.load_scenes), then ``run``."""
    from scenes.scene import load_scenes

    print(f"loading {len(scenes_config.scenes)} scene(s)", file=stream)
    scenes = load_scenes(scenes_config)
    return run(scenes, config, run_dir, stream)
