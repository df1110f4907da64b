"""Sizes and write time of a learned trajectory's exports (evaluation/exports.py), measured anew from
an evaluation's files: each trajectory file with exports is read back with its PLY (the final S_t
and its colours), its scene rebuilt from the recorded settings, and the PLY, GLB and PNG written
again into a temporary folder with the current code. Prints a table, the trajectory's own seconds
beside the exports' (the share they add) and the command.

    python benchmarks/export_sizes.py runs/eval                 # every trajectory file with exports
    python benchmarks/export_sizes.py runs/eval/trajectories/<file>.json
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from evaluation.exports import write_exports  # noqa: E402
from evaluation.reports import trajectory_from_record  # noqa: E402
from evaluation.trajectory_file import read_trajectory  # noqa: E402


def rebuilt_scene(record: dict):
    """The Scene a trajectory file records (its scene and camera settings)."""
    from scenes.config import CameraConfig, SceneConfig
    from scenes.scene import build_scene, scene_mesh_for

    settings = dict(record["scene"]["config_settings"])
    for key in ("box", "elevations_deg"):
        if settings.get(key) is not None:
            settings[key] = tuple(settings[key])
    config = SceneConfig(**settings)
    return build_scene(scene_mesh_for(config), config, CameraConfig(**record["scene"]["camera_settings"]),
                       config.name)


def measure(path: Path, folder: Path) -> dict:
    record = read_trajectory(path)
    ply = trimesh.load(path.parent / record["exports"]["ply"])
    cloud = SimpleNamespace(world_points=lambda: np.asarray(ply.vertices, dtype=np.float64),
                            colours=np.asarray(ply.colors, dtype=np.uint8)[:, :3])
    trajectory = replace(trajectory_from_record(record, str(path)), surface_map=cloud)
    exports = write_exports(folder, path.stem, rebuilt_scene(record), trajectory)
    return {"file": path.name, "steps": record["steps"], "points": exports["points"],
            "glb_points": exports["glb_points"], **exports["bytes"], "export_s": exports["seconds"],
            "trajectory_s": float(record["seconds"])}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+", type=Path, help="trajectory files or evaluation folders")
    args = parser.parse_args(argv)
    files = []
    for path in args.paths:
        files += sorted((path / "trajectories").glob("*.json")) if path.is_dir() else [path]
    files = [f for f in files if "exports" in read_trajectory(f)]
    if not files:
        raise SystemExit("no trajectory file with exports among the paths")
    with tempfile.TemporaryDirectory() as folder:
        rows = [measure(f, Path(folder)) for f in files]
    print("| trajectory | steps | S_t points | GLB points | PLY MB | GLB MB | PNG MB | exports s | "
          "trajectory s | exports / trajectory |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for row in rows:
        print(f"| {row['file']} | {row['steps']} | {row['points']:,} | {row['glb_points']:,} | "
              f"{row['ply'] / 1e6:.2f} | {row['glb'] / 1e6:.2f} | {row['png'] / 1e6:.2f} | {row['export_s']:.2f} | "
              f"{row['trajectory_s']:.0f} | "
              f"{100 * row['export_s'] / row['trajectory_s']:.1f} % |")
    print(f"\ncommand: python benchmarks/export_sizes.py {' '.join(str(p) for p in args.paths)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
