"""What one call of :func:`rllib_sipo.population.driver.train_population` will train, checked before anything runs.

Every refusal that does not need Ray or the run directory happens here, before Ray starts and before
anything is written (the CLI exits 2 on them, and ``rllib-sipo train`` makes them through
:func:`~rllib_sipo.population.driver.check_population` before it takes the lock): search spaces,
unknown keys, the base seed, the population settings, the stop criterion, a missing ``delta``,
restarts that could not work, and the pre-flight check of the env and features
(:mod:`rllib_sipo.population.preflight`). What passes is a :class:`PopulationPlan`, the fixed
inputs of the population loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping

from rllib_sipo.algorithm.settings import CONSTRAINED_MEASURES
from rllib_sipo.baselines.methods import MethodError, expand_method
from rllib_sipo.diversity.calibration import AUTO
from rllib_sipo.population import calibration as CAL
from rllib_sipo.population import experiment as X
from rllib_sipo.population.experiment import (
    ExperimentSpecError,
    SIPOPopulationSettings,
    check_config_keys,
    config_to_dict,
    has_search_space,
    validate_stop,
)
from rllib_sipo.population.joint_training import is_joint
from rllib_sipo.population.preflight import check_population_config
from rllib_sipo.population.restart_attempts import check_restart_settings
from rllib_sipo.population.training_strategy import policy_config

DEFAULT_BASE_SEED = 0
#: The settings that accept "auto" (chosen after policy 1, paper App. B.6).
AUTO_DELTA, AUTO_ALPHA = "delta", "alpha"


@dataclass(frozen=True)
class PopulationPlan:
    """The validated inputs of one population: what every policy's config and record are made from."""

    #: What the user wrote, plus what ``delta: auto`` chooses for the settings they left out; no seed.
    base_config: Dict[str, Any]
    #: Policy ``i`` uses seed ``base_seed + i - 1``.
    base_seed: int
    settings: SIPOPopulationSettings
    #: Each policy's Tune stop (PBT: the joint trial's, :func:`~rllib_sipo.population.joint_training.joint_stop`).
    stop: Dict[str, Any]
    #: The settings whose value is "auto": chosen once after policy 1 (:mod:`rllib_sipo.population.auto_calibration`).
    auto: List[str]
    #: Settings the user left out that ``delta: auto`` also chooses after policy 1, from archive 1 itself
    #: (:func:`rllib_sipo.population.calibration.chosen_from_archive`); policy 1 trains with the default.
    from_archive: List[str] = field(default_factory=list)


def auto_settings(base_config: Mapping[str, Any]) -> List[str]:
    """The settings whose value is "auto": chosen once after policy 1."""
    return [name for name in (AUTO_DELTA, AUTO_ALPHA) if base_config.get(name) == AUTO]


def plan_population(config, stop, settings: SIPOPopulationSettings) -> PopulationPlan:
    """Checks one population's config, stop and settings (``settings.num_policies`` set) and fixes them."""
    num_policies = settings.num_policies
    try:  # "method: rspo" -> the settings that make RSPO and its paper hyperparameters (rllib_sipo.baselines)
        written = expand_method(config_to_dict(config))
    except MethodError as error:
        raise ExperimentSpecError(str(error)) from None
    base_config = CAL.with_auto_defaults(written)
    if has_search_space(base_config):
        raise ExperimentSpecError(
            "train_population: the config holds Tune search spaces (grid_search / tune.choice ...). "
            "Fix: call rllib_sipo.population.sweep.train_sweep (one population per sample), or resolve them first."
        )
    check_config_keys(base_config)
    base_seed = base_config.pop(X.CONFIG_SEED, None)
    base_seed = DEFAULT_BASE_SEED if base_seed is None else base_seed
    if isinstance(base_seed, bool) or not isinstance(base_seed, int):
        raise ExperimentSpecError(
            f"seed={base_seed!r} is invalid: it must be an int (policy i uses seed + i - 1). Fix: seed: 0."
        )
    settings.validate()
    stop = validate_stop(stop, custom_metrics=any(base_config.get(k) for k in X.CALLBACK_KEYS))
    # DIPG ("mmd", App. D.3) maximizes the MMD to the closest archive, DvD ("dvd") the population's log det K
    # and SMERL ("smerl") log q(z | s): none has a threshold.
    thresholded = base_config.get("diversity_measure", "rbf") in CONSTRAINED_MEASURES
    if num_policies >= 2 and thresholded and base_config.get(X.CONFIG_DELTA) is None:
        raise ExperimentSpecError(
            f"delta is not set, but num_policies={num_policies} means policies 2..{num_policies} train under "
            "the constraint D_j >= delta. Fix: set delta (config.delta / .training(delta=...)), e.g. 1.2-1.4 x "
            "the diversity between two unconstrained policies (paper App. B.6)."
        )
    check_restart_settings(settings, base_config, stop, thresholded=thresholded, joint=is_joint(base_config))
    # Before Ray starts and before anything is written (the CLI exits 2 on these).
    check_population_config(base_config, policy_config(base_config, "", 1, base_seed))
    return PopulationPlan(
        base_config, base_seed, settings, stop, auto_settings(base_config), CAL.chosen_from_archive(written)
    )
