"""One local Ray per test module (REFERENCE: a real single-node Ray, shut down after)."""

import pytest


@pytest.fixture(scope="module")
def ray_session():
    import ray

    from macarons_launch.ray_local import start_local_ray

    start_local_ray(2)  # as a run starts its own: on the loopback interface only
    yield
    ray.shutdown()
