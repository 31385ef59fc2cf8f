"""The intrinsic reward of each diversity measure, one source per measure, chosen once per learner.

* ``"rbf"``: :class:`RBFSource` (module ``sipo_rbf``), SIPO-RBF, Sec. 5.2, Eq. 7;
* ``"wd"``: :class:`WDSource` (``sipo_wd``), SIPO-WD, Sec. 5.2, Eq. 8;
* ``"ce"``: :class:`ActionNoveltySource` (``ce``), the CE ablation (Sec. 6.3) and RSPO's novelty (App. D.3);
* ``"mmd"``: :class:`DIPGSource` (``dipg``), DIPG (App. D.3);
* ``"dvd"``: :class:`DvDSource` (``dvd``), DvD (App. D.3; Parker-Holder et al. 2020), under PBT only.
* ``"smerl"``: :class:`SMERLSource` (``smerl``), SMERL's ``log q(z | s)`` (Kumar et al. 2020, App. D.3).

:func:`build_reward_source` picks the source from the config when the learner is built; the
``IntrinsicRewards`` connector piece then calls it for every batch, and the driver reads the class's
properties (:func:`reward_source_class`: ``takes_dual_step``, ``option_metrics``). Reward switching
(``constraint_mode="filter"``: RSPO, the filter ablation) is one piece applied after any source
(:mod:`~rllib_sipo.algorithm.reward_sources.switching`). The math each source calls is in
:mod:`rllib_sipo.diversity`; the methods of the comparison by name, in :mod:`rllib_sipo.baselines`.
"""

from __future__ import annotations

from typing import Dict, Optional, Type

from rllib_sipo.algorithm.reward_sources.base import RewardSource, SourceInput, StateArchiveSource
from rllib_sipo.algorithm.reward_sources.ce import ActionNoveltySource
from rllib_sipo.algorithm.reward_sources.dipg import DIPGSource, mmd2_over_learners
from rllib_sipo.algorithm.reward_sources.dvd import DvDSource, DvDWeight
from rllib_sipo.algorithm.reward_sources.sipo_rbf import RBFSource
from rllib_sipo.algorithm.reward_sources.sipo_wd import WDSource
from rllib_sipo.algorithm.reward_sources.smerl import SMERLSource
from rllib_sipo.algorithm.reward_sources.switching import RewardSwitch, build_reward_switch, reward_switch_class

#: ``diversity_measure`` -> its source class (the values of ``rllib_sipo.algorithm.settings.DIVERSITY_MEASURES``).
REWARD_SOURCES: Dict[str, Type[RewardSource]] = {
    source.measure: source for source in (RBFSource, WDSource, ActionNoveltySource, DIPGSource, DvDSource, SMERLSource)
}


def find_reward_source(diversity_measure) -> Optional[Type[RewardSource]]:
    """The :class:`RewardSource` subclass of ``diversity_measure``, or None for a value that names none
    (for config properties read before ``validate()`` has refused it)."""
    return REWARD_SOURCES.get(diversity_measure) if isinstance(diversity_measure, str) else None


def reward_source_class(diversity_measure: str) -> Type[RewardSource]:
    """The :class:`RewardSource` subclass of ``diversity_measure``; a clear error for an unknown one."""
    source = find_reward_source(diversity_measure)
    if source is None:
        raise ValueError(
            f"diversity_measure={diversity_measure!r} has no intrinsic reward source: choose one of "
            f"{sorted(REWARD_SOURCES)}. Fix: e.g. diversity_measure='rbf' (SIPO-RBF, Eq. 7)."
        )
    return source


def build_reward_source(config, *, archives, device) -> RewardSource:
    """The learner's source for ``config`` (a ``SIPOConfig``), its ``archives`` (``ArchiveStates`` or PBT's
    ``PeerStates``) and its ``device``."""
    return reward_source_class(config.diversity_measure).from_config(config, archives=archives, device=device)


def takes_dual_step(config) -> bool:
    """Whether the driver's dual ascent (Eq. 6) moves the multipliers under ``config``'s measure and
    constraint mode: not for DIPG (it picks the closest archive) nor with reward switching (Sec. 6.3,
    App. D.3). ``hold_multipliers`` and the warm-up are the driver's own conditions."""
    return reward_source_class(config.diversity_measure).takes_dual_step and (
        reward_switch_class(config.constraint_mode) is None
    )


__all__ = [
    "REWARD_SOURCES",
    "ActionNoveltySource",
    "DIPGSource",
    "DvDSource",
    "DvDWeight",
    "RBFSource",
    "RewardSource",
    "RewardSwitch",
    "SMERLSource",
    "SourceInput",
    "StateArchiveSource",
    "WDSource",
    "build_reward_source",
    "build_reward_switch",
    "find_reward_source",
    "mmd2_over_learners",
    "reward_source_class",
    "reward_switch_class",
    "takes_dual_step",
]
