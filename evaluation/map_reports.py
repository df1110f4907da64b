"""The learned planners' map quality in an evaluation's reports: results.json's `reconstruction`
and a table of results.md, per scene and policy (means over starts, then over scenes), from each
trajectory's final measurement (diagnostics.reconstruction.final, evaluation/learning_diagnostics.py).
Trajectory files written before the map was measured have none and are left out."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from evaluation.reconstruction_quality import reported_taus, tau_key

# The distances' keys (fractions of the box diagonal) beside the per-threshold scores.
DISTANCE_KEYS = ("accuracy", "completeness", "chamfer")


def final_quality(trajectory) -> dict | None:
    """The trajectory's final map measurement, None when it has none."""
    reconstruction = (trajectory.diagnostics or {}).get("reconstruction")
    return None if reconstruction is None else reconstruction.get("final")


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def mean_quality(finals: Sequence[dict], taus) -> dict:
    """The measurements averaged key by key (each over those that define it): precision, recall,
    fscore per threshold, the distances, the points of S_t; `trajectories`: how many."""
    out = {name: {tau_key(t): _mean(f[name].get(tau_key(t)) for f in finals) for t in taus}
           for name in ("precision", "recall", "fscore")}
    out.update({key: _mean(f.get(key) for f in finals) for key in DISTANCE_KEYS})
    out["points"] = _mean(f.get("points") for f in finals)
    out["trajectories"] = len(finals)
    return out


def reconstruction_summary(trajectories, policies: Sequence[str], tau: float) -> dict | None:
    """{"taus", "scenes": {scene: {policy: mean_quality over its starts}}, "average": {policy:
    the scenes' means averaged}}; None when no trajectory measured its map."""
    taus = reported_taus(tau)
    scenes: dict = {}
    for trajectory in trajectories:
        final = final_quality(trajectory)
        if final is not None:
            scenes.setdefault(trajectory.scene_name, {}).setdefault(trajectory.policy, []).append(final)
    if not scenes:
        return None
    per_scene = {scene: {policy: mean_quality(runs[policy], taus) for policy in policies if policy in runs}
                 for scene, runs in scenes.items()}
    average = {}
    for policy in policies:
        means = [entry[policy] for entry in per_scene.values() if policy in entry]
        if means:
            average[policy] = mean_quality(means, taus)
            average[policy]["trajectories"] = sum(m["trajectories"] for m in means)
            average[policy]["scenes"] = len(means)
    return {"taus": list(taus), "scenes": per_scene, "average": average}


def _cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def reconstruction_markdown(summary: dict | None, policies: Sequence[str]) -> str:
    """results.md's section: a row per scene and policy, and the average over scenes; '' when no
    map was measured."""
    if summary is None:
        return ""
    taus = summary["taus"]
    headline = tau_key(taus[0])
    header = (["scene", "policy"] + [f"F@{tau_key(t)}" for t in taus]
              + [f"P@{headline}", f"R@{headline}", "accuracy", "completeness", "points"])
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    rows = [(scene, policy, entry[policy]) for scene, entry in summary["scenes"].items()
            for policy in policies if policy in entry]
    rows += [("**average**", policy, summary["average"][policy]) for policy in policies
             if policy in summary["average"]]
    for scene, policy, entry in rows:
        cells = ([_cell(entry["fscore"][tau_key(t)]) for t in taus]
                 + [_cell(entry["precision"][headline]), _cell(entry["recall"][headline]),
                    _cell(entry["accuracy"]), _cell(entry["completeness"]),
                    "-" if entry["points"] is None else f"{entry['points']:.0f}"])
        lines.append(f"| {scene} | {policy} | " + " | ".join(cells) + " |")
    return ("\n# Reconstruction quality of the learned planners' maps (ground truth, never trained on)\n\n"
            "The final S_t of each trajectory against the true surface, means over starts, then scenes. "
            "F, P, R: F-score, precision (S_t points within the threshold of any face, the ground "
            "included), recall (the coverage's ground-truth points within the threshold of S_t); "
            "thresholds, accuracy (mean distance S_t -> surface) and completeness (ground truth -> S_t) "
            "are fractions of the box diagonal (docs/evaluation.md).\n\n" + "\n".join(lines) + "\n")
