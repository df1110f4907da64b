"""The learned planners' map quality side by side, from an evaluation's trajectory files: per scene
the final F-score, precision and recall at the configured tau of two policies (default `macarons`,
the RGB planner, against `macarons_perfect_depth`, flown from the same starts), their ratio, and
where the first one's precision is lost (its sampled points' precision by their depth in their
frame, evaluation/map_tracker.py). Prints Markdown tables and the command.

    python benchmarks/map_quality_table.py runs/eval
    python benchmarks/map_quality_table.py runs/eval --policies macarons macarons_untrained
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from evaluation.trajectory_file import read_trajectory  # noqa: E402


def finals(folder: Path) -> dict:
    """(scene, policy) -> the final map measurements of its trajectory files, by start."""
    out = defaultdict(dict)
    for path in sorted((folder / "trajectories").glob("*.json")):
        record = read_trajectory(path)
        reconstruction = (record.get("diagnostics") or {}).get("reconstruction")
        if reconstruction is not None:
            out[(record["scene"]["name"], record["policy"])][record["start_number"]] = reconstruction["final"]
    return out


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def _cell(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="an evaluation folder (its trajectories/)")
    parser.add_argument("--policies", nargs=2, default=["macarons", "macarons_perfect_depth"],
                        help="the policy measured and the one it is measured against")
    args = parser.parse_args(argv)
    measured, reference = args.policies
    table = finals(args.folder)
    scenes = sorted({scene for scene, _ in table})
    any_final = next(iter(next(iter(table.values())).values()))
    tau = next(iter(any_final["fscore"]))
    print(f"| scene | starts | F {measured} | F {reference} | ratio | P {measured} | P {reference} | "
          f"R {measured} | R {reference} | F@2% {measured} | F@2% {reference} |")
    print("| --- " * 11 + "|")
    ratios, rows = [], defaultdict(list)
    for scene in scenes:
        a, b = table.get((scene, measured), {}), table.get((scene, reference), {})
        starts = sorted(set(a) & set(b))
        if not starts:
            continue
        values = {}
        for name, runs in (("a", a), ("b", b)):
            for key in ("fscore", "precision", "recall"):
                values[f"{key}_{name}"] = _mean(runs[s][key][tau] for s in starts)
            values[f"f2_{name}"] = _mean(runs[s]["fscore"]["2%"] for s in starts)
        ratio = values["fscore_a"] / values["fscore_b"] if values["fscore_b"] else None
        ratios.append(ratio)
        for key, value in values.items():
            rows[key].append(value)
        print(f"| {scene} | {len(starts)} | {_cell(values['fscore_a'])} | {_cell(values['fscore_b'])} | "
              f"{_cell(ratio)} | {_cell(values['precision_a'])} | {_cell(values['precision_b'])} | "
              f"{_cell(values['recall_a'])} | {_cell(values['recall_b'])} | {_cell(values['f2_a'])} | "
              f"{_cell(values['f2_b'])} |")
    means = {key: _mean(values) for key, values in rows.items()}
    f_ratio = means["fscore_a"] / means["fscore_b"] if means.get("fscore_b") else None
    print(f"| **mean** | | {_cell(means['fscore_a'])} | {_cell(means['fscore_b'])} | {_cell(f_ratio)} | "
          f"{_cell(means['precision_a'])} | {_cell(means['precision_b'])} | {_cell(means['recall_a'])} | "
          f"{_cell(means['recall_b'])} | {_cell(means['f2_a'])} | {_cell(means['f2_b'])} |")
    print(f"\nF, P, R at tau = {tau} of the box diagonal; ratio: F {measured} / F {reference}.\n")
    print(f"Precision of {measured} at {tau} by the point's depth in its frame (box diagonals; "
          f"share: of its sampled points), summed over every scene and start:\n")
    sampled, precise = defaultdict(int), defaultdict(float)
    for (_, policy), runs in table.items():
        if policy != measured:
            continue
        for final in runs.values():
            for entry in final.get("precision_by_depth", []):
                low, high = entry["depth"]
                sampled[(low, high)] += entry["sampled"]
                if entry["sampled"]:
                    precise[(low, high)] += entry["precision"] * entry["sampled"]
    total = sum(sampled.values())
    print("| depth | share of points | precision |")
    print("| --- | --- | --- |")
    for (low, high), count in sorted(sampled.items(), key=lambda item: item[0][0]):
        label = f"{low:g} - {high:g}" if high is not None else f">= {low:g}"
        print(f"| {label} | {count / total:.3f} | {_cell(precise[(low, high)] / count if count else None)} |")
    print(f"\ncommand: python benchmarks/map_quality_table.py {args.folder} --policies {measured} {reference}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
