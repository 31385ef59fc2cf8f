"""Stop criteria that can never be met, or are met at once, are refused before Ray starts (issue 27, item 6).

Seen failing before ``stops.check_stop``: ``validate_stop`` accepted ``{"no_such_metric": 10}`` (the policy
trained forever) and ``{"num_env_steps_sampled_lifetime": -5}`` (one iteration, then "200/-5 (-4000%)").
"""

import os
import re

import pytest

from rllib_sipo.population import experiment as X
from rllib_sipo.population import stops

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.mark.parametrize(
    "stop",
    [
        {"num_env_steps_sampled_lifetime": 20000},
        {"training_iteration": 3, "time_total_s": 60.5},
        {"env_runners/episode_return_mean": -150.0},  # a return threshold may be negative (Pendulum)
        {"env_runners/num_episodes_lifetime": 100, "env_runners/episode_len_mean": 0},
        {"learners/default_policy/vf_loss": 0.01, "learners/member_2/sipo_vf_loss_head_3": 0.5},
        {"sipo/D_2": 1.5, "sipo/lambda_12": 0.0, "sipo/agent_0/constraint_satisfied_1": 1},
        {"env_runners/module_episode_return_mean/defender": 1.0, "evaluation/env_runners/episode_return_mean": 5},
    ],
)
def test_keys_results_report_with_usable_thresholds_are_accepted(stop):
    assert X.validate_stop(stop) == stop


@pytest.mark.parametrize(
    "stop, message",
    [
        ({"no_such_metric": 10}, "key 'no_such_metric' is reported by no training result"),
        ({"num_env_steps_sampled_lifetme": 10}, "Did you mean 'num_env_steps_sampled_lifetime'"),
        ({"env_runners/episode_retrun_mean": 1}, "Did you mean 'env_runners/episode_return_mean'"),
        ({"sipo/lambda_j": 1}, "key 'sipo/lambda_j' is reported by no training result"),
        ({"num_env_steps_sampled_lifetime": -5}, "num_env_steps_sampled_lifetime=-5 is invalid"),
        ({"training_iteration": 0}, "training_iteration=0 is invalid: training_iteration only grows from 0"),
        ({"env_runners/num_episodes_lifetime": -1.5}, "must be > 0"),
        ({"env_runners/episode_return_mean": float("nan")}, "a stop threshold must be a finite number"),
        ({"time_total_s": float("inf")}, "a stop threshold must be a finite number"),
    ],
)
def test_stops_that_are_never_met_or_met_at_once_are_refused(stop, message):
    with pytest.raises(X.ExperimentSpecError, match=re.escape(message)) as error:
        X.validate_stop(stop, where="tiny.yaml: stop")
    assert str(error.value).startswith("tiny.yaml: stop: ") and "Fix:" in str(error.value)


def test_a_config_naming_callbacks_may_stop_on_their_own_metrics(tmp_path):
    assert X.validate_stop({"my_callback_metric": 3}, custom_metrics=True) == {"my_callback_metric": 3}
    with pytest.raises(X.ExperimentSpecError, match="must be > 0"):
        X.validate_stop({"num_env_steps_sampled_lifetime": 0}, custom_metrics=True)
    spec = X.ExperimentSpec(
        name="t", config={"env": "Navigation2D", "callbacks": "my_pkg.Callbacks"}, stop={"my_callback_metric": 3}
    )
    spec.settings.num_policies = 1
    X.validate_spec(spec)
    spec.config.pop("callbacks")
    with pytest.raises(X.ExperimentSpecError, match="a metric your own callbacks log is accepted when the config"):
        X.validate_spec(spec)


def test_every_metric_docs_metrics_md_lists_is_a_known_stop_key():
    """The driver-side (``result["sipo"]``) and learner-side tables of docs/metrics.md, archive j = 1."""
    with open(os.path.join(REPO, "docs", "metrics.md")) as handle:
        page = handle.read()
    driver = page.split('## Driver side: `result["sipo"]`', 1)[1].split("\n## ", 1)[0]
    learner = page.split('## Learner side: `result["learners"][module_id]`', 1)[1].split("\n## ", 1)[0]
    keys = []
    for table, prefix in ((driver, "sipo/"), (learner, "learners/default_policy/")):
        for row in re.findall(r"^\| (`[^|]+`) \|", table, flags=re.M):
            keys += [prefix + re.sub(r"_j$", "_1", name) for name in re.findall(r"`([a-z0-9_]+)`", row)]
    assert len(keys) >= 20
    for key in keys:
        assert stops.stop_key_kind(key) == stops.METRIC, key
        assert stops.stop_key_kind(key.replace("sipo/", "sipo/member_2/", 1)) is not None, key
