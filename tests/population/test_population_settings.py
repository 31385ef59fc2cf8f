"""``train_population`` / ``check_population`` take the population settings as one object or as keywords.

Both spellings must reach the same checks (the keywords are the fields of ``SIPOPopulationSettings``,
declared once); a keyword that is no population setting is a ``TypeError``, as for any function.
Seen failing: with the settings object ignored, the restart refusal below does not happen.
"""

from __future__ import annotations

import pytest

from rllib_sipo.population import driver
from rllib_sipo.population.experiment import ExperimentSpecError, SIPOPopulationSettings
from tests.tiny import TINY

STOP = {"num_env_steps_sampled_lifetime": 400}
REFUSED = "PBT \\(pbt_members\\) and SMERL \\(smerl_latents\\) train all the population's policies in one trial"


def test_the_settings_object_and_the_keywords_are_checked_alike():
    config = {**TINY, "pbt_members": 2}
    with pytest.raises(ExperimentSpecError, match=REFUSED):
        driver.check_population(config, 2, STOP, restart_infeasible=1)
    with pytest.raises(ExperimentSpecError, match=REFUSED):
        driver.check_population(config, 2, STOP, settings=SIPOPopulationSettings(restart_infeasible=1))
    # num_policies=None takes the object's; a keyword takes the place of the object's field.
    with pytest.raises(ExperimentSpecError, match=REFUSED):
        driver.check_population(
            config, None, STOP, settings=SIPOPopulationSettings(num_policies=2, restart_infeasible=1)
        )
    unset = SIPOPopulationSettings(archive_episodes=0)
    with pytest.raises(ExperimentSpecError, match="archive_episodes=0 is invalid"):
        driver.check_population(dict(TINY), 1, STOP, settings=unset)
    driver.check_population(dict(TINY), 1, STOP, settings=unset, archive_episodes=3)


def test_num_policies_is_required_from_one_of_them():
    with pytest.raises(ExperimentSpecError, match="num_policies is not set"):
        driver.check_population(dict(TINY), None, STOP)


def test_a_keyword_that_is_no_population_setting_is_a_type_error():
    for name in ("archive_episode", "max_concurrent"):
        with pytest.raises(TypeError, match=f"check_population\\(\\) got an unexpected keyword argument '{name}'"):
            driver.check_population(dict(TINY), 1, STOP, **{name: 1})
    assert set(driver.POPULATION_SETTING_KEYWORDS) == {
        "archive_episodes",
        "archive_explore",
        "archive_keep_observations",
        "checkpoint_frequency",
        "checkpoint_num_to_keep",
        "restart_infeasible",
        "restart_patience",
    }
