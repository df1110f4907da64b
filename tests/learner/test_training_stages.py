"""The record of where a weights file's networks learned (learner/training_stages.py, written by
learner.export_weights): the scenes the run's explorers flew, each file scene by its base name and
the sha256 of its bytes, each procedural one by family and seed; a fine-tune keeps the stages of
the file it started from and appends its own; a replay's scenes are those of the run that wrote
its memory; a file without the record reads as one unrecorded stage."""

import hashlib
import shutil

import pytest
import torch
from omegaconf import OmegaConf

from learner.export_weights import ExportError, export
from learner.training_stages import memory_scene_names
from macarons_contracts.training_record import stages_of
from models.weights_file import read_weights

from test_export_weights import make_run

CUBE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"


def scenes_section(plain, procedural, files=()):
    plain["scene"] = dict(plain["scene"], procedural=list(procedural), files=[str(f) for f in files])
    return plain


def flew(run_folder, *scenes):
    """metrics/trajectories.csv as the recorder writes it, one finished trajectory per scene."""
    (run_folder / "metrics").mkdir(parents=True, exist_ok=True)
    rows = ["explorer,trajectory,scene,auc"] + [f"0,{k},{scene},0.5" for k, scene in enumerate(scenes)]
    (run_folder / "metrics" / "trajectories.csv").write_text("\n".join(rows) + "\n")


@pytest.fixture(scope="module")
def first_export(tmp_path_factory, compose_tiny):
    """A fresh run on two procedural scenes and a mesh file, of which it flew one procedural scene
    and the file; exported."""
    folder = tmp_path_factory.mktemp("stages")
    mesh = folder / "meshes" / "tower.obj"
    mesh.parent.mkdir()
    mesh.write_text(CUBE)
    plain = scenes_section(compose_tiny(), [{"family": "castle", "seed": 0}, {"family": "temple", "seed": 2}], [mesh])
    checkpoint, learner, models = make_run(folder / "first", plain)
    flew(folder / "first", "temple_2", "tower")
    output = folder / "first.pt"
    return export(checkpoint, output), output, mesh, learner, models, plain


def test_the_record_names_the_flown_scenes_by_sha256_or_family_and_seed(first_export):
    done, output, mesh, _, _, _ = first_export
    stages = done["metadata"]["stages"]
    assert len(stages) == 1
    stage = stages[0]
    assert stage["track"] == "rgb" and stage["task"] == "train" and stage["started_from"] is None
    assert stage["networks"] == ["depth", "occupancy", "coverage"]
    assert stage["updates"] == {"depth": 7, "occupancy": 5, "coverage": 4} and stage["cube_initialisation"] is False
    # castle_0 was configured but never flown: not in the record.
    assert stage["scenes"] == [
        {"source": "procedural", "name": "temple_2", "family": "temple", "seed": 2},
        {"source": "file", "name": "tower", "file": "tower.obj",
         "sha256": hashlib.sha256(mesh.read_bytes()).hexdigest()}]
    assert stage["scenes_from"] == ["first/metrics/trajectories.csv"]
    # As the file reads it back (weights_only) and task=evaluate parses it.
    _, metadata = read_weights(output)
    parsed = stages_of(metadata, str(output))
    assert [s.key for s in parsed[0].scenes] == [("procedural", "temple", 2),
                                                  ("file", hashlib.sha256(CUBE.encode()).hexdigest())]


