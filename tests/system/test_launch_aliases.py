"""Command-line shorthands of launch.py: `memory=<path>` names the memory to use."""

import subprocess
import sys
from pathlib import Path

import pytest

from macarons_launch.command_line import expand_aliases

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("argv, expected", [
    (["task=replay", "memory=/data/m.zarr"], ["task=replay", "memory.url=/data/m.zarr"]),
    (["+memory=runs/a/memory.zarr"], ["memory.url=runs/a/memory.zarr"]),
    (["memory.url=/x"], ["memory.url=/x"]),                          # already explicit
    (["memory={url: /x, slots_per_explorer: 3}"], ["memory={url: /x, slots_per_explorer: 3}"]),
    (["memory_tag=3", "~memory"], ["memory_tag=3", "~memory"]),       # other keys, deletions untouched
    (["-m", "memory=/a,/b"], ["-m", "memory.url=/a,/b"]),
])
def test_memory_shorthand_becomes_memory_url(argv, expected):
    assert expand_aliases(argv) == expected


def test_replay_of_a_missing_memory_names_the_path_and_exits_non_zero(tmp_path):
    missing = tmp_path / "nowhere" / "memory.zarr"
    run = subprocess.run([sys.executable, "launch.py", "preset=tiny", "task=replay", f"memory={missing}",
                          f"run_dir={tmp_path / 'run'}"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stderr
    assert "memory.url" in run.stderr and str(missing) in run.stderr
    assert not missing.exists()
