"""The one-command training recipe (macarons_launch/recipe.py): its commands are the ones
docs/system.md documents, and a stopped recipe continues where it stopped."""

import json
import re
import shlex
import sys
from pathlib import Path

from macarons_launch.recipe import Stage, recipe_stages, run_recipe

ROOT = Path(__file__).resolve().parents[2]


def _documented_commands(heading: str = "### How the shipped weights were trained") -> list[list[str]]:
    text = (ROOT / "docs" / "system.md").read_text()
    section = text.split(heading, 1)[1].split("\n## ", 1)[0]
    commands = []
    for block in re.findall(r"```\n(.*?)```", section, flags=re.S):
        for command in block.replace("\\\n", " ").splitlines():
            if command.strip().startswith("python"):
                commands.append(shlex.split(command))
    return commands


def test_the_recipe_runs_the_documented_commands():
    stages = recipe_stages(Path("runs"), Path("weights/macarons-cpu.pt"))
    assert [shlex.split(stage.command()) for stage in stages] == _documented_commands()
    seeded = recipe_stages(Path("runs"), Path("weights/macarons-cpu.pt"), seed=3, depth_seed=4)
    assert [s.arguments.count("seed=3") for s in seeded] == [0, 0, 0, 1, 0]
    assert [s.arguments.count("seed=4") for s in seeded] == [1, 1, 0, 0, 0]


def test_the_seen_rgb_recipe_runs_the_documented_commands_all_on_the_rgb_track():
    stages = recipe_stages(Path("runs/seen-rgb"), Path("weights/macarons-cpu.pt"), protocol="seen-rgb")
    commands = [shlex.split(stage.command()) for stage in stages]
    assert commands == _documented_commands("## The paper's protocol")
    launches = [c for c in commands if c[1] == "launch.py"]
    assert not any(a.startswith("track=perfect") for c in launches for a in c)
    assert "scene=monuments_seen" in launches[0] and "scene=procedural_and_monuments_seen" in launches[2]
    twin = recipe_stages(Path("runs/x"), Path("w.pt"), protocol="seen-perfect-depth")
    assert "track=perfect_depth" in twin[3].arguments and "scene=procedural_and_monuments_seen" in twin[3].arguments


def _stage(tmp_path, name, code, output, run_dir=None):
    return Stage(name, ("-c", code), output, run_dir)


def test_a_recipe_skips_finished_stages_and_stops_at_a_failed_or_half_done_one(tmp_path):
    first, second = tmp_path / "a.txt", tmp_path / "run" / "summary.json"
    write_first = f"open({str(first)!r}, 'w').write('1')"
    stages = [_stage(tmp_path, "one", write_first, first),
              _stage(tmp_path, "two", "import sys; sys.exit(5)", second, tmp_path / "run")]
    record = tmp_path / "recipe.json"
    assert run_recipe(stages, record, python=sys.executable, stream=open("/dev/null", "w")) == 5
    assert first.read_text() == "1"
    ran = json.loads(record.read_text())["stages"]
    assert [entry["skipped"] for entry in ran] == [False, False] and ran[1]["minutes"] is not None
    # Stage one is done (skipped: its file is not written again); stage two's folder holds a
    # run stopped before its budget: the recipe refuses to launch it over that run.
    first.write_text("kept")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.yaml").write_text("task_name: train\n")
    second.write_text(json.dumps({"reason": "terminated"}))
    assert run_recipe(stages, record, python=sys.executable, stream=open("/dev/null", "w")) == 2
    assert first.read_text() == "kept"
    # Finished: everything skipped, exit 0.
    second.write_text(json.dumps({"reason": "budget reached"}))
    assert run_recipe(stages, record, python=sys.executable, stream=open("/dev/null", "w")) == 0
    assert [entry["skipped"] for entry in json.loads(record.read_text())["stages"]] == [True, True]