def test_a_fine_tune_keeps_the_stages_it_started_from_and_appends_its_own(first_export, tmp_path, compose_tiny):
    first, output, _, _, models, _ = first_export
    started = tmp_path / "start.pt"
    shutil.copy(output, started)
    plain = scenes_section(compose_tiny("track=perfect_depth"), [{"family": "village", "seed": 5}])
    checkpoint, learner, _ = make_run(tmp_path / "second", plain)
    learner.start_from(started)
    with torch.no_grad():
        for parameter in learner.networks.occupancy.parameters():
            parameter.add_(0.01)
    # Coverage counts updates whose batches taught nothing: its weights are the file's.
    learner.updates = {"depth": 0, "occupancy": 3, "coverage": 2}
    checkpoint = learner.save()
    done = export(checkpoint, tmp_path / "second.pt")
    stages = done["metadata"]["stages"]
    assert stages[0] == first["metadata"]["stages"][0] and len(stages) == 2
    own = stages[1]
    assert own["track"] == "perfect_depth" and own["networks"] == ["occupancy"]
    assert own["updates"] == {"depth": 0, "occupancy": 3, "coverage": 2}
    assert own["started_from"] == {"file": "start.pt", "sha256": hashlib.sha256(started.read_bytes()).hexdigest()}
    assert own["scenes"] == [{"source": "procedural", "name": "village_5", "family": "village", "seed": 5}]
    assert own["scenes_from"] == ["second/config.yaml (no record of flown trajectories: every configured scene)"]
    # The file at the recorded path changed since: refused, naming it; --started-from gives the right one.
    moved = tmp_path / "moved.pt"
    shutil.move(started, moved)
    shutil.copy(tmp_path / "second.pt", started)
    with pytest.raises(ExportError, match="is not the file the run started from") as error:
        export(checkpoint, tmp_path / "third.pt")
    assert str(started) in str(error.value) and "--started-from" in str(error.value)
    again = export(checkpoint, tmp_path / "third.pt", started_from=moved)["metadata"]["stages"]
    assert again[1]["started_from"] == dict(own["started_from"], file="moved.pt")
    assert again == [stages[0], dict(own, started_from=again[1]["started_from"])]


def test_a_replay_learns_from_the_scenes_of_the_run_that_wrote_its_memory(first_export, tmp_path, compose_tiny):
    _, _, mesh, _, _, first_plain = first_export
    writer = tmp_path / "writer"
    writer.mkdir()
    (writer / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(first_plain)))
    flew(writer, "castle_0")
    plain = compose_tiny("task=replay", f"memory.url={writer / 'memory.zarr'}")
    checkpoint, _, _ = make_run(tmp_path / "replay", plain)
    stage = export(checkpoint, tmp_path / "replay.pt")["metadata"]["stages"][-1]
    assert stage["task"] == "replay" and stage["scenes_from"] == ["writer/metrics/trajectories.csv"]
    assert stage["scenes"] == [{"source": "procedural", "name": "castle_0", "family": "castle", "seed": 0}]
    # Without that run's config the scenes are unknown: refused, naming the file looked for.
    (tmp_path / "elsewhere").mkdir()
    (writer / "config.yaml").rename(tmp_path / "elsewhere" / "config.yaml")
    with pytest.raises(ExportError, match="--memory-run-config") as error:
        export(checkpoint, tmp_path / "replay2.pt")
    assert str(writer / "config.yaml") in str(error.value) and not (tmp_path / "replay2.pt").exists()
    # Given apart from its run folder's records of flown trajectories: every scene it configures.
    given = export(checkpoint, tmp_path / "replay2.pt", memory_run_config=tmp_path / "elsewhere" / "config.yaml")
    assert [s["name"] for s in given["metadata"]["stages"][-1]["scenes"]] == ["castle_0", "temple_2", "tower"]


def test_the_memory_names_the_scenes_of_the_trajectories_it_holds(tiny_memory, tmp_path):
    assert memory_scene_names(tiny_memory["url"]) == {tiny_memory["scene"].name}
    assert memory_scene_names(str(tmp_path / "no-memory.zarr")) is None


def test_a_file_without_the_record_reads_as_one_unrecorded_stage():
    (stage,) = stages_of({"preset": "cpu", "track": "perfect_depth"}, "old.pt")
    assert not stage.recorded and stage.track == "perfect_depth" and stage.scenes is None
    (stage,) = stages_of(None, "bare.pt")
    assert not stage.recorded and stage.track is None
