"""Outputs of an evaluation: trajectory files, results.json, a Markdown table, PNG curves.

The trajectory file format is documented in docs/evaluation.md; trajectory_record writes a file's
content and trajectory_from_record rebuilds the Trajectory from it (a resumed evaluation reports
the trajectories it reuses exactly as flown ones).
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from pathlib import Path
from typing import Sequence

import numpy as np

from evaluation.config import EvaluationConfig
from evaluation.coverage import CoverageLengths
from evaluation.learned_weights import weights_record
from evaluation.learning_diagnostics import DIAGNOSTIC_KEYS, LEARNING_KEYS
from evaluation.map_reports import reconstruction_markdown, reconstruction_summary
from evaluation.metrics import mean_std
from evaluation.runner import Trajectory
from evaluation.trajectory_file import TRAJECTORY_FORMAT, TrajectoryFileError
from macarons_config.safe_files import atomic_writer, make_folder, write_atomic

CAMERA_CONVENTION = (
    "world_T_cam 4x4 maps camera to world coordinates; OpenCV camera axes "
    "(x right, y down, z forward); pixel (row i, col j) centre at (j + 0.5, i + 0.5); "
    "square pixels; field of view on the short image side; depth is z-depth"
)


def _json_ready(value):
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if hasattr(value, "minimum") and hasattr(value, "maximum"):
        return {"minimum": _json_ready(value.minimum), "maximum": _json_ready(value.maximum)}
    return value


def _write_json(path: Path, payload) -> None:
    """Write through a temporary file so a crash never leaves half a file, and never through a
    symbolic link (macarons_config.safe_files: a link planted in the run folder is refused)."""
    with atomic_writer(path) as handle:
        json.dump(_json_ready(payload), handle, indent=1)


def _save_figure(figure, path: Path) -> None:
    """figure.savefig(path) through safe_files (matplotlib's own open follows links)."""
    path = Path(path)
    with atomic_writer(path, binary=True) as handle:
        figure.savefig(handle, format=path.suffix.lstrip(".") or "png")


def safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "scene"


def trajectory_filename(trajectory: Trajectory) -> str:
    return item_filename(trajectory.scene_name, trajectory.policy, trajectory.start_number)


def item_filename(scene_name: str, policy: str, start_number: int) -> str:
    """The trajectory file's name of (scene, policy, start)."""
    return f"{safe_name(scene_name)}__{policy}__start{start_number:02d}.json"


def trajectory_record(trajectory: Trajectory, scene, config: EvaluationConfig,
                      n_points: int, scene_entry: dict | None = None) -> dict:
    """The JSON content of one trajectory file (docs/evaluation.md)."""
    lengths = CoverageLengths.from_config(config.coverage, scene.box.diagonal)
    frames = []
    pose_number = 0
    for number, (world_T_cam, pose_frame, step) in enumerate(
            zip(trajectory.frame_world_T_cam, trajectory.frame_is_pose, trajectory.frame_step)):
        entry = {"frame": number, "step": int(step),
                 "kind": "pose" if pose_frame else "interpolated",
                 "world_T_cam": world_T_cam}
        if pose_frame:
            entry["pose_index"] = int(trajectory.pose_indices[pose_number])
            entry["coverage"] = float(trajectory.coverage[pose_number])
            pose_number += 1
        frames.append(entry)
    weights = weights_record(trajectory.policy, config)
    return {
        "format": TRAJECTORY_FORMAT,
        "scene": scene_entry if scene_entry is not None
        else {"name": scene.name, **scene.description()},
        "image": {"height": int(scene.height), "width": int(scene.width),
                  "fov_deg": float(scene.fov_deg), "K": scene.K},
        "camera_convention": CAMERA_CONVENTION,
        "policy": trajectory.policy,
        "start_number": trajectory.start_number,
        "start_pose": trajectory.start_pose,
        "seed": trajectory.seed,
        "coverage_protocol": {
            "variant": config.coverage.variant,
            "n_points": n_points,
            "box_diagonal": scene.box.diagonal,
            "sensor_range": lengths.sensor_range,
            "depth_tolerance": lengths.depth_tolerance,
            "pixel_slack": lengths.pixel_slack,
            "cover_distance": lengths.cover_distance,
            "ground_excluded": True,
            "counted_frames": "pose frames only",
        },
        "steps": len(trajectory.coverage) - 1,
        "frames_per_step": config.frames_per_step,
        "frames": frames,
        "pose_indices": trajectory.pose_indices,
        "coverage": trajectory.coverage,
        "auc": trajectory.auc,
        "seconds": trajectory.seconds,
        **({} if trajectory.diagnostics is None else {"diagnostics": trajectory.diagnostics}),
        **({} if trajectory.exports is None else {"exports": trajectory.exports}),
        **({} if weights is None else {"weights": weights}),
    }


def trajectory_from_record(record: dict, source: str = "trajectory record") -> Trajectory:
    """The Trajectory a trajectory file's content (read_trajectory) records, field for field as
    run_trajectory returned it: the frames' world_T_cam (float64), which are pose frames, their
    steps, the pose indices (int64), the coverage curve (float64), AUC, seconds, diagnostics.
    Raises TrajectoryFileError, its message starting with `source` (the file), when a key is
    missing or the frames disagree with the curve."""
    try:
        frames = record["frames"]
        trajectory = Trajectory(
            scene_name=str(record["scene"]["name"]), policy=str(record["policy"]),
            start_number=int(record["start_number"]), start_pose=int(record["start_pose"]),
            seed=int(record["seed"]),
            frame_world_T_cam=np.asarray([frame["world_T_cam"] for frame in frames], dtype=np.float64),
            frame_is_pose=np.asarray([frame["kind"] == "pose" for frame in frames], dtype=bool),
            frame_step=np.asarray([frame["step"] for frame in frames], dtype=np.int64),
            pose_indices=np.asarray(record["pose_indices"], dtype=np.int64),
            coverage=np.asarray(record["coverage"], dtype=np.float64),
            auc=float(record["auc"]), seconds=float(record["seconds"]),
            diagnostics=record.get("diagnostics"), exports=record.get("exports"))
    except (KeyError, TypeError, ValueError) as error:
        raise TrajectoryFileError(f"{source}: incomplete trajectory record ({type(error).__name__}: "
                                  f"{error})") from error
    poses = int(trajectory.frame_is_pose.sum())
    if trajectory.frame_world_T_cam.shape != (len(frames), 4, 4) or not (
            poses == len(trajectory.pose_indices) == len(trajectory.coverage)):
        raise TrajectoryFileError(f"{source}: {len(frames)} frames of which {poses} pose frames, but "
                                  f"{len(trajectory.pose_indices)} pose indices and {len(trajectory.coverage)} "
                                  f"coverage values")
    return trajectory


def write_trajectory(folder: Path, trajectory: Trajectory, scene, config: EvaluationConfig,
                     n_points: int, scene_entry: dict | None = None) -> Path:
    make_folder(folder)
    path = folder / trajectory_filename(trajectory)
    _write_json(path, trajectory_record(trajectory, scene, config, n_points, scene_entry))
    return path


def _key_means(entries: Sequence[dict]) -> dict:
    """DIAGNOSTIC_KEYS -> mean over the entries that measured it (None where none did)."""
    means = {}
    for key in DIAGNOSTIC_KEYS:
        values = [entry[key] for entry in entries if entry.get(key) is not None]
        means[key] = float(np.mean(values)) if values else None
    return means


def diagnostics_means(trajectories: Sequence[Trajectory]) -> dict | None:
    """The trajectories' learning diagnostics averaged (_key_means); None when none was
    diagnosed (the baselines)."""
    diagnosed = [t.diagnostics for t in trajectories if t.diagnostics is not None]
    return _key_means(diagnosed) if diagnosed else None


def summarise(trajectories: Sequence[Trajectory], policies: Sequence[str]) -> dict:
    """Per scene and policy: AUC mean, std, the per-start AUCs and the mean curve; the
    learned planners' learning diagnostics (means over starts, then over scenes)."""
    grouped = defaultdict(list)
    scene_order = []
    for trajectory in trajectories:
        if trajectory.scene_name not in scene_order:
            scene_order.append(trajectory.scene_name)
        grouped[(trajectory.scene_name, trajectory.policy)].append(trajectory)
    scenes = {}
    for scene_name in scene_order:
        per_policy = {}
        for policy in policies:
            runs = sorted(grouped.get((scene_name, policy), []), key=lambda t: t.start_number)
            if not runs:
                continue
            mean, std = mean_std([run.auc for run in runs])
            per_policy[policy] = {
                "auc_mean": mean, "auc_std": std,
                "auc_per_start": [run.auc for run in runs],
                "start_poses": [run.start_pose for run in runs],
                "final_coverage_mean": float(np.mean([run.coverage[-1] for run in runs])),
                "mean_curve": np.mean([run.coverage for run in runs], axis=0),
                "seconds_mean": float(np.mean([run.seconds for run in runs])),
            }
            diagnostics = diagnostics_means(runs)
            if diagnostics is not None:
                per_policy[policy]["diagnostics"] = diagnostics
        scenes[scene_name] = per_policy
    overall = {}
    for policy in policies:
        means = [scenes[s][policy]["auc_mean"] for s in scene_order if policy in scenes[s]]
        if means:
            overall[policy] = {"auc_mean_over_scenes": float(np.mean(means)),
                               "auc_std_over_scenes": float(np.std(means))}
        per_scene = [scenes[s][policy]["diagnostics"] for s in scene_order
                     if "diagnostics" in scenes[s].get(policy, {})]
        if per_scene:
            overall.setdefault(policy, {})["diagnostics"] = _key_means(per_scene)
    return {"scenes": scenes, "average": overall}


def markdown_table(summary: dict, policies: Sequence[str]) -> str:
    """AUC mean +- std per scene (rows) and policy (columns), like Table 1."""
    header = "| scene | " + " | ".join(policies) + " |"
    rule = "| --- | " + " | ".join("---" for _ in policies) + " |"
    lines = [header, rule]
    for scene_name, per_policy in summary["scenes"].items():
        cells = []
        for policy in policies:
            entry = per_policy.get(policy)
            cells.append("-" if entry is None else
                         f"{entry['auc_mean']:.3f} +- {entry['auc_std']:.3f}")
        lines.append(f"| {scene_name} | " + " | ".join(cells) + " |")
    cells = []
    for policy in policies:
        entry = summary["average"].get(policy)
        cells.append("-" if entry is None else f"**{entry['auc_mean_over_scenes']:.3f}**")
    lines.append("| **average** | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def unrecorded_weights_line(count: int) -> str:
    """What a resume says of the reused files of trained policies without a weights record."""
    return f"{count} trajectory files carry no weights record; reused as flown with the configured weights"


def learned_lines(learned: dict, gains: dict, unrecorded_weights: int = 0) -> str:
    """Markdown: the weights each learned policy flew with, and what learning adds (trained
    minus untrained control, AUC averaged over the scenes where both flew); on a resume, how
    many reused files of trained policies carry no weights record."""
    if not learned:
        return ""
    lines = ["", "Learned policies:", ""]
    for name, entry in learned.items():
        if entry["trained"]:
            said = "shipped weights" if entry["origin"] == "shipped" else "evaluation.weights"
            lines.append(f"- `{name}`: {said} `{entry['weights']}` ({entry['trained_by']})")
        else:
            lines.append(f"- `{name}`: untrained control, {entry['origin']}")
        if entry.get("note"):
            lines.append(f"  - warning: {entry['note']}")
    if unrecorded_weights:
        lines.append(f"- {unrecorded_weights_line(unrecorded_weights)}")
    for name, gain in gains.items():
        lines.append(f"- what learning adds to `{name}`: {gain['auc_gain_mean_over_scenes']:+.3f} AUC "
                     f"over `{gain['control']}` (mean over {len(gain['auc_gain_per_scene'])} scene(s))")
    return "\n".join(lines) + "\n"


def diagnostics_table(summary: dict, policies: Sequence[str]) -> str:
    """The learned planners' learning diagnostics averaged over scenes (rows: policies);
    empty when no policy was diagnosed. The map's keys have their own table (evaluation/map_reports.py)."""
    rows = [(policy, summary["average"][policy]["diagnostics"]) for policy in policies
            if "diagnostics" in summary["average"].get(policy, {})]
    if not rows:
        return ""
    lines = ["| policy | " + " | ".join(LEARNING_KEYS) + " |",
             "| --- | " + " | ".join("---" for _ in LEARNING_KEYS) + " |"]
    for policy, values in rows:
        lines.append(f"| {policy} | " + " | ".join("-" if values[key] is None else f"{values[key]:.3f}"
                                                  for key in LEARNING_KEYS) + " |")
    return "\n".join(lines) + "\n"


def plot_curves(path: Path, scene_name: str, trajectories: Sequence[Trajectory],
                policies: Sequence[str]) -> None:
    """Coverage against NBV step for one scene: each start thin, the mean bold."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6, 4), dpi=100)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for number, policy in enumerate(policies):
        runs = [t for t in trajectories if t.scene_name == scene_name and t.policy == policy]
        if not runs:
            continue
        colour = colours[number % len(colours)]
        for run in runs:
            axes.plot(run.coverage, color=colour, alpha=0.25, linewidth=0.8)
        mean_curve = np.mean([run.coverage for run in runs], axis=0)
        mean_auc = float(np.mean([run.auc for run in runs]))
        axes.plot(mean_curve, color=colour, linewidth=2.0,
                  label=f"{policy} (AUC {mean_auc:.3f})")
    axes.set_xlabel("NBV step")
    axes.set_ylabel("surface coverage")
    axes.set_ylim(0, 1)
    axes.set_title(scene_name)
    axes.grid(alpha=0.3)
    axes.legend(loc="lower right")
    figure.tight_layout()
    _save_figure(figure, path)
    plt.close(figure)


def summary_curves(trajectories: Sequence[Trajectory], policies: Sequence[str]) -> dict:
    """Per policy: the coverage curve averaged over scenes for each start number, then its
    mean and standard deviation over the start numbers: {"mean": (steps+1,), "std": (steps+1,),
    "starts": n, "scenes": m}. Start number k is the same pose for every policy of a scene, so
    the band is the spread over starts, as in the paper's coverage figure."""
    curves = {}
    for policy in policies:
        runs = [t for t in trajectories if t.policy == policy]
        if not runs:
            continue
        by_start: dict[int, list] = {}
        for run in runs:
            by_start.setdefault(run.start_number, []).append(np.asarray(run.coverage, dtype=np.float64))
        per_start = np.array([np.mean(by_start[k], axis=0) for k in sorted(by_start)])
        curves[policy] = {"mean": per_start.mean(axis=0), "std": per_start.std(axis=0),
                          "starts": len(by_start), "scenes": len({run.scene_name for run in runs})}
    return curves


def plot_summary(path: Path, trajectories: Sequence[Trajectory], policies: Sequence[str]) -> None:
    """Mean coverage against NBV step per policy over every scene, with a band of one standard
    deviation over starts (summary_curves)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = summary_curves(trajectories, policies)
    figure, axes = plt.subplots(figsize=(7, 4.5), dpi=100)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for number, policy in enumerate(policies):
        if policy not in curves:
            continue
        entry, colour = curves[policy], colours[number % len(colours)]
        steps = np.arange(len(entry["mean"]))
        axes.fill_between(steps, entry["mean"] - entry["std"], entry["mean"] + entry["std"],
                          color=colour, alpha=0.15, linewidth=0)
        axes.plot(steps, entry["mean"], color=colour, linewidth=2.0,
                  label=f"{policy} (AUC {float(entry['mean'].mean()):.3f})")
    scenes = max((entry["scenes"] for entry in curves.values()), default=0)
    starts = max((entry["starts"] for entry in curves.values()), default=0)
    axes.set_xlabel("NBV step")
    axes.set_ylabel("surface coverage")
    axes.set_ylim(0, 1)
    axes.set_title(f"mean over {scenes} scene(s); band: +- 1 std over {starts} start(s)")
    axes.grid(alpha=0.3)
    axes.legend(loc="lower right")
    figure.tight_layout()
    _save_figure(figure, path)
    plt.close(figure)


def results_line(trajectory: Trajectory) -> dict:
    """One trajectory's line of results.json; the learned planners' add their diagnostics."""
    line = {"scene": trajectory.scene_name, "policy": trajectory.policy,
            "start_number": trajectory.start_number, "start_pose": trajectory.start_pose,
            "auc": trajectory.auc, "final_coverage": float(trajectory.coverage[-1]),
            "seconds": trajectory.seconds}
    if trajectory.diagnostics is not None:
        # .get: files written before a diagnostic existed lack its key.
        line.update({key: trajectory.diagnostics.get(key) for key in DIAGNOSTIC_KEYS})
    line["file"] = f"trajectories/{trajectory_filename(trajectory)}"
    return line


def write_reports(run_dir: Path, trajectories: Sequence[Trajectory], config: EvaluationConfig,
                  scene_descriptions: dict, resumed: dict | None = None, scene_identities: dict | None = None) -> dict:
    """results.json, results.md, coverage_<scene>.png and coverage_summary.png (every scene)
    in run_dir; returns the paths. resumed: a resumed evaluation's evaluation.reuse.Reuse.summary()
    (results.json's `resumed`), None for an evaluation flown whole. scene_identities: scene name ->
    scenes.identity.SceneIdentity, for the seen / unseen split (evaluation/seen_split.py; None:
    every scene a trained policy may have seen is "unknown")."""
    make_folder(run_dir)
    from evaluation.learned_weights import learned_policies, learning_gains
    from evaluation.seen_split import split_means, split_table

    summary = summarise(trajectories, config.policies)
    learned = learned_policies(config)
    gains = learning_gains(summary, config.policies)
    split = split_means(summary, config.policies, config.weights_used, scene_identities or {})
    results = {"config": config.as_dict(), "scenes_described": scene_descriptions, **summary,
               "learned_policies": learned, "learning_adds": gains, "seen_unseen": split,
               "scene_identities": {name: identity.as_record() for name, identity in (scene_identities or {}).items()},
               **({} if resumed is None else {"resumed": resumed}),
               "trajectories": [results_line(t) for t in trajectories]}
    # The learned planners' maps against the true surface (evaluation/map_reports.py).
    results["reconstruction"] = reconstruction_summary(trajectories, config.policies, config.reconstruction_tau)
    unrecorded = len((resumed or {}).get("without_weights_record", ()))
    results_path = run_dir / "results.json"
    _write_json(results_path, results)
    table_path = run_dir / "results.md"
    table = ("# Surface coverage AUC (mean +- std over starts)\n\n"
             f"{config.n_starts} starts per scene, {config.steps} NBV steps, coverage variant "
             f"`{config.coverage.variant}`, {config.coverage.n_points} ground-truth points.\n\n"
             + markdown_table(summary, config.policies) + learned_lines(learned, gains, unrecorded))
    diagnostics = diagnostics_table(summary, config.policies)
    if diagnostics:
        table += ("\n# Learning diagnostics of the learned planners (ground truth, never trained on)\n\n"
                  f"Means over starts, then scenes; occupancy and gains every "
                  f"{config.diagnostics_every} steps and at the last (docs/evaluation.md).\n\n"
                  + diagnostics)
    table += reconstruction_markdown(results["reconstruction"], config.policies)
    seen = split_table(split, config.policies)
    if seen:
        follow = (f"the baselines follow the split of `{split['headline']}`" if split["headline"]
                  else "no trained policy is evaluated, so the baselines are not split")
        table += ("\n# Seen and unseen scenes (mean AUC over scenes, as in the paper's Table 1)\n\n"
                  "A learned policy has seen the scenes its weights file's training stages name, an untrained "
                  f"control none; {follow} (docs/evaluation.md).\n\n" + seen)
    write_atomic(table_path, table)
    curve_paths = []
    for scene_name in summary["scenes"]:
        path = run_dir / f"coverage_{safe_name(scene_name)}.png"
        plot_curves(path, scene_name, trajectories, config.policies)
        curve_paths.append(path)
    summary_path = run_dir / "coverage_summary.png"
    plot_summary(summary_path, trajectories, config.policies)
    return {"results": results_path, "table": table_path, "curves": curve_paths, "summary": summary_path}


def without_timings(value):
    """A results.json or trajectory-file document without its timings (every key naming
    seconds): what two evaluations of the same seeds share, whatever their number of workers."""
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if "seconds" not in k}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value
