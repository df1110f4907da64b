"""Seen and unseen scenes (evaluation/seen_split.py): an evaluation marks for each learned policy
exactly the scenes its weights file's record names as seen (file scenes by sha256, procedural
ones by family and seed, never by name), and its results give the mean AUC over seen, unseen and
all scenes as computed by hand from the per-scene AUCs."""

import hashlib
import io
import json

import numpy as np
import pytest

from evaluation.runner import Trajectory
from evaluation.seen_split import scene_marks
from evaluation.task import run_task
from evaluation.worker import ItemResult
from macarons_contracts.training_record import stages_of
from models.config import ModelsConfig
from scenes.config import ScenesConfig
from scenes.identity import SceneIdentity

from test_learned_weights import composed, launched_config
from weights_for_tests import preset, stage_record, write_weights_file

CUBE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"


def fly_made_up(aucs):
    """A `fly` for run_task that flies nothing: each item's coverage curve is constant at a value
    drawn per (scene, policy, start), recorded in `aucs` (its AUC)."""

    def fly(scenes_config, config, folder, items, progress):
        rng = np.random.default_rng(4)
        results = []
        for item in items:
            name = scenes_config.scenes[item.scene_number].name
            value = float(rng.uniform(0.1, 0.9))
            aucs[(name, item.policy, item.start_number)] = value
            n = config.steps + 1
            trajectory = Trajectory(scene_name=name, policy=item.policy, start_number=item.start_number,
                                    start_pose=item.start_number, seed=0,
                                    frame_world_T_cam=np.tile(np.eye(4), (n, 1, 1)),
                                    frame_is_pose=np.ones(n, bool), frame_step=np.arange(n),
                                    pose_indices=np.arange(n), coverage=np.full(n, value), auc=value, seconds=0.0)
            results.append(ItemResult(item, trajectory, {"name": name}))
        return results

    return fly


def test_an_evaluation_marks_exactly_the_recorded_scenes_seen_and_averages_by_split(tmp_path):
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    (meshes / "a.obj").write_text(CUBE)
    (meshes / "copy_of_a.obj").write_text(CUBE)                     # the same bytes, another name
    (meshes / "b.obj").write_text(CUBE.replace("v 1 0 0", "v 2 0 0"))
    sha_a, sha_x = hashlib.sha256(CUBE.encode()).hexdigest(), hashlib.sha256(b"x").hexdigest()
    record = [
        stage_record("rgb", [{"source": "procedural", "name": "castle_zero", "family": "castle", "seed": 0},
                      {"source": "file", "name": "a", "file": "a.obj", "sha256": sha_a}], ["depth"]),
        # b.obj by name, but other bytes than the evaluated b.obj; a temple of another seed.
        stage_record("rgb", [{"source": "file", "name": "b", "file": "b.obj", "sha256": sha_x},
                      {"source": "procedural", "name": "temple_1", "family": "temple", "seed": 3}]),
    ]
    weights = tmp_path / "w.pt"
    write_weights_file(weights, ModelsConfig.from_dict(preset("tiny")["models"]), stages=record)
    policies = ["random", "macarons", "macarons_untrained"]
    config = launched_config(composed(f"policy=[{','.join(policies)}]", f"evaluation.weights={weights}",
                                      "evaluation.steps=2", "evaluation.n_starts=2", "evaluation.progress=false"))
    files = [str(meshes / "a.obj"), {"path": str(meshes / "copy_of_a.obj"), "name": "c"}, str(meshes / "b.obj")]
    scenes = ScenesConfig.from_dict({"procedural": [{"family": "castle", "seed": 0}, {"family": "temple", "seed": 1}],
                                     "files": files}, preset("tiny")["camera"])
    aucs = {}
    _, paths = run_task(scenes, config, tmp_path / "run", stream=io.StringIO(), fly=fly_made_up(aucs))
    results = json.loads(paths["results"].read_text())
    split = results["seen_unseen"]
    assert split["headline"] == "macarons"
    expected = {"castle_0": "seen", "temple_1": "unseen", "a": "seen", "c": "seen", "b": "unseen"}
    entries = split["policies"]
    assert entries["macarons"]["marks"] == expected and entries["macarons"]["split_of"] == "macarons"
    assert entries["random"]["marks"] == expected and entries["random"]["split_of"] == "macarons"
    assert entries["macarons_untrained"]["marks"] == {name: "unseen" for name in expected}
    assert entries["macarons_untrained"]["split_of"] == "macarons_untrained"
    assert results["scene_identities"]["c"] == {"source": "file", "name": "c", "file": "copy_of_a.obj",
                                                "sha256": sha_a}
    for policy in policies:
        per_scene = {name: np.mean([aucs[(name, policy, start)] for start in range(2)]) for name in expected}
        marks = entries[policy]["marks"]
        for group in ("seen", "unseen"):
            names = [name for name in expected if marks[name] == group]
            want = float(np.mean([per_scene[name] for name in names])) if names else None
            assert entries[policy][group]["scenes"] == names
            assert entries[policy][group]["auc_mean"] == pytest.approx(want)
        assert entries[policy]["all"]["auc_mean"] == pytest.approx(np.mean(list(per_scene.values())))
        assert entries[policy]["all"]["auc_mean"] == pytest.approx(results["average"][policy]["auc_mean_over_scenes"])
    table = paths["table"].read_text()
    seen = np.mean([np.mean([aucs[(n, "random", s)] for s in range(2)]) for n in ("castle_0", "a", "c")])
    assert f"| random | macarons | {seen:.3f} (3) |" in table
    assert "| macarons_untrained | macarons_untrained | - | " in table
    assert "| b | unseen |" in table and "| c | seen |" in table


def test_a_file_without_the_record_leaves_what_it_may_have_seen_unknown():
    castle = SceneIdentity(source="procedural", name="castle_0", family="castle", seed=0)
    temple = SceneIdentity(source="procedural", name="temple_0", family="temple", seed=0)
    identities = {"castle_0": castle, "temple_0": temple}
    assert scene_marks(stages_of({"track": "rgb"}, "old.pt"), identities, list(identities)) == {
        "castle_0": "unknown", "temple_0": "unknown"}
    assert scene_marks((), identities, list(identities)) == {"castle_0": "unseen", "temple_0": "unseen"}
    recorded = stages_of({"stages": [stage_record("rgb", [castle.as_record()])]}, "w.pt")
    assert scene_marks(recorded, identities, list(identities)) == {"castle_0": "seen", "temple_0": "unseen"}
    # A recorded stage after an unrecorded one: what it names is seen, the rest unknown.
    mixed = stages_of({"track": "rgb"}, "old.pt") + recorded
    assert scene_marks(mixed, identities, list(identities)) == {"castle_0": "seen", "temple_0": "unknown"}
