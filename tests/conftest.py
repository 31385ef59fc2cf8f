"""Shared fixtures: one small local Ray instance for the whole test session."""

import os

import pytest

from rllib_sipo.population.hash_seed import with_fixed_hash_seed

os.environ.setdefault("RAY_DEDUP_LOGS", "0")


#: The local Ray of the test session (tests that start their own cluster restore it with these).
#: address="local": a Ray of our own, even where `ray start` left a cluster on the machine.
LOCAL_RAY = dict(
    address="local",
    num_cpus=2,
    include_dashboard=False,
    log_to_driver=False,
    configure_logging=False,
    runtime_env=with_fixed_hash_seed(),  # seeded multi-agent runs repeat (rllib_sipo.population.hash_seed)
)


@pytest.fixture(scope="session")
def ray_session():
    import ray

    if not ray.is_initialized():
        ray.init(**LOCAL_RAY)
    yield
    ray.shutdown()


@pytest.fixture(scope="session")
def two_archives(tmp_path_factory, ray_session):
    """Two archives collected from a briefly trained policy by the package's own collector."""
    from tests.tiny import make_archives

    return make_archives(tmp_path_factory.mktemp("archives"), count=2)
