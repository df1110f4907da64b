"""Which trajectories a resumed evaluation reuses from its trajectory files, and which it flies.

`python launch.py resume=<evaluation folder>` (docs/evaluation.md) continues an evaluation: an
item (scene, start, policy) whose trajectory file exists is not flown again if the file is this
evaluation's own for that item: its policy, start number, start pose, seed, steps, frames per
step, scene name and coverage protocol (variant, number of ground-truth points, box diagonal and
the absolute lengths) are those this evaluation would fly and write (floats to FLOAT_TOLERANCE,
relative), and, for a trained learned policy, its weights record names the sha256 of the weights
file the evaluation flies with now. Its Trajectory is rebuilt from the file
(evaluation.reports.trajectory_from_record) and reported as a flown one. A file that exists but
cannot be read or does not match stops the resume before anything is written, with a ConfigError
naming the file and the field: nothing in the folder is overwritten or deleted. A trained
policy's file written before the weights record existed is reused as flown with the configured
weights, and said (Reuse.unrecorded_weights).

The scenes of the items that have a file are built here (their start poses, box and ground-truth
points decide what a file must say) by an EvaluationWorker, which can then fly the missing items
in this process without building them again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

from macarons_config.errors import ConfigError
from evaluation.config import EvaluationConfig
from evaluation.coverage import CoverageLengths
from evaluation.learned_weights import TRAINED_POLICIES, UNTRAINED_POLICIES, weights_record
from evaluation.reports import item_filename, trajectory_from_record, unrecorded_weights_line
from evaluation.runner import start_poses, trajectory_seed
from evaluation.trajectory_file import TrajectoryFileError, read_trajectory
from evaluation.worker import EvaluationItem, EvaluationWorker, ItemResult

# Recorded lengths (box diagonal, sensor range, ...) agree with this evaluation's when equal to
# this relative tolerance: the same computation, read back from JSON, on any machine.
FLOAT_TOLERANCE = 1e-9
PROTOCOL_KEYS = ("variant", "n_points", "box_diagonal", "sensor_range", "depth_tolerance", "pixel_slack",
                 "cover_distance")


@dataclass(frozen=True)
class Reuse:
    """A resumed evaluation's items split: `results`, the ItemResults rebuilt from their files
    (in the serial order); `to_fly`, the items without a file; `unrecorded_weights`, the names
    of the reused files of trained learned policies that carry no weights record; `worker`, the
    EvaluationWorker that built the checked scenes (None once given up)."""

    results: tuple[ItemResult, ...]
    to_fly: tuple[EvaluationItem, ...]
    unrecorded_weights: tuple[str, ...] = ()
    worker: EvaluationWorker | None = None

    def without_worker(self) -> "Reuse":
        """The same split without the worker's scenes (the items fly elsewhere: Ray actors)."""
        return replace(self, worker=None)

    def line(self) -> str:
        return (f"resume: {len(self.results)} trajectories reused from their files, {len(self.to_fly)} to fly "
                f"(of {len(self.results) + len(self.to_fly)})")

    def warning(self, config: EvaluationConfig) -> str | None:
        """The console's one warning about reused files without a weights record, or None."""
        if not self.unrecorded_weights:
            return None
        used = config.weights_used.path if config.weights_used is not None else config.weights
        return (f"warning: {unrecorded_weights_line(len(self.unrecorded_weights))} ({used}): "
                f"{', '.join(self.unrecorded_weights)}")

    def summary(self) -> dict:
        """results.json's `resumed` entry."""
        return {"reused": len(self.results), "flown": len(self.to_fly),
                "without_weights_record": list(self.unrecorded_weights)}


def plan_reuse(scenes_config, config: EvaluationConfig, folder: str | Path,
               items: Sequence[EvaluationItem]) -> Reuse:
    """Split `items` (evaluation.worker.evaluation_items) into those whose file in `folder`
    (the evaluation's trajectories/) is reused and those to fly; ConfigError (key `resume`)
    naming the file and the field for a file that exists and cannot be read or does not match."""
    folder = Path(folder)
    worker = EvaluationWorker(scenes_config, config, folder)
    results, to_fly, unrecorded = [], [], []
    for item in items:
        path = folder / item_filename(scenes_config.scenes[item.scene_number].name, item.policy, item.start_number)
        if not path.is_file():
            to_fly.append(item)
            continue
        try:
            record = read_trajectory(path)
            expected = expected_record(worker, config, item)
            _check(record, expected)
            if _check_weights(record, expected.get("weights"), item.policy):
                unrecorded.append(path.name)
            trajectory = trajectory_from_record(record, str(path))
        except TrajectoryFileError as error:
            raise ConfigError("resume", f"{error}; nothing was written: move the file away to fly this "
                                        f"trajectory again") from error
        except _Mismatch as mismatch:
            raise ConfigError("resume", f"{path}: {mismatch}; this evaluation would fly another trajectory, so "
                                        f"nothing was written: move the file away to fly it again, or resume with "
                                        f"the settings it was flown with") from None
        results.append(ItemResult(item, trajectory, worker.scene(item.scene_number)[2]))
    return Reuse(tuple(results), tuple(to_fly), tuple(unrecorded), worker)


