"""Our own help and our own answer to a typo, before Hydra's."""

import subprocess
import sys
from pathlib import Path

from evaluation.config import POLICIES
from macarons_launch.command_line import command_line_error
from macarons_launch.help import project_help

ROOT = Path(__file__).resolve().parents[2]


def test_the_help_names_every_task_preset_scene_group_and_policy():
    text = project_help()
    for name in ("train", "replay", "evaluate", *POLICIES):
        assert name in text, name
    for group in ("preset", "scene"):
        for option in (ROOT / "conf" / group).glob("*.yaml"):
            assert f"\n  {option.stem} " in text, option
    assert sum(line.startswith("  python launch.py") for line in text.splitlines()) == 10


def test_launch_help_starts_with_ours_and_drops_hydras_config_dump():
    done = subprocess.run([sys.executable, "launch.py", "--help"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("MACARONS")
    assert "config groups" in done.stdout and "scene: files, monuments" in done.stdout
    assert "powered by Hydra" not in done.stdout and "n_points:" not in done.stdout


def test_a_key_typo_gets_the_known_keys_and_the_closest_not_a_plus():
    message = command_line_error(["workers=2", "replay.dpeth=1"])
    assert "did you mean replay.depth?" in message and "known: coverage, depth, occupancy" in message
    assert "+replay" not in message
    deep = command_line_error(["learner.lr.depht=1"])
    assert "did you mean learner.lr.depth?" in deep
    top = command_line_error(["lerner.batch.depth=1"])
    assert "did you mean learner?" in top


def test_a_group_option_typo_gets_the_closest_option():
    message = command_line_error(["scene=monumnts"])
    assert message.startswith("scene=monumnts: no such scene (did you mean scene=monuments?)")
    assert command_line_error(["scene=monuments"]) is None
