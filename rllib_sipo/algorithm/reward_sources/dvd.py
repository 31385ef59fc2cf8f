"""DvD's reward source (Parker-Holder et al. 2020; App. D.3): each episode's change of the population's ``log det K``.

``diversity_measure="dvd"`` runs under PBT (``pbt_members = M``: the M members are DvD's population,
:mod:`rllib_sipo.algorithm.joint_population`). Every learner batch holds episodes of every member;
:meth:`DvDSource.prepare_batch` sees all of them before any member is scored, and:

1. embeds each whole episode (:func:`~rllib_sipo.diversity.dvd.trajectory_embedding`, ``dvd_horizon``
   steps): ``dvd_embedding="actions"`` (App. D.3) uses the taken actions (one-hot for discrete
   actions, the action vector for continuous ones), ``"states"`` the normalized diversity features of
   the reached states ``s_1..s_H``. An episode split over several batches is embedded when its last
   chunk arrives (its earlier chunks' rows are kept by episode id); one whose start this learner did
   not see is not embedded and is paid 0;
2. member ``k``'s embedding ``Phi_k`` is the mean of its embedded episodes of the batch; members without
   one are left out of the population (fewer than 2 left: every reward is 0);
3. episode ``e`` of member ``k`` is paid, at its last step (``intrinsic_reward_at="episode_end"``),

       r_e = log det K(Phi with Phi_k := phi_e) - log det K(Phi),
       K_ij = exp(-||Phi_i - Phi_j||^2 / (2 sigma^2)),

   with ``sigma^2 = dvd_sigma2`` or the embedding's length (App. D.3) and a ``1e-6`` jitter on the
   diagonal (:mod:`rllib_sipo.diversity.dvd`: the reward's first-order term is the REINFORCE estimate of
   ``grad log det K``).

Each member has one intrinsic head (``num_archives = 1``, the population's diversity, not one per peer),
weighted in the advantage by ``alpha * w`` where ``w`` is the diversity weight the Thompson-sampling bandit
chose for the iteration (:class:`DvDWeight`, on the driver: DvD's arms ``dvd_arms``, Beta posteriors fed by
whether the population's mean episode return improved; no dual step, ``takes_dual_step = False``).

Multi-agent envs: each agent's trajectory is one sample of its member's behaviour (a member plays every
agent of its episodes), so ``Phi_k`` averages over agents too and which agent did what is not seen.

Learner metrics (``reduce="sum"``, under module ``sipo_population``): ``sipo_dvd_log_det_sum`` (the
batches' population ``log det K``) and ``sipo_dvd_batches``; the driver reports their ratio as
``result["sipo"]["dvd_log_det"]`` beside ``dvd_weight``, ``dvd_arm`` and ``dvd_feedback``.
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Optional

import numpy as np
import torch

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.reward_sources.base import RewardSource, SourceInput, episode_key
from rllib_sipo.diversity.dvd import (
    DVD_EMBEDDINGS,
    DVD_JITTER,
    ThompsonBandit,
    log_det_kernel,
    step_rows,
    substitution_rewards,
    trajectory_embedding,
)


def episode_max_steps(env) -> Optional[int]:
    """The env's time limit, where it says one: ``spec.max_episode_steps`` or a ``max_episode_steps``
    attribute (the package's envs), else None."""
    for candidate in (env, getattr(env, "unwrapped", None)):
        if candidate is None:
            continue
        spec = getattr(candidate, "spec", None)
        value = getattr(spec, "max_episode_steps", None) if spec is not None else None
        value = value if value is not None else getattr(candidate, "max_episode_steps", None)
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value > 0:
            return int(value)
    return None


def dvd_horizon(config) -> int:
    """``H`` of the embedding: ``dvd_horizon``, or the env's time limit (:func:`episode_max_steps`)."""
    if config.dvd_horizon is not None:
        return int(config.dvd_horizon)
    from rllib_sipo.algorithm.joint_population import make_inner_env, user_env

    env, env_config = user_env(config)
    inner = make_inner_env(env, env_config)
    try:
        steps = episode_max_steps(inner)
    finally:
        inner.close()
    if steps is None:
        raise ValueError(
            f"diversity_measure='dvd' embeds the first dvd_horizon steps of each episode, and dvd_horizon=None "
            f"asks the env for its time limit, which {env!r} does not give (no spec.max_episode_steps nor "
            "max_episode_steps attribute). Fix: set dvd_horizon, e.g. the env's episode length."
        )
    return steps


class DvDSource(RewardSource):
    """``diversity_measure="dvd"``: one intrinsic column per member, each ended episode's change of the population's ``log det K``."""

    measure = "dvd"
    takes_dual_step = False

    def __init__(self, *, horizon: int, embedding: str, sigma2: Optional[float], jitter: float = DVD_JITTER):
        if embedding not in DVD_EMBEDDINGS:
            raise ValueError(f"DvDSource: embedding={embedding!r} is not one of {list(DVD_EMBEDDINGS)}.")
        self.horizon = int(horizon)
        self.embedding = embedding
        #: The connector normalizes the features (and hands them over) only for the states embedding.
        self.scores_states = embedding == "states"
        self.sigma2 = sigma2
        self.jitter = jitter
        #: Episode key -> the step rows of its chunks seen so far (at most ``horizon``), until it ends.
        self._running: Dict[str, np.ndarray] = {}
        #: This batch's rewards of every module's scored steps, and the population's log det.
        self._rewards: Dict[Any, np.ndarray] = {}
        self._log_det: float = math.nan

    @classmethod
    def from_config(cls, config, *, archives, device) -> "DvDSource":
        return cls(horizon=dvd_horizon(config), embedding=config.dvd_embedding, sigma2=config.dvd_sigma2)

    @classmethod
    def pbt_heads(cls, num_peers: int) -> int:
        return 1  # one objective for the whole population, not one constraint per peer

    @classmethod
    def driver(cls, config) -> Optional["DvDWeight"]:
        return DvDWeight(config)

    def _chunk_rows(self, batch: SourceInput) -> List[np.ndarray]:
        """Per chunk of ``batch``, its ``(T, w)`` step rows (actions, or reached states' features)."""
        rows, offset = [], 0
        for chunk in batch.episodes:
            steps = len(chunk) - 1  # the artificial extra timestep is not a step
            if self.embedding == "actions":
                actions = np.asarray(chunk.get_actions(slice(0, steps)))
                rows.append(step_rows(actions, batch.module.action_space))
            else:
                states = batch.states[offset + 1 : offset + steps + 1]  # s_1..s_T of this chunk's s_0..s_T
                rows.append(states.detach().cpu().numpy().astype(np.float64))
            offset += steps + 1
        return rows

    def prepare_batch(self, batches: Dict[Any, SourceInput]) -> None:
        """Embeds every member's ended episodes, then pays each one its ``log det K`` change (module docstring)."""
        embeddings: Dict[Any, List[np.ndarray]] = {}
        where: Dict[Any, List[Optional[int]]] = {}  # per module, per ended chunk: its embedding's row or None
        seen = set()
        for module_id, batch in batches.items():
            ends = np.cumsum([len(c) - 1 for c in batch.episodes]) - 1
            own, rows_of = [], []
            for chunk, rows, last in zip(batch.episodes, self._chunk_rows(batch), ends):
                key = episode_key(chunk.id_) + f"/{chunk.agent_id}"
                seen.add(key)
                ended = len(chunk) > 1 and bool(batch.scored[last])
                if chunk.t_started == 0:
                    earlier = np.zeros((0, rows.shape[1]))
                else:
                    earlier = self._running.pop(key, None)
                if earlier is None:  # began before this learner saw it: not embeddable
                    if ended:
                        rows_of.append(None)
                    continue
                rows = np.concatenate([earlier, rows])[: self.horizon]
                if not ended:
                    self._running[key] = rows
                    continue
                rows_of.append(len(own))
                own.append(trajectory_embedding(rows, self.horizon))
            embeddings[module_id], where[module_id] = own, rows_of
        for stale in set(self._running) - seen:
            del self._running[stale]

        present = [mid for mid in batches if embeddings[mid]]
        self._rewards = {mid: np.zeros(len(where[mid])) for mid in batches}
        self._log_det = math.nan
        if len(present) < 2:
            return
        members = np.stack([np.mean(embeddings[mid], axis=0) for mid in present])
        sigma2 = self.sigma2 if self.sigma2 is not None else float(members.shape[1])
        self._log_det = log_det_kernel(members, sigma2, self.jitter)
        for k, mid in enumerate(present):
            paid = substitution_rewards(
                members, np.stack(embeddings[mid]), [k] * len(embeddings[mid]), sigma2, self.jitter
            )
            self._rewards[mid] = np.array([0.0 if row is None else paid[row] for row in where[mid]])

    def scored_rewards(self, batch: SourceInput) -> Optional[torch.Tensor]:
        """``(n_scored, 1)``: each ended chunk's reward at its last (scored) step."""
        if not batch.scored.any():
            return None
        rewards = self._rewards.get(batch.module_id)
        assert rewards is not None and len(rewards) == int(batch.scored.sum()), (
            "DvDSource scores the last step of every ended episode (intrinsic_reward_at='episode_end'), "
            "after prepare_batch saw the batch."
        )
        return torch.as_tensor(rewards, dtype=torch.float32).reshape(-1, 1)

    def end_batch(self, rl_module, metrics) -> None:
        if metrics is not None and math.isfinite(self._log_det):  # sums: they add up over learners
            metrics.log_value((C.DVD_MODULE, C.DVD_LOG_DET_SUM), self._log_det, reduce="sum")
            metrics.log_value((C.DVD_MODULE, C.DVD_BATCH_COUNT), 1, reduce="sum")


class DvDWeight:
    """The driver's side of DvD: the Thompson-sampling bandit over ``dvd_arms`` that sets each
    iteration's diversity weight ``w`` (every member's ``lambda_1``), fed back by the population's
    mean episode return of the iteration (:class:`~rllib_sipo.diversity.dvd.ThompsonBandit`).

    :meth:`before_iteration` chooses the arm and pushes ``w`` to every learner; :meth:`after_iteration`
    feeds the iteration's return back and logs ``dvd_weight``, ``dvd_arm``, ``dvd_feedback`` and
    ``dvd_log_det``. Its state (returns, feedback, the random generator) is part of the algorithm's
    checkpoint (``SIPO.get_state``), so a resumed run continues the same bandit.
    """

    def __init__(self, config):
        seed = config.seed if isinstance(config.seed, int) else None
        self.bandit = ThompsonBandit(arms=tuple(config.dvd_arms), seed=seed)

    def before_iteration(self, algo) -> None:
        self.bandit.choose()
        weight = self.bandit.weight
        algo.learner_group.foreach_learner(lambda learner: learner.set_all_lambdas([weight]))

    def after_iteration(self, algo) -> None:
        from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, EPISODE_RETURN_MEAN, LEARNER_RESULTS

        population_return = algo.metrics.peek((ENV_RUNNER_RESULTS, EPISODE_RETURN_MEAN), default=math.nan)
        feedback = self.bandit.observe(population_return)
        batches = algo.metrics.peek((LEARNER_RESULTS, C.DVD_MODULE, C.DVD_BATCH_COUNT), default=0)
        total = algo.metrics.peek((LEARNER_RESULTS, C.DVD_MODULE, C.DVD_LOG_DET_SUM), default=0.0)
        log_det = float(total) / float(batches) if batches else math.nan
        values = {
            C.DVD_WEIGHT: self.bandit.weight,
            C.DVD_ARM: float(self.bandit.arm),
            C.DVD_FEEDBACK: math.nan if feedback is None else feedback,
            C.DVD_LOG_DET: float(log_det),
        }
        for name, value in values.items():
            algo.metrics.log_value((C.RESULTS_KEY, name), value, window=1)

    def get_state(self) -> Dict[str, Any]:
        return self.bandit.get_state()

    def set_state(self, state: Dict[str, Any]) -> None:
        self.bandit.set_state(state)
