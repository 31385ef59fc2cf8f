"""``method:``: the paper's comparison by name (rllib_sipo.baselines), and the flag combinations it stands for.

Seen failing: with ``method_config`` letting the config override a defining setting, the conflict test
passes a lagrangian RSPO; with ``build_sipo_config`` not expanding ``method``, the YAML test's config
has the default measure.
"""

from pathlib import Path

import pytest
import yaml

from rllib_sipo.baselines import METHODS, MethodError, expand_method, method_config, method_of, method_settings
from rllib_sipo.population.experiment import ExperimentSpecError, build_sipo_config, load_experiment_file

REPO = Path(__file__).resolve().parents[2]

#: Each tuned example and the method its flags amount to.
EXAMPLES = {
    "navigation_4_rbf.yaml": "sipo-rbf",
    "navigation_4_wd.yaml": "sipo-wd",
    "navigation_4_ce.yaml": "ce",
    "navigation_4_rspo.yaml": "rspo",
    "navigation_4_dipg.yaml": "dipg",
    "navigation_4_filter.yaml": "filter",
    "navigation_4_fixl.yaml": "fix-l",
    "navigation_4_pbt.yaml": "pbt",
    "navigation_4_dvd.yaml": "dvd",
    "cooperative_landmarks_wd.yaml": "sipo-wd",
}


def _example(name):
    return load_experiment_file(str(REPO / "tuned_examples" / name)).config


@pytest.mark.parametrize("name, method", EXAMPLES.items())
def test_every_tuned_example_is_its_method_with_the_papers_hyperparameters(name, method):
    config = _example(name)
    assert method_of(config) == method
    # Writing the method and only the task's own values gives the example's settings back: the paper's
    # hyperparameters the example pins are the method's defaults.
    spec = METHODS[method]
    given = {k: config[k] for k in (*spec.needs, "delta") if k in config}
    expanded = method_config(method, given)
    for key in (*spec.defines, *spec.defaults):
        assert expanded[key] == config.get(key, expanded[key]), (name, key)


def test_a_setting_that_defines_the_method_cannot_be_changed():
    with pytest.raises(MethodError, match=r"method='rspo' is RSPO by constraint_mode='filter'.*lagrangian.*Fix: drop"):
        method_config("rspo", {"constraint_mode": "lagrangian", "delta": 1.2})
    with pytest.raises(MethodError, match=r"not a method of the comparison: choose one of \['ce', 'dipg'"):
        method_config("smerl-ish", {})
    with pytest.raises(MethodError, match=r"method='pbt' needs pbt_members"):
        method_config("pbt", {"delta": 1.5})
    # The paper's hyperparameters are defaults: a value the config gives wins.
    assert method_config("dipg", {"alpha": 0.5})["alpha"] == 0.5
    assert method_settings("fix-l") == {"multiplier_init": 0.2, "hold_multipliers": True}
    assert expand_method({"delta": 1.0}) == {"delta": 1.0}  # no method: unchanged


def test_a_yaml_with_method_builds_that_method(tmp_path):
    path = tmp_path / "rspo.yaml"
    body = {"run": "SIPO", "env": "Navigation2D", "stop": {"num_env_steps_sampled_lifetime": 1000}}
    body["config"] = {"method": "rspo", "delta": 1.2, "diversity_features": [0, 1]}
    path.write_text(yaml.safe_dump({"mine": body}))
    config = build_sipo_config({"env": "Navigation2D", **load_experiment_file(str(path)).config})
    assert (config.diversity_measure, config.constraint_mode, config.action_novelty_form) == ("ce", "filter", "rspo")
    assert (config.filter_intrinsic, config.alpha, config.delta) == ("rejection_rate", 0.01, 1.2)
    with pytest.raises(ExperimentSpecError, match="method='ce' is CE by diversity_measure='ce'"):
        build_sipo_config({"env": "Navigation2D", "method": "ce", "diversity_measure": "wd"})
