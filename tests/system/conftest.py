"""One local Ray per test module (REFERENCE: a real single-node Ray, shut down after)."""

import pytest


@pytest.fixture(scope="module")
def ray_session():
    import ray

    ray.init(num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()
