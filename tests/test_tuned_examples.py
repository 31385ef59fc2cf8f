"""Every tuned example parses, builds a valid SIPOConfig, and says where its numbers come from."""

import glob
import os

import pytest

from rllib_sipo.population.experiment import build_sipo_config, has_search_space, load_experiment_file

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = sorted(glob.glob(os.path.join(REPO, "tuned_examples", "*.yaml")))


def test_there_are_examples_for_every_env():
    names = {os.path.basename(p) for p in EXAMPLES}
    for expected in (
        "navigation_4_rbf.yaml",
        "navigation_5_rbf.yaml",
        "navigation_4_wd.yaml",
        "navigation_5_wd.yaml",
        "gridworld_rbf.yaml",
        "cooperative_landmarks_wd.yaml",
        "navigation_quick.yaml",
        "navigation_sweep.yaml",
        "navigation_4_fixl.yaml",
        "navigation_4_filter.yaml",
        "navigation_4_dipg.yaml",
        "navigation_4_dvd.yaml",
        "navigation_4_smerl.yaml",
    ):
        assert expected in names


@pytest.mark.parametrize("path", EXAMPLES, ids=os.path.basename)
def test_example_builds_a_valid_config(path):
    spec = load_experiment_file(path)
    text = open(path).read()
    assert text.lstrip().startswith("#") and "rllib-sipo train file" in text  # says how to run it
    assert spec.settings.num_policies >= 2 and spec.stop
    if has_search_space(spec.config):
        return  # a sweep: its samples are validated by the sweep tests
    config = build_sipo_config(spec.config)
    config.validate()
    assert config.delta is not None or config.diversity_measure in (
        "mmd",
        "dvd",
        "smerl",
    )  # DIPG, DvD, SMERL: no threshold
