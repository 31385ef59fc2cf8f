"""Shared fixtures: one small local Ray instance for the whole test session."""

import os

import pytest

os.environ.setdefault("RAY_DEDUP_LOGS", "0")


@pytest.fixture(scope="session")
def ray_session():
    import ray

    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="session")
def two_archives(tmp_path_factory, ray_session):
    """Two archives collected from a briefly trained policy by the package's own collector."""
    from tests.tiny import make_archives

    return make_archives(tmp_path_factory.mktemp("archives"), count=2)
