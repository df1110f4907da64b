"""Training runs whose memory is on an object store (memory.url=s3://...): moto's S3 server on
127.0.0.1, started here, reached over real HTTP by the launch, the explorers and the learner
(endpoint and credentials in AWS_* variables, as docs/memory_store.md says). One run of 2
explorers in which explorer 1 is killed mid-trajectory, the check command on it, its resume,
and launches whose memory.url cannot be used."""

import json
import os
import subprocess
import sys

import pytest

from memory_store import MemoryStore, layout
from memory_store.check import check_store as check
from tests.moto_s3 import BUCKET, free_port, s3_server

from system_config import ROOT, run_command

pytestmark = pytest.mark.slow        # two tiny runs through a local S3 server (~3 min on 2 loaded cores)

URL = f"s3://{BUCKET}/runs/first/memory.zarr"
TINY = ("preset=tiny", "train.progress=false", "train.log_coverage=false", "budget.minutes=null",
        "workers=2", "explorer.steps=2", f"memory.url={URL}")


@pytest.fixture(scope="module")
def s3():
    with s3_server() as endpoint:
        yield endpoint


@pytest.fixture(scope="module")
def s3_run(s3, ray_session, tmp_path_factory):
    """The environment points at the server before Ray starts (ray_session after s3), so every
    actor process inherits it."""
    run_dir = tmp_path_factory.mktemp("s3run")
    assert run_command(*TINY, "budget.trajectories=1", "replay=light", "fault={explorer: 1, after_steps: 1}",
                       f"run_dir={run_dir}") == 0
    return run_dir, json.loads((run_dir / "summary.json").read_text())


def _tables():
    store = MemoryStore.open(URL, read_only=True)
    return {e: store.read_commit_table(e) for e in store.explorer_ids()}


def test_two_explorers_write_the_object_store_and_a_killed_one_leaves_a_cut_trajectory(s3_run):
    run_dir, summary = s3_run
    assert summary["restarts"]["explorers"] == {"0": 0, "1": 1}
    assert (run_dir / ".fault_explorer_1").exists()
    assert not (run_dir / "memory.zarr").exists()          # nothing of the memory on the local disk
    tables = _tables()
    assert sorted(tables) == [0, 1]
    slots = {int(row[layout.TRAJECTORY]): row for row in tables[1][:-1] if row[layout.TRAJECTORY] >= 0}
    # Cut after its first step: what its background writer had stored by then is committed (on
    # loopback S3 often nothing), the step in flight is invisible; the next trajectory is whole.
    assert slots[0][layout.COMMITTED] <= 1 and not slots[0][layout.COMPLETE]
    assert slots[1][layout.COMMITTED] == 2 and slots[1][layout.COMPLETE]
    assert tables[0][0, layout.COMMITTED] == 2 and tables[0][0, layout.COMPLETE]
    inserted = sum(int(t[-1, layout.TOTAL_STEPS]) for t in tables.values())
    assert summary["inserted_steps"] == inserted
    # replay=light: the learner sampled through the object store, one update per insert.
    assert summary["learner"]["updates"] == {"depth": inserted, "occupancy": inserted, "coverage": inserted}
    report = check(URL)
    assert report.ok, report.problems
    import boto3

    listed = boto3.client("s3").list_objects_v2(Bucket=BUCKET, Prefix="runs/first/memory.zarr/")["Contents"]
    assert MemoryStore.open(URL, read_only=True).stored_bytes() == sum(o["Size"] for o in listed)
    assert 0 < sum(s.stored_bytes for s in report.stats) < sum(o["Size"] for o in listed)   # + root metadata
    from memory_store.remote import file_system

    assert not file_system(URL)[0].exists(f"{BUCKET}/runs/first/memory.zarr.lock")   # released at the end


def test_the_check_command_reads_the_object_store(s3_run):
    run = subprocess.run([sys.executable, "-m", "memory_store.check", URL], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, env=dict(os.environ))
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.count("explorer ") == 2 and run.stdout.strip().endswith("OK")


def test_an_unusable_memory_url_exits_2_naming_it_and_loses_nothing(s3_run, monkeypatch, capsys):
    run_dir, _ = s3_run
    before = {e: t.tolist() for e, t in _tables().items()}
    with monkeypatch.context() as env:
        env.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{free_port()}")   # nothing listens there
        assert run_command(*TINY, "budget.trajectories=2", f"resume={run_dir}") == 2
        err = capsys.readouterr().err
        assert "memory.url" in err and "cannot use the memory store at" in err and "reachable" in err, err
        run = subprocess.run([sys.executable, "-m", "memory_store.check", URL], cwd=ROOT, capture_output=True,
                             text=True, timeout=120, env=dict(os.environ))
        assert run.returncode == 2 and "cannot use the memory store" in run.stdout, run.stdout
    for bad, said in (("s3://", "names no bucket"), ("nosuchproto://x/memory.zarr", "no file system serves")):
        assert run_command("preset=tiny", "train.progress=false", f"memory.url={bad}",
                           f"run_dir={run_dir.parent / 'bad'}") == 2
        err = capsys.readouterr().err
        assert "memory.url" in err and said in err, err
    assert {e: t.tolist() for e, t in _tables().items()} == before


def test_resume_continues_the_memory_on_the_object_store(s3_run):
    run_dir, before = s3_run
    assert run_command(*TINY, "budget.trajectories=2", f"resume={run_dir}") == 0
    after = json.loads((run_dir / "summary.json").read_text())
    assert after["finished_trajectories"] == {"0": 2, "1": 2}
    assert after["inserted_steps_before"] == before["inserted_steps"]
    assert after["inserted_steps"] == before["inserted_steps"] + 2 * 2
    tables = _tables()
    assert sorted(int(t) for t in tables[0][:-1, layout.TRAJECTORY] if t >= 0) == [0, 1]
    # explorer 1 began a third (its cut one counts): the ring of K = 2 slots keeps the newest two
    assert sorted(int(t) for t in tables[1][:-1, layout.TRAJECTORY] if t >= 0) == [1, 2]
    assert int(tables[1][-1, layout.TOTAL_TRAJECTORIES]) == 3
    assert check(URL).ok
