"""A population on a multi-node Ray cluster: ``ray.cluster_utils.Cluster`` runs three raylets on this
machine, and custom resources force the env runner and the learner onto the two worker nodes, while
the trial's main process (the Algorithm) stays on the head. The run directory is a ``file://`` URI,
so the manifest, the Tune experiments, the checkpoints and the archives all go through the pyarrow
URI path (:mod:`rllib_sipo.archives.storage`), which every node reads: policy 2's learner, on its
own node, reads archive 1 from it.

How these were seen to fail: with the driver passing archive paths relative to the run directory
(what the manifest records) instead of under it, policy 2 failed ("Archive 'archives/archive_1.parquet'
does not exist"); with ``storage.normalize`` treating the URI as a local path, the run went to
``./file:/...`` and the run-directory assertion failed; the CLI refusal test timed out with the
placement check removed (see tests/population/test_resources.py).
"""

import json
import os
import subprocess
import sys

import pytest
import ray

from rllib_sipo.population import driver
from rllib_sipo.population import manifest as M
from tests.conftest import LOCAL_RAY
from tests.tiny import TINY

RUNNER_NODE = "sipo_test_env_runner_node"  # custom resource of the worker node that holds the env runner
LEARNER_NODE = "sipo_test_learner_node"  # ... and of the one that holds the learner
PLACEMENT = "placement"  # result key the callback below adds
STOP = {"num_env_steps_sampled_lifetime": 200}
#: The population's config: one remote env runner and one remote learner, each pinned to its node.
CLUSTER_CONFIG = dict(
    TINY,
    num_env_runners=1,
    custom_resources_per_env_runner={RUNNER_NODE: 1},
    num_learners=1,
    custom_resources_per_learner={LEARNER_NODE: 1},
)


def record_placement(*, algorithm, result, **kwargs):
    """``on_train_result``: the node id of the trial's main process, its env runners and its learners."""

    def node(_):
        return ray.get_runtime_context().get_node_id()

    result[PLACEMENT] = {
        "main": node(None),
        "env_runners": algorithm.env_runner_group.foreach_env_runner(node, local_env_runner=False),
        "learners": [call.get() for call in algorithm.learner_group.foreach_learner(node)],
    }


@pytest.fixture(scope="module")
def cluster():
    """Head (1 CPU: the trial's main process), an env-runner node and a learner node (1 CPU each)."""
    from ray.cluster_utils import Cluster

    restore = ray.is_initialized()
    ray.shutdown()
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1, "include_dashboard": False},
        enable_token_auth=False,
    )
    try:
        runner = cluster.add_node(num_cpus=1, resources={RUNNER_NODE: 1})
        learner = cluster.add_node(num_cpus=1, resources={LEARNER_NODE: 1})
        cluster.wait_for_nodes()
        ray.init(address=cluster.address, log_to_driver=False, configure_logging=False)
        yield cluster, {"head": cluster.head_node.node_id, "runner": runner.node_id, "learner": learner.node_id}
    finally:
        ray.shutdown()
        cluster.shutdown()
        if restore:
            ray.init(**LOCAL_RAY)


def trial_results(run_dir, record):
    with open(os.path.join(run_dir, record[M.TRIAL_PATH], "result.json")) as handle:
        return [json.loads(line) for line in handle]


@pytest.mark.slow
def test_population_on_three_nodes_with_a_uri_run_directory(cluster, tmp_path):
    _, nodes = cluster
    run_dir = tmp_path / "run"
    uri = f"file://{run_dir}"
    config = dict(CLUSTER_CONFIG, callbacks_on_train_result=record_placement)
    result = driver.train_population(config, 2, uri, STOP, archive_episodes=2, checkpoint_frequency=1)
    assert result.run_dir == uri and all(path.startswith("file://") for path in result.archive_paths())
    one, two = result.policies
    assert [one[M.STATUS], two[M.STATUS]] == [M.STATUS_FINISHED] * 2
    # Policy 2's learner, on the learner node, read archive 1 through the URI and measured D_1.
    assert two[M.ARCHIVES_USED] == ["archives/archive_1.parquet"] and set(two[M.DIVERSITY]) == {"1"}
    for record in result.policies:
        for row in trial_results(str(run_dir), record):
            placement = row[PLACEMENT]
            assert placement == {
                "main": nodes["head"],
                "env_runners": [nodes["runner"]],
                "learners": [nodes["learner"]],
            }
    # The URI run directory resumes like a path: rerunning skips both finished policies.
    again = driver.train_population(config, 2, uri, STOP, archive_episodes=2, checkpoint_frequency=1)
    assert again.policies == result.policies
    assert again.manifest[M.SESSIONS][-1][M.SESSION_FINISHED_BEFORE] == [1, 2]


def test_cli_on_the_cluster_refuses_a_trial_no_node_can_hold(cluster, tmp_path):
    """Two env runners need two env-runner nodes' resource; the cluster has one: exit 2 at once."""
    address = cluster[0].address
    config = dict(CLUSTER_CONFIG, num_env_runners=2)
    command = [
        *(sys.executable, "-m", "rllib_sipo", "train", "--env", "Navigation2D", "--num-policies", "1"),
        *("--stop", json.dumps(STOP), "--config", json.dumps({k: v for k, v in config.items() if k != "env"})),
        *("--ray-address", address, "--storage-path", f"file://{tmp_path}"),
    ]
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=240, env={**os.environ, "OMP_NUM_THREADS": "1"}
    )
    assert result.returncode == 2, result.stderr[-3000:]
    assert f"one trial needs 2 {RUNNER_NODE}, the cluster has 1" in result.stderr
    assert "The cluster has 3 node(s) with 3 CPU" in result.stderr
    assert not (tmp_path / "sipo-Navigation2D" / M.MANIFEST_FILE).exists()
