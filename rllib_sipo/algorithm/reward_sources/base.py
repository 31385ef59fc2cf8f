"""``RewardSource``: what one diversity measure computes on the learner, behind one interface.

Each ``diversity_measure`` is one subclass, in its own module of this package, built once per learner
(:func:`rllib_sipo.algorithm.reward_sources.build_reward_source`). The ``IntrinsicRewards`` connector
piece does the row bookkeeping every measure shares (which steps are scored, the aggregate, the cap,
``D_j``'s sums, reward switching) and asks the source only for the rewards of the scored steps of one
module against each of its ``K`` archives; the source owns its caches (coresets, the archives' kernel
self-similarities) and anything it adds after the batch (DIPG's closest-archive choice). The driver
reads the class's flags (``takes_dual_step``) and :meth:`RewardSource.option_metrics` without building
one.

A new measure (e.g. SMERL's or DvD's) is a new module with one subclass, added to
:data:`~rllib_sipo.algorithm.reward_sources.REWARD_SOURCES`: no branch elsewhere.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Dict, Optional, Sequence

import numpy as np
import torch


@dataclass(frozen=True)
class SourceInput:
    """One module's episode chunks of a learner batch, as a :class:`RewardSource` scores them.

    ``scored`` ``(N,)`` (one entry per real step of the chunks laid end to end) says which steps get a
    reward. For a source that ``scores_states``: ``states`` ``(sum_i (T_i + 1), D)`` are the normalized
    feature rows of every chunk's states ``s_0..s_T`` and ``chosen`` ``(n_scored,)`` the row each scored
    step reaches (``chosen - 1`` is the state it left); both are None for an action measure.
    """

    module_id: Any
    module: Any  # the module's unwrapped SIPO RLModule
    episodes: Sequence[Any]  # the module's single-agent episode chunks, in batch order
    scored: np.ndarray
    states: Optional[torch.Tensor] = None
    chosen: Optional[torch.Tensor] = None


#: RLlib's learner pipeline appends ``"_<index in the batch>"`` to an episode id without ``"_"``
#: (``AddObservationsFromEpisodesToBatch``, "TODO (sven): resolve this hack"), so a chunk of the same episode
#: in the next batch can carry another suffix. Episode ids are uuid4 hex strings, which have no ``"_"``.
_LEARNER_ID_SUFFIX = re.compile(r"_\d+$")


def episode_key(episode_id: str) -> str:
    """The id an episode's chunks share across batches: its id without the learner pipeline's index suffix."""
    return _LEARNER_ID_SUFFIX.sub("", str(episode_id))


#: Reads one of a module's learner metrics, summed over learners (``SIPO._peek_learner``): key -> value.
Peek = Callable[[str], float]


class RewardSource:
    """The per-state (or per-action) intrinsic rewards of one measure against each archive.

    Class attributes, read by the learner, the connector and the driver:

    * ``measure``: the ``diversity_measure`` value that selects this source.
    * ``scores_states``: the source scores normalized states (False: it scores actions, CE), so the
      connector normalizes the features first.
    * ``takes_dual_step``: the driver's dual ascent (Eq. 6) updates the multipliers (False: the source
      sets them itself, DIPG).
    * ``trains_critics`` (may be set per instance): the learner trains WD critics on the scored states,
      so the connector writes ``FEATURES`` and ``SCORED_MASK`` into the batch.
    """

    measure: ClassVar[str] = ""
    scores_states: ClassVar[bool] = True
    takes_dual_step: ClassVar[bool] = True
    trains_critics: bool = False

    @classmethod
    def from_config(cls, config, *, archives, device) -> "RewardSource":
        """This source for a learner's ``SIPOConfig``, its archives and device."""
        raise NotImplementedError

    @classmethod
    def pbt_heads(cls, num_peers: int) -> int:
        """K, the intrinsic heads of a PBT member with ``num_peers`` other members: one per peer (a constraint
        against each), or 1 for a source with one objective over the whole population (DvD's ``log det K``)."""
        return num_peers

    @classmethod
    def uses_critics(cls, config) -> bool:
        """Whether the RLModule needs WD critics under ``config`` (the model config's ``MODEL_USE_WD``)."""
        return False

    @classmethod
    def driver(cls, config) -> Optional[Any]:
        """The source's driver-side companion for ``config``, or None (every source but DvD's).

        ``SIPO`` calls its ``before_iteration(algo)`` before and ``after_iteration(algo)`` after each
        training step, and keeps its ``get_state()`` in the algorithm's checkpoint (DvD: the bandit that
        chooses the diversity weight)."""
        return None

    def begin_batch(self) -> None:
        """Called once per learner batch, before any module's rewards."""

    def prepare_batch(self, batches: Dict[Any, SourceInput]) -> None:
        """Called once per learner batch after :meth:`begin_batch`, with every module's input (module id ->
        :class:`SourceInput`), before any module's :meth:`scored_rewards`: for a measure over the whole
        population of a batch (DvD's ``log det K``)."""

    def scored_rewards(self, batch: SourceInput) -> Optional[torch.Tensor]:
        """``(n_scored, K)`` rewards of the scored steps against every archive, or None (nothing scored)."""
        raise NotImplementedError

    def end_batch(self, rl_module, metrics) -> None:
        """Called once per learner batch, after every module's rewards (DIPG: the closest-archive choice)."""

    @classmethod
    def option_metrics(cls, peek: Peek, j: int, num_archives: int) -> Dict[str, float]:
        """Driver-side result metrics of archive ``j`` (1-based) this source adds, from the learners' sums."""
        return {}


class StateArchiveSource(RewardSource):
    """A state measure scored against each archive's normalized states, step by step (SIPO-RBF, SIPO-WD).

    Subclasses give :meth:`rewards_against`; :meth:`rewards_for_states` adds the one rule both share: an
    empty archive (PBT: a member without a scored state in this batch) scores 0.
    """

    def __init__(self, archives):
        #: The learner's ArchiveStates (or PBT's PeerStates), shared with the connector and the WD loss.
        self.archives = archives

    def scored_rewards(self, batch: SourceInput) -> Optional[torch.Tensor]:
        if not len(batch.chosen):
            return None
        scored_states = batch.states[batch.chosen]
        return self.rewards_for_states(scored_states, batch.states[batch.chosen - 1], batch.module_id, batch.module)

    def rewards_for_states(self, states: torch.Tensor, prev_states: torch.Tensor, module_id, module) -> torch.Tensor:
        """``(N, K)`` intrinsic rewards of normalized ``states`` (``prev_states``: the TD form of WD)."""
        archives = self.archives.normalized(module_id, module)
        empty = [len(a) == 0 for a in archives]
        if any(empty):
            rewards = self._no_grad_rewards(
                states, prev_states, module_id, module, [states if e else a for a, e in zip(archives, empty)]
            )
            rewards[:, torch.tensor(empty, device=rewards.device)] = 0.0
            return rewards
        return self._no_grad_rewards(states, prev_states, module_id, module, archives)

    def _no_grad_rewards(self, states, prev_states, module_id, module, archives) -> torch.Tensor:
        with torch.no_grad():
            return self.rewards_against(states, prev_states, module_id, module, archives)

    def rewards_against(self, states, prev_states, module_id, module, archives) -> torch.Tensor:
        """``(N, K)`` rewards of ``states`` against the normalized ``archives`` (one per column)."""
        raise NotImplementedError