def expected_record(worker: EvaluationWorker, config: EvaluationConfig, item: EvaluationItem) -> dict:
    """What this evaluation would write for `item` in the fields a reused file must match
    (as evaluation.worker.EvaluationWorker.run and evaluation.reports.trajectory_record do)."""
    scene, points, _ = worker.scene(item.scene_number)
    lengths = CoverageLengths.from_config(config.coverage, scene.box.diagonal)
    expected = {
        "policy": item.policy,
        "start_number": item.start_number,
        "start_pose": int(start_poses(scene, config.n_starts)[item.start_number]),
        "seed": trajectory_seed(config.seed, item.scene_number, item.start_number),
        "steps": config.steps,
        "frames_per_step": config.frames_per_step,
        "scene.name": scene.name,
        "coverage_protocol": {
            "variant": config.coverage.variant, "n_points": len(points), "box_diagonal": scene.box.diagonal,
            "sensor_range": lengths.sensor_range, "depth_tolerance": lengths.depth_tolerance,
            "pixel_slack": lengths.pixel_slack, "cover_distance": lengths.cover_distance},
    }
    weights = weights_record(item.policy, config)
    if weights is not None:
        expected["weights"] = weights
    return expected


class _Mismatch(Exception):
    """A field of a trajectory file differs from this evaluation's (the message names it)."""


def _check(record: dict, expected: dict) -> None:
    for key, value in expected.items():
        if key == "weights":
            continue
        if key == "coverage_protocol":
            protocol = record.get(key)
            for name in PROTOCOL_KEYS:
                found = protocol.get(name, _MISSING) if isinstance(protocol, dict) else _MISSING
                _same(f"coverage_protocol.{name}", found, value[name])
        elif key == "scene.name":
            scene = record.get("scene")
            _same(key, scene.get("name", _MISSING) if isinstance(scene, dict) else _MISSING, value)
        else:
            _same(key, record.get(key, _MISSING), value)
    coverage = record.get("coverage")
    if not isinstance(coverage, list) or len(coverage) != expected["steps"] + 1:
        found = len(coverage) if isinstance(coverage, list) else coverage
        raise _Mismatch(f"coverage holds {found!r} values, not steps + 1 = {expected['steps'] + 1}")


def _check_weights(record: dict, expected: dict | None, policy: str) -> bool:
    """Whether the file is a trained policy's without a weights record (reused, said); a record
    that differs from what the policy flies with now is a _Mismatch."""
    if expected is None:
        return False
    found = record.get("weights")
    if found is None:
        return policy in TRAINED_POLICIES
    if not isinstance(found, dict):
        raise _Mismatch(f"weights is {found!r}, not a record")
    if policy in UNTRAINED_POLICIES:
        _same("weights.untrained", found.get("untrained", _MISSING), True)
        _same("weights.seed", found.get("seed", _MISSING), expected["seed"])
        return False
    if found.get("sha256") != expected["sha256"]:
        raise _Mismatch(f"weights.sha256 is {found.get('sha256')!r} (the weights file it flew with, "
                        f"{found.get('path')}), the weights file this evaluation flies with, {expected['path']}, has "
                        f"sha256 {expected['sha256']!r}: the weights changed")
    return False


class _Missing:
    def __repr__(self) -> str:
        return "(absent)"


_MISSING = _Missing()


def _same(field: str, found: Any, expected: Any) -> None:
    if isinstance(expected, float) and isinstance(found, (int, float)) and not isinstance(found, bool):
        if math.isclose(float(found), expected, rel_tol=FLOAT_TOLERANCE, abs_tol=0.0):
            return
    elif type(found) is type(expected) and found == expected:
        return
    elif isinstance(expected, int) and isinstance(found, int) and not isinstance(found, bool) and found == expected:
        return
    raise _Mismatch(f"{field} is {found!r} in the file, this evaluation's is {expected!r}")
