"""The memory on an object store: moto's S3 server on 127.0.0.1 (a process of its own, real
HTTP on loopback, no mock of the client library), the URL s3://... as a run gives it."""

import pytest

from memory_store import MemoryStore, MemoryWriter, NotAStoreError, StoreAccessError, layout
from memory_store.check import check_store as check
from tests.memory_store import memory_tiny as tiny
from tests.memory_store.test_memory_processes import writer_killed_mid_step, writers_and_a_sampling_reader
from tests.moto_s3 import BUCKET, free_port, s3_server

pytest.importorskip("s3fs")
pytest.importorskip("moto.server")


@pytest.fixture(scope="module")
def s3():
    with s3_server() as endpoint:
        yield endpoint


@pytest.mark.slow
def test_two_writer_processes_and_a_sampling_reader_through_s3(s3):
    writers_and_a_sampling_reader(f"s3://{BUCKET}/writers/memory.zarr", 2, trajectories=4)   # K = 3


@pytest.mark.slow
def test_a_writer_killed_between_data_and_commit_on_s3(s3, tmp_path):
    writer_killed_mid_step(f"s3://{BUCKET}/killed/memory.zarr", tmp_path, draws=5)


class Recording:
    """The store's writes in the order the server got them (the store is the real S3 one)."""

    def __init__(self, store):
        self.keys: list[str] = []
        original = store.set

        async def set_(key, value):
            await original(key, value)
            self.keys.append(key)

        store.set = set_


def test_each_step_is_published_by_one_put_of_the_commit_table_after_all_its_data(s3):
    url = f"s3://{BUCKET}/order/memory.zarr"
    MemoryStore.create(url, tiny.SCHEMA, tiny.SETTINGS)
    store = MemoryStore.open(url)
    writer = MemoryWriter(store, 0)
    trajectory = tiny.begin(writer)
    recording = Recording(store.root.store)
    commit = f"{layout.explorer_name(0)}/{layout.COMMIT}/c/0/0"
    for step in range(3):
        recording.keys.clear()
        writer.write_step(tiny.step_record(0, trajectory, step))
        assert recording.keys.count(commit) == 1 and recording.keys[-1] == commit, recording.keys
        data = recording.keys[:-1]
        assert data and all("/slot_00/" in key and "/c/" in key for key in data)   # chunks only, no metadata
        assert len(data) == len(set(data))                                           # each one PUT, no temporary
        assert store.read_commit_table(0)[0, layout.COMMITTED] == step + 1
    writer.close()
    assert check(url).ok


def test_a_prefix_holding_other_objects_is_not_made_a_memory(s3):
    import boto3

    boto3.client("s3").put_object(Bucket=BUCKET, Key="taken/memory.zarr/notes.txt", Body=b"not a memory")
    with pytest.raises(NotAStoreError, match="something is already there"):
        MemoryStore.open_or_create(f"s3://{BUCKET}/taken/memory.zarr", tiny.SCHEMA, tiny.SETTINGS)


def test_an_unusable_url_is_an_access_error_and_check_says_so(s3, monkeypatch):
    with pytest.raises(StoreAccessError, match="does the bucket exist"):
        MemoryStore.open_or_create("s3://no-such-bucket/memory.zarr", tiny.SCHEMA, tiny.SETTINGS)
    with pytest.raises(StoreAccessError, match="names no bucket"):
        MemoryStore.open("s3://")
    monkeypatch.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{free_port()}")   # nothing listens there
    with pytest.raises(StoreAccessError, match="reachable"):
        MemoryStore.open(f"s3://{BUCKET}/writers/memory.zarr")
    report = check(f"s3://{BUCKET}/writers/memory.zarr")
    assert not report.ok and not report.reached
