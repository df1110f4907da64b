"""`python launch.py resume=<evaluation folder>` continues an evaluation: the trajectory files that
match are reused (rebuilt, not flown, not rewritten), only the missing items fly; a file that
does not match, a change of another key, or weights that changed are refused naming what differs,
with the folder left as it was. In process (macarons_launch.tasks.dispatch as launch.py runs it),
tiny preset, one procedural scene, 3 NBV steps."""

import hashlib
import json
import shutil

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from evaluation.config import EvaluationConfig
from evaluation.reports import _json_ready, trajectory_from_record, trajectory_filename
from evaluation.trajectory_file import TrajectoryFileError, read_trajectory
from evaluation.worker import EvaluationWorker, evaluation_items
from macarons_launch.command_line import expand_aliases
from macarons_launch.tasks import EXIT_BAD_CONFIG, dispatch
from models.config import ModelsConfig
from scenes.config import ScenesConfig
from workers.planner import PlannerSettings

from weights_for_tests import ROOT, preset, write_weights_file

SCENE = "scene.procedural=[{family:castle,seed:0}]"
FIRST = ("preset=tiny", "task=evaluate", SCENE, "policy=[random,volumetric]", "evaluation.n_starts=1",
         "evaluation.steps=3", "workers=1")


def composed(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        return compose("config", overrides=list(overrides))


def launch(*overrides):
    """dispatch as `python launch.py <overrides>` runs it (its shorthands expanded, the
    overrides as the command line's)."""
    line = expand_aliases(list(overrides))
    return dispatch(composed(*line), overrides=line)


def snapshot(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def results(folder):
    return json.loads((folder / "results.json").read_text())


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    """An evaluation of random and volumetric from one start (never changed: tests copy it)."""
    folder = tmp_path_factory.mktemp("resume") / "first"
    assert launch(*FIRST, f"run_dir={folder}") == 0
    return folder


@pytest.fixture
def copy(first, tmp_path):
    folder = tmp_path / "evaluation"
    shutil.copytree(first, folder)
    return folder


def test_a_resume_with_more_starts_flies_only_the_new_starts(first, copy, capfd):
    capfd.readouterr()
    before = snapshot(copy / "trajectories")
    assert launch(f"resume={copy}", "evaluation.n_starts=2") == 0
    out = capfd.readouterr().out
    assert "resume: 2 trajectories reused from their files, 2 to fly (of 4)" in out
    assert out.count("] trajectory ") == 2                 # only start 1 flew
    after = snapshot(copy / "trajectories")
    assert {name: after[name] for name in before} == before    # start 0: not rewritten
    assert sorted(set(after) - set(before)) == ["castle_0__random__start01.json", "castle_0__volumetric__start01.json"]
    assert OmegaConf.load(copy / "config.yaml").evaluation.n_starts == 2
    one, two = results(first), results(copy)
    assert two["resumed"] == {"reused": 2, "flown": 2, "without_weights_record": []}
    for policy in ("random", "volumetric"):
        was, now = one["scenes"]["castle_0"][policy], two["scenes"]["castle_0"][policy]
        assert len(now["auc_per_start"]) == 2 and now["auc_per_start"][0] == was["auc_per_start"][0]
        assert now["start_poses"][0] == was["start_poses"][0] and now["start_poses"][1] != now["start_poses"][0]
        start1 = read_trajectory(copy / "trajectories" / f"castle_0__{policy}__start01.json")["coverage"]
        # the mean curve of starts 0 and 1 holds the first run's curve of start 0
        assert np.allclose(2 * np.asarray(now["mean_curve"]) - start1, was["mean_curve"], rtol=0, atol=1e-12)
        assert now["auc_mean"] == pytest.approx((was["auc_per_start"][0] + now["auc_per_start"][1]) / 2)
    lines = [line for line in two["trajectories"] if line["start_number"] == 0]
    assert lines == one["trajectories"]                    # seconds included: rebuilt from the file
    assert [line["start_number"] for line in two["trajectories"]] == [0, 0, 1, 1]


def test_a_trajectory_rebuilt_from_its_file_equals_the_flown_one(tmp_path):
    plain = OmegaConf.to_container(composed("preset=tiny", "task=evaluate", SCENE, "evaluation.n_starts=1",
                                            "evaluation.steps=2", "evaluation.diagnostics_every=1",
                                            "policy=[volumetric,macarons_perfect_depth_untrained]"), resolve=True)
    config = EvaluationConfig.from_cfg(plain, planners=PlannerSettings.from_cfg)
    worker = EvaluationWorker(ScenesConfig.from_cfg(plain), config, tmp_path)
    for item in evaluation_items(1, config):
        flown = worker.run(item).trajectory
        record = read_trajectory(tmp_path / trajectory_filename(flown))
        rebuilt = trajectory_from_record(record)
        for field in flown.__dataclass_fields__:
            was, now = getattr(flown, field), getattr(rebuilt, field)
            if isinstance(was, np.ndarray):
                assert now.dtype == was.dtype and np.array_equal(now, was), field
            elif field == "diagnostics":
                assert now == _json_ready(was), field
            else:
                assert type(now) is type(was) and now == was, field
        if item.policy == "volumetric":
            assert "weights" not in record and rebuilt.diagnostics is None
        else:
            assert rebuilt.diagnostics["gain_spearman"] == flown.diagnostics["gain_spearman"]
            assert record["weights"] == {"path": None, "sha256": None, "untrained": True, "seed": 0}
    del record["frames"][1]["world_T_cam"]
    with pytest.raises(TrajectoryFileError, match="t.json: incomplete trajectory record"):
        trajectory_from_record(record, "t.json")


def _edit_seed(record):
    record["seed"] += 1


def _edit_points(record):
    record["coverage_protocol"]["n_points"] -= 1


@pytest.mark.parametrize("edit, said", [
    (_edit_seed, "seed is"),
    (_edit_points, "coverage_protocol.n_points is"),
    (None, "not a readable trajectory file"),
])
def test_a_file_that_does_not_match_is_refused_naming_it_and_the_field(copy, capfd, edit, said):
    path = copy / "trajectories" / "castle_0__volumetric__start00.json"
    if edit is None:
        path.write_text(path.read_text()[:100])
    else:
        record = json.loads(path.read_text())
        edit(record)
        path.write_text(json.dumps(record))
    before = snapshot(copy)
    assert launch(f"resume={copy}", "evaluation.n_starts=2") == EXIT_BAD_CONFIG
    err = capfd.readouterr().err
    assert "config key 'resume'" in err and str(path) in err and said in err, err
    assert snapshot(copy) == before


def test_a_resume_that_changes_another_key_is_refused_naming_it(copy, capfd):
    assert "task=evaluate" in expand_aliases([f"resume={copy}", "policy=[random]"])
    before = snapshot(copy)
    assert launch(f"resume={copy}", "evaluation.steps=2", "evaluation.n_starts=2") == EXIT_BAD_CONFIG
    err = capfd.readouterr().err
    assert "changes 1 key(s): evaluation.steps (run 3, this command 2)" in err, err
    assert "evaluation.n_starts, policy, workers, evaluation.progress" in err
    assert launch(f"resume={copy}", "seed=1") == EXIT_BAD_CONFIG
    assert "seed (run 0, this command 1)" in capfd.readouterr().err
    assert snapshot(copy) == before
    # Without the evaluation's overrides.yaml (made before it was written), the task=evaluate
    # that expand_aliases adds is no change: `resume=<folder>` alone reuses every file.
    (copy / "overrides.yaml").unlink()
    assert launch(f"resume={copy}") == 0
    assert "resume: 2 trajectories reused from their files, 0 to fly (of 2)" in capfd.readouterr().out


def test_a_trained_policys_file_records_its_weights_and_is_refused_when_they_changed(tmp_path, capfd):
    weights = tmp_path / "macarons-tiny.pt"
    write_weights_file(weights, ModelsConfig.from_dict(preset("tiny")["models"]), seed=5)
    flown_with = weights.read_bytes()
    folder = tmp_path / "learned"
    assert launch("preset=tiny", "task=evaluate", SCENE, "policy=[macarons_perfect_depth]", "evaluation.n_starts=1",
                  "evaluation.steps=2", "evaluation.diagnostics_every=0", f"evaluation.weights={weights}",
                  "workers=1", f"run_dir={folder}") == 0
    path = folder / "trajectories" / "castle_0__macarons_perfect_depth__start00.json"
    sha = hashlib.sha256(flown_with).hexdigest()
    assert read_trajectory(path)["weights"] == {"path": str(weights.resolve()), "sha256": sha}
    assert results(folder)["config"]["weights_used"]["sha256"] == sha

    write_weights_file(weights, ModelsConfig.from_dict(preset("tiny")["models"]), seed=6)
    changed = hashlib.sha256(weights.read_bytes()).hexdigest()
    assert changed != sha
    before = snapshot(folder)
    capfd.readouterr()
    assert launch(f"resume={folder}") == EXIT_BAD_CONFIG
    err = capfd.readouterr().err
    assert str(path) in err and sha in err and changed in err and "the weights changed" in err, err
    assert snapshot(folder) == before

    # A file written before the weights record existed: reused as flown, said once and in results.md.
    weights.write_bytes(flown_with)
    record = json.loads(path.read_text())
    del record["weights"]
    path.write_text(json.dumps(record))
    unrecorded = path.read_bytes()
    assert launch(f"resume={folder}") == 0
    out = capfd.readouterr().out
    assert "resume: 1 trajectories reused from their files, 0 to fly (of 1)" in out
    assert out.count("carry no weights record") == 2, out  # the warning, and results.md printed
    assert out.count("warning: 1 trajectory files carry no weights record") == 1
    assert ("- 1 trajectory files carry no weights record; reused as flown with the configured weights"
            in (folder / "results.md").read_text())
    assert results(folder)["resumed"]["without_weights_record"] == [path.name]
    assert path.read_bytes() == unrecorded


def test_a_new_evaluation_into_an_evaluations_folder_is_refused_and_writes_nothing(copy, capfd):
    before = snapshot(copy)
    assert launch(*FIRST, "evaluation.n_starts=2", f"run_dir={copy}") == EXIT_BAD_CONFIG
    assert f"resume={copy}" in capfd.readouterr().err
    assert snapshot(copy) == before
