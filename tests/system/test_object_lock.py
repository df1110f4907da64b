"""The lease object that keeps one launch per memory on an object store (macarons_launch/
object_lock.py), against moto's S3 server on 127.0.0.1: conditional PUTs over real HTTP."""

import threading
import time

import pytest

from macarons_config.errors import ConfigError
from macarons_launch.object_lock import acquire_object, object_lock_url
from tests.moto_s3 import BUCKET, s3_server


@pytest.fixture(scope="module")
def s3():
    with s3_server() as endpoint:
        yield endpoint


def _fs():
    from memory_store.remote import file_system

    return file_system(f"s3://{BUCKET}/x")[0]


def test_a_second_launch_is_refused_naming_the_holder_until_the_first_releases(s3):
    url = f"s3://{BUCKET}/one/memory.zarr"
    first = acquire_object(url, f"memory {url}", "memory.url")
    try:
        with pytest.raises(ConfigError, match=r"memory\.url.*in use by pid \d+ on host"):
            acquire_object(url, f"memory {url}", "memory.url")
    finally:
        first.release()
    assert not _fs().exists(object_lock_url(url))         # a finished run leaves no lock
    acquire_object(url, f"memory {url}", "memory.url").release()


def test_the_holder_renews_its_lease_and_a_stale_lease_is_taken_over_by_exactly_one(s3):
    url = f"s3://{BUCKET}/two/memory.zarr"
    fs = _fs()
    held = acquire_object(url, "memory", "memory.url", lease_s=2.0)
    first = fs.info(object_lock_url(url))["LastModified"]
    time.sleep(2.5)                     # past the lease: renewed meanwhile, so still held
    assert fs.info(object_lock_url(url))["LastModified"] > first
    with pytest.raises(ConfigError, match="in use by"):
        acquire_object(url, "memory", "memory.url", lease_s=2.0)
    # The holder dies without releasing (its renewals stop): after the lease, two launches race.
    held._stop.set()
    held._thread.join()
    time.sleep(2.5)
    won, refused = [], []

    def take():
        try:
            won.append(acquire_object(url, "memory", "memory.url", lease_s=2.0))
        except ConfigError as err:
            refused.append(str(err))

    racers = [threading.Thread(target=take) for _ in range(2)]
    for racer in racers:
        racer.start()
    for racer in racers:
        racer.join()
    assert len(won) == 1 and len(refused) == 1, (won, refused)
    assert won[0].previous and won[0].previous["pid"] is not None      # the stale record, reported
    won[0].release()


def test_an_unreachable_endpoint_is_a_config_error_naming_memory_url(s3, monkeypatch):
    from tests.moto_s3 import free_port

    monkeypatch.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{free_port()}")
    with pytest.raises(ConfigError, match=r"memory\.url.*cannot use the memory store.*reachable") as info:
        acquire_object(f"s3://{BUCKET}/three/memory.zarr", "memory", "memory.url")
    assert "three/memory.zarr" in str(info.value)
