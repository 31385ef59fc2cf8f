"""Fixtures of the algorithm tests: distinct real archives."""

import pytest

from rllib_sipo.algorithm.collect import collect_archive
from tests.tiny import tiny_config


@pytest.fixture(scope="session")
def three_archives(tmp_path_factory, ray_session):
    """Three different archives: one policy, trained one more iteration before each collection
    (``two_archives`` holds two identical ones, which cannot tell archive 1 from archive 2)."""
    directory = tmp_path_factory.mktemp("three_archives")
    algo = tiny_config().build_algo()
    try:
        paths = []
        for j in (1, 2, 3):
            algo.train()
            paths.append(str(directory / f"archive_{j}.parquet"))
            collect_archive(algo, paths[-1], num_episodes=3, policy_index=j, explore=True)
        return paths
    finally:
        algo.stop()
