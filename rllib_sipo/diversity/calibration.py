"""``delta="auto"`` and ``alpha="auto"``: the constraint's scale from data (paper App. B.6, issue 15).

App. B.6 sets ``delta = c1 * D(pi_0, pi_1)`` from two *unconstrained* runs, with ``c1`` in 1.2-1.4:
the diversity that "the same strategy again" reaches, plus a margin. That needs two extra runs, and
misleads when those runs happen to find different strategies (then ``D(pi_0, pi_1)`` already is the
"different strategy" level). This module measures the same-strategy level from *one* archive:

* **Self-spread** (:func:`self_spread`): every archived episode's ``D`` against the rest of its own
  archive. For SIPO-RBF (:func:`rbf_leave_one_out`) the rest is the archive minus that episode
  (leave one episode out), so each value is exactly what the training-time ``D_j`` would be for a
  policy that repeats the archived policy's episodes. For SIPO-WD there is no closed form: a critic
  with SIPO's architecture, weight clip and optimizer is trained to tell one half of the archive's
  episodes from the other half (:func:`wd_split_half`, twice, so every episode is scored once by a
  critic it was not the reference of). Its gap is the level a critic reaches between two samples of
  one strategy: what the training-time ``D_j`` of a repeated strategy looks like.
  Whether other archives differ never enters: the level comes from one policy's own episodes.
* **Threshold** (:func:`threshold_from_level`): App. B.6's ``c1`` applied to the self-level ``m``
  (the mean over episodes, the expected ``D_j`` of a policy repeating the strategy), in the direction
  of "more diverse": ``delta = c1 * m`` for measures with ``D >= 0`` (log-form RBF, WD) and
  ``delta = m / c1`` for the paper's RBF form (``D <= 0``: ``-D`` is a mean kernel similarity, and the
  threshold asks for ``c1`` times less of it).
* **Scale** (:func:`alpha_from_balance`): App. B.6's balance ``max J = alpha * c2 * multiplier_max * gap``
  (``c2`` 0.8-1.0), with the task side estimated from policy 1's training. App. B.6 balances the
  largest intrinsic term, ``gap = |delta|``; ``auto`` balances what a policy gains by leaving the
  strategy it repeats for one at the threshold, ``gap = |delta - level|``, since that gain is what
  pays a new strategy's task cost. ``D`` is an episode's intrinsic return in both aggregates (the
  ``"mean"`` aggregate divides each reward by the episode's length), so ``alpha * multiplier_max * gap``
  is in the units of the episode objective.

Pure torch/numpy, no Ray; features must already be normalized the way training normalizes them.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

from rllib_sipo.diversity.checks import check_positive
from rllib_sipo.diversity.episode_diversity import aggregate_episode, check_aggregate
from rllib_sipo.diversity.rbf import RBF_REWARD_FORMS, rbf_intrinsic_reward
from rllib_sipo.diversity.wasserstein import (
    WD_CRITIC_HIDDEN,
    WD_REWARD_FORMS,
    WD_WEIGHT_CLIP,
    WassersteinCritic,
    clip_critic_weights_,
    wasserstein_critic_loss,
)
from rllib_sipo.diversity.wasserstein_exact import WD_ESTIMATORS, KantorovichPotential

#: The value of ``delta`` / ``alpha`` that asks the population driver to calibrate it after policy 1.
AUTO = "auto"
#: App. B.6: "c1 = 1.2 or 1.4 are universal proper solutions"; the middle of that range.
DEFAULT_C1 = 1.3
#: App. B.6: "we set c2 = 0.8 ~ 1.0"; the middle of that range.
DEFAULT_C2 = 0.9
#: ``c2`` under ``diversity_aggregate="excess"`` (survival tasks): at the full multiplier, repeating the archived
#: strategy costs ``alpha * multiplier_max * gap`` per step, half the task's reward per step ``J_range / T``, so
#: failing early never pays while a strategy at the threshold earns that half back. With App. B.6's 0.9 the
#: cost per step exceeded the task's (CartPole: 1.3 against 1) and policy 2 dropped the pole within 10 steps;
#: with 2 it held the cart on the other side for 500 steps (docs/results/own_envs.md).
EXCESS_C2 = 2.0
#: Under ``diversity_aggregate="excess"``, the lowest per-step intrinsic reward a measure's form can pay (a state
#: on top of every archived state), which ``alpha: auto`` balances against instead of the self-level: paper
#: RBF (Eq. 7) ``r = -mean_x K(s, x) >= -1``, log RBF ``r = -log mean_x K(s, x) >= 0``. A policy that
#: balances the pole more tightly than the archive did scores below the archive's own level (CartPole seed 1:
#: ``D`` -0.80 against a level of -0.65), so the cost per step reached twice the gap that the self-level
#: balance priced, as much as the task's reward per step, and policy 2 learned to drop the pole
#: (docs/results/own_envs.md). Measured from the lowest value, no policy pays more than the balance says.
LOWEST_PER_STEP_D = {("rbf", "paper"): -1.0, ("rbf", "log"): 0.0}
#: SIPO-WD's novelty has no upper bound: ``alpha: auto`` balances the task against the gap from the
#: same-strategy level to the ``D`` of a policy that parks on the corner of the feature box farthest from
#: the archive (:func:`parked_at_corners`), the most a policy can earn without the task. Balanced against
#: the gap to ``delta`` instead (0.002 on MiniGrid-Empty-8x8), ``alpha`` was 138-237 and every policy 3
#: parked in a corner and never reached the goal (``D`` 0.009, four times ``delta``); from the corner
#: (0.006) it is 57-73 (docs/results/own_envs.md). At most this many corners are tried (sampled beyond).
MAX_PARKED_CORNERS = 64
#: Critic updates for the WD split-half estimate (RMSprop at SIPO's wd_critic_lr; see wd_split_half).
DEFAULT_WD_CRITIC_STEPS = 2000
DEFAULT_WD_CRITIC_LR = 1e-4
#: Log-form SIPO-RBF: the smallest per-state ``delta`` that ``delta: auto`` chooses, ``-log K`` of a state two
#: kernel widths (2 sigma) from every archived state: ``-log exp(-(2 sigma)^2 / (2 sigma^2)) = 2``. The
#: self-spread of a converged policy's end states can be ~0.01 (they all end on one spot), and 1.3 times
#: that is met by ending a fraction of a kernel width away from the same spot: the same strategy. The
#: kernel width is what SIPO-RBF calls "different" (Eq. 7), so the threshold asks for at least two.
RBF_LOG_DELTA_FLOOR = 2.0
#: SIPO-WD's floor, in the same unit: ``delta: auto`` is at least the ``D`` that SIPO's critic reaches between
#: archive 1 and a copy of it displaced by this many RBF kernel widths (:func:`displaced_copy`). A critic has
#: no length scale of its own (weight clipping fixes its units), so the distance that the RBF floor calls
#: "different" is converted into the critic's units by training the critic on it.
FLOOR_KERNEL_WIDTHS = 2.0
#: alpha="auto" refuses a threshold closer than this share of |delta| to the same-strategy level (alpha_from_balance).
MIN_GAP_FRACTION = 0.05
#: Orientation of D per measure and form: +1 when D >= 0 (more diverse = larger), -1 when D <= 0.
ORIENTATION_POSITIVE, ORIENTATION_NEGATIVE = 1, -1

RULE_TEXT = (
    "delta = c1 x (mean self-spread) for D >= 0 (log-form RBF per-state D: at least 2, two kernel widths; WD: "
    "at least D (under wd_estimator's critic or exact potential) between archive 1 and its copy displaced by two kernel widths), "
    "(mean self-spread) / c1 for D <= 0 (App. B.6 with the same-strategy level measured from the archive's own "
    "episodes); alpha = J_range / (c2 x multiplier_max x |delta - level|), level = the mean self-spread "
    "(SIPO-WD: |D of a policy parked on the feature box's corner farthest from archive 1 - level|; "
    "under the excess aggregate: the form's lowest per-step D, -1 for the paper RBF, 0 for the log form, with "
    "c2 = 2 and the gap paid on each of archive 1's mean episode length of steps), J_range = policy 1's best mean return minus its first, or its best where it never rose (App. B.6 balance)"
)


def parked_at_corners(
    feature_dim: int, state_stack: int, *, low: np.ndarray, high: np.ndarray, length: int, seed: int = 0
) -> List[np.ndarray]:
    """Episodes of ``length`` identical rows, one per corner of the box ``[low, high]`` of the per-state
    features (each row the corner repeated ``state_stack`` times, as a policy that stays on one spot is
    stacked); at most :data:`MAX_PARKED_CORNERS` corners, a seeded sample of them beyond that."""
    if feature_dim % state_stack:
        raise ValueError(f"feature_dim={feature_dim} is not a multiple of state_stack={state_stack}.")
    low, high = (np.asarray(b, dtype=np.float64).reshape(state_stack, -1)[-1] for b in (low, high))
    base = feature_dim // state_stack
    if 2**base <= MAX_PARKED_CORNERS:
        picks = np.array(list(itertools.product((0, 1), repeat=base)), dtype=bool)
    else:
        picks = np.random.default_rng(seed).integers(0, 2, size=(MAX_PARKED_CORNERS, base)).astype(bool)
    corners = np.where(picks, high, low)
    return [np.tile(np.tile(corner, state_stack), (int(length), 1)) for corner in corners]


def lowest_per_step_diversity(diversity_measure: str, rbf_reward_form: str = "log") -> Optional[float]:
    """:data:`LOWEST_PER_STEP_D` of a measure's form; None where the form has no lower bound (WD)."""
    return LOWEST_PER_STEP_D.get((diversity_measure, rbf_reward_form))


def measure_orientation(diversity_measure: str, rbf_reward_form: str = "log") -> int:
    """+1 if the measure's ``D`` is >= 0 and grows with diversity, -1 if ``D <= 0`` (paper RBF form)."""
    if diversity_measure == "rbf":
        if rbf_reward_form not in RBF_REWARD_FORMS:
            raise ValueError(f"rbf_reward_form={rbf_reward_form!r}; choose one of {RBF_REWARD_FORMS}.")
        return ORIENTATION_NEGATIVE if rbf_reward_form == "paper" else ORIENTATION_POSITIVE
    if diversity_measure == "wd":
        return ORIENTATION_POSITIVE
    raise ValueError(f"diversity_measure={diversity_measure!r}; choose 'rbf' or 'wd'.")


@dataclass
class SelfSpread:
    """The ``D`` of each archived episode against the rest of its archive ("the same strategy again")."""

    values: np.ndarray  # (n_episodes,)
    aggregate: str
    measure: str

    @property
    def mean(self) -> float:
        return float(np.nanmean(self.values))

    @property
    def std(self) -> float:
        return float(np.nanstd(self.values))

    def summary(self) -> Dict[str, float]:
        v = self.values[np.isfinite(self.values)]
        return {
            "episodes": int(len(v)),
            "mean": float(v.mean()),
            "std": float(v.std()),
            "min": float(v.min()),
            "max": float(v.max()),
        }


def _check_episodes(episodes: Sequence[np.ndarray], minimum: int) -> List[np.ndarray]:
    out = [np.asarray(e, dtype=np.float32) for e in episodes]
    out = [e for e in out if len(e)]
    if len(out) < minimum:
        raise ValueError(
            f"the self-spread needs at least {minimum} non-empty archived episodes, got {len(out)}; "
            "collect more archive episodes (archive_episodes, e.g. 20)."
        )
    dims = {e.shape[1] if e.ndim == 2 else None for e in out}
    if len(dims) != 1 or None in dims:
        raise ValueError(
            f"archived episodes must be 2-D (T, D) with one feature width, got widths {sorted(map(str, dims))}."
        )
    return out


def rbf_leave_one_out(
    episodes: Sequence[np.ndarray],
    *,
    sigma2: float,
    form: str,
    aggregate: str,
    horizon: float = 1.0,
) -> SelfSpread:
    """SIPO-RBF self-spread: each episode's ``D`` (Eq. 7 rewards, aggregated) against all *other* episodes.

    ``episodes``: the archive's normalized feature rows, one ``(T_e, D)`` array per episode (>= 2).
    """
    check_aggregate(aggregate)
    eps = _check_episodes(episodes, 2)
    values = np.empty(len(eps))
    for i, episode in enumerate(eps):
        rest = np.concatenate([e for k, e in enumerate(eps) if k != i])
        rewards = rbf_intrinsic_reward(
            torch.from_numpy(episode).double(),
            torch.from_numpy(rest).double(),
            sigma2=sigma2,
            form=form,
            horizon=horizon,
        )
        values[i] = aggregate_episode(rewards.numpy(), aggregate)
    return SelfSpread(values, aggregate, "rbf")


def train_critic(
    current: torch.Tensor, reference: torch.Tensor, *, steps, lr, clip, hidden, batch_size, generator, seed: int = 0
):
    """A :class:`WassersteinCritic` trained as SIPO trains its critics (Alg. 1 lines 25-26): RMSprop on
    ``mean f(current) - mean f(reference)`` over ``steps`` random minibatches, weights clipped after each.
    Initialized from ``seed`` without touching torch's global random state."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        critic = WassersteinCritic(current.shape[1], hidden).double()
    clip_critic_weights_(critic, clip)
    optimizer = torch.optim.RMSprop(critic.parameters(), lr=lr)
    for _ in range(steps):
        a = current[torch.randint(len(current), (batch_size,), generator=generator)]
        b = reference[torch.randint(len(reference), (batch_size,), generator=generator)]
        optimizer.zero_grad()
        wasserstein_critic_loss(critic, a, b).backward()
        optimizer.step()
        clip_critic_weights_(critic, clip)
    return critic


def fit_potential(
    current: torch.Tensor,
    reference: torch.Tensor,
    *,
    estimator: str = "critic",
    steps: int = DEFAULT_WD_CRITIC_STEPS,
    lr: float = DEFAULT_WD_CRITIC_LR,
    clip: float = WD_WEIGHT_CLIP,
    hidden: Sequence[int] = WD_CRITIC_HIDDEN,
    batch_size: int = 256,
    generator: Optional[torch.Generator] = None,
    seed: int = 0,
):
    """The potential ``f`` SIPO-WD would reward ``current`` with against ``reference``, and ``mean f(reference)``.

    ``estimator="critic"``: :func:`train_critic` (the other arguments are its settings);
    ``"exact"``: the optimal-transport potential (:class:`KantorovichPotential`), which needs none of them.
    Returns ``(f, reference_mean)`` with ``f`` mapping float64 states ``(n, d)`` to scores ``(n,)``.
    """
    if estimator not in WD_ESTIMATORS:
        raise ValueError(f"estimator={estimator!r}; choose one of {WD_ESTIMATORS}.")
    if estimator == "exact":
        potential = KantorovichPotential(current, reference)
        return potential, potential.archive_mean
    if generator is None:
        generator = torch.Generator().manual_seed(seed)
    critic = train_critic(
        current,
        reference,
        steps=steps,
        lr=lr,
        clip=clip,
        hidden=tuple(hidden),
        batch_size=batch_size,
        generator=generator,
        seed=seed,
    )
    with torch.no_grad():
        return critic, float(critic(reference).mean())


def wd_split_half(
    episodes: Sequence[np.ndarray],
    *,
    form: str,
    aggregate: str,
    horizon: float = 1.0,
    estimator: str = "critic",
    seed: int = 0,
    **critic_settings,
) -> SelfSpread:
    """SIPO-WD self-spread: per episode, the Eq. 8 ``D`` under a critic trained to separate its half from the other.

    The episodes are split at random into halves A and B (>= 2 episodes each needs >= 4 episodes;
    with 2-3 the smaller half has one). A critic with SIPO's architecture, weight clip and RMSprop
    (Alg. 1 lines 25-26) is trained for ``steps`` minibatches with A as the "current policy" and B as
    the archive; every episode of A is then scored by it against B (``form="paper"``:
    ``f(s) - mean f(B)``; ``form="td"``: ``f(s_{t+1}) - f(s_t)`` within the episode), and the roles
    are swapped for B. Training on the very states it scores is what SIPO's critic does too, so the
    result includes the critic's fit to sampling noise: the level two samples of one strategy reach.
    ``critic_settings`` are :func:`fit_potential`'s critic arguments (``steps``, ``lr``, ``clip``,
    ``hidden``, ``batch_size``; its defaults where absent). ``estimator="exact"`` uses the exact potential
    between the halves instead of a critic (the critic settings are then unused).
    """
    check_aggregate(aggregate)
    if form not in WD_REWARD_FORMS:
        raise ValueError(f"form={form!r}; choose one of {WD_REWARD_FORMS}.")
    check_positive(horizon, "horizon", "pass the episode horizon H of Eq. 8 (or 1.0).")
    eps = _check_episodes(episodes, 2)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(eps))
    halves = [order[: len(eps) // 2], order[len(eps) // 2 :]]
    generator = torch.Generator().manual_seed(seed)
    values = np.full(len(eps), np.nan)
    for own, other in (halves, halves[::-1]):
        current = torch.from_numpy(np.concatenate([eps[i] for i in own])).double()
        reference = torch.from_numpy(np.concatenate([eps[i] for i in other])).double()
        critic, reference_mean = fit_potential(
            current,
            reference,
            estimator=estimator,
            generator=generator,
            **critic_settings,
        )
        with torch.no_grad():
            for i in own:
                scores = critic(torch.from_numpy(eps[i]).double()).numpy()
                rewards = (scores - reference_mean) / horizon if form == "paper" else np.diff(scores)
                values[i] = aggregate_episode(rewards, aggregate)
    return SelfSpread(values, aggregate, "wd")


def displaced_copy(episodes: Sequence[np.ndarray], distance: float, *, seed: int = 0) -> List[np.ndarray]:
    """The episodes with every state moved by ``distance`` along one direction (seeded, uniform on the sphere).

    The Wasserstein-1 distance between a state distribution and its translate is the translation's
    length whatever the distribution, so this copy is "a strategy ``distance`` away" for any archive,
    including one whose states all sit on one spot (where the self-spread is ~0).
    """
    check_positive(distance, "distance", "pass a displacement length in feature units, e.g. 2 kernel widths.")
    eps = [np.asarray(e, dtype=np.float64) for e in episodes if len(e)]
    if not eps:
        raise ValueError("displaced_copy needs at least one non-empty episode.")
    direction = np.random.default_rng(seed).standard_normal(eps[0].shape[1])
    direction *= distance / np.linalg.norm(direction)
    return [e + direction for e in eps]


def threshold_from_level(
    level: float, orientation: int, c1: float = DEFAULT_C1, *, floor: Optional[float] = None
) -> float:
    """App. B.6's ``delta = c1 * level``, applied in the direction of more diversity (see the module docstring).

    ``floor`` (``D >= 0`` measures only): the threshold is at least this, e.g. :data:`RBF_LOG_DELTA_FLOOR`
    for the log-form RBF's per-state ``D``.
    """
    if floor is not None and orientation != ORIENTATION_POSITIVE:
        raise ValueError(f"floor={floor!r} applies to a measure whose D is >= 0 (orientation +1), not {orientation}.")
    check_positive(c1, "c1", "pass App. B.6's margin, e.g. c1=1.3 (1.2-1.4).")
    if c1 < 1.0:
        raise ValueError(f"c1={c1!r} must be >= 1: a threshold below the same-strategy level is met by repeating it.")
    if not math.isfinite(level):
        raise ValueError(f"the self-spread level is {level!r}; the archive gave no finite episode diversity.")
    if orientation == ORIENTATION_POSITIVE:
        if level <= 0:
            raise ValueError(
                f"the same-strategy level is {level:.4g} <= 0 for a measure whose D is >= 0; no multiple of it is a "
                "useful threshold. Check the features (constant features give no diversity) or set delta by hand."
            )
        return c1 * level if floor is None else max(c1 * level, float(floor))
    if orientation == ORIENTATION_NEGATIVE:
        if level >= 0:
            raise ValueError(
                f"the same-strategy level is {level:.4g} >= 0 for the paper RBF form (D <= 0); the archive's own "
                "episodes share no states. Check sigma^2 and the features, or set delta by hand."
            )
        return level / c1
    raise ValueError(f"orientation={orientation!r}; pass +1 (D >= 0) or -1 (D <= 0).")


def task_return_range(returns: Sequence[float]) -> float:
    """``max J - J(first iteration)`` of policy 1's per-iteration mean returns (NaNs ignored).

    App. B.6 balances ``max J``; measured from the first (random) policy's return instead of from 0,
    so a constant added to every reward (e.g. a negative per-step cost) does not change ``alpha``.
    Where the first iteration already earns the best return (a success reward that random exploration
    collects in every finished episode, as on ``Navigation2D``), there is no rise to measure and the
    paper's literal ``max J`` is used; a return that never rose and is never positive is an error.
    """
    values = np.asarray([r for r in returns if r is not None], dtype=np.float64)
    values = values[np.isfinite(values)]
    if len(values) == 0:
        raise ValueError("policy 1 has no finite episode return; alpha='auto' needs its training returns.")
    span = float(values.max() - values[0])
    if span > 0:
        return span
    if values.max() > 0:
        return float(values.max())
    raise ValueError(
        f"policy 1's return never rose above its first value ({values[0]:.4g}) and never was positive; it learned "
        "nothing to balance against. Train it longer or set alpha by hand."
    )


def alpha_from_balance(
    task_return: float,
    delta: float,
    multiplier_max: float,
    *,
    c2: float = DEFAULT_C2,
    level: Optional[float] = None,
    steps_per_episode: float = 1.0,
) -> float:
    """App. B.6's balance, ``task_return = alpha * c2 * multiplier_max * gap``: the ``alpha`` that solves it.

    ``steps_per_episode``: how many steps pay ``D``'s per-step gap in one episode. 1 where an episode's
    intrinsic return is ``D`` itself (``"sum"``; ``"mean"``'s ``r_t / T``); the archived episodes' mean
    length under ``"excess"``, which pays every step ``r_t - delta`` (a gap per step, ``T`` of them).

    ``level=None``: App. B.6 literally, ``gap = |delta|``, the largest intrinsic term at the threshold.
    With ``level`` (the same-strategy ``D``, the self-spread mean): ``gap = |delta - level|``, the intrinsic
    term a policy *gains* by leaving the strategy it repeats for one at the threshold. That gain is what
    has to pay a new strategy's task cost; ``|delta|`` overstates it by ``|delta| / gap`` (about 4x for
    ``c1 = 1.3``), and on a maze whose routes share start and goal the literal rule left the constraint
    active and the policy on the archived route (docs/results/own_envs.md).
    """
    check_positive(task_return, "task_return", "pass max J - J(first iteration) of policy 1 (> 0).")
    check_positive(abs(delta) if isinstance(delta, (int, float)) else delta, "|delta|", "pass a non-zero delta.")
    check_positive(multiplier_max, "multiplier_max", "pass the multiplier bound (> 0).")
    check_positive(c2, "c2", "pass App. B.6's c2, e.g. 0.9 (0.8-1.0).")
    gap = abs(delta) if level is None else abs(float(delta) - float(level))
    if gap <= MIN_GAP_FRACTION * abs(delta):
        raise ValueError(
            f"delta={delta:.4g} is within {MIN_GAP_FRACTION:.0%} of the same-strategy level {level:.4g}: repeating "
            "policy 1's strategy already (nearly) meets it, so no alpha balances a new strategy's cost. Fix: set "
            "delta further from that level (or delta: auto), or set alpha by hand."
        )
    return float(task_return / (c2 * multiplier_max * gap * steps_per_episode))


@dataclass
class Calibration:
    """The chosen ``delta`` (and ``alpha``), their inputs and the rule: printed, stored in the manifest."""

    delta: float
    level: float
    spread: Dict[str, float]
    c1: float
    orientation: int
    aggregate: str
    measure: str
    alpha: Optional[float] = None
    task_return: Optional[float] = None
    c2: Optional[float] = None
    multiplier_max: Optional[float] = None
    floor: Optional[float] = None
    #: The ``D`` whose distance to ``delta`` ``alpha`` balances: ``level``, or under ``excess`` the form's
    #: lowest per-step value (:data:`LOWEST_PER_STEP_D`).
    balance_level: Optional[float] = None
    #: The ``D`` it is measured to: ``delta``, or for SIPO-WD the parked-in-the-farthest-corner ``D``.
    balance_to: Optional[float] = None
    rule: str = RULE_TEXT

    def to_dict(self) -> Dict:
        return dataclasses.asdict(self)

    def describe(self) -> str:
        text = (
            f"delta={self.delta:.4g} from the {self.measure.upper()} self-spread of archive 1 "
            f"({self.spread['episodes']} episodes, {self.aggregate} D: mean {self.spread['mean']:.4g}, "
            f"std {self.spread['std']:.3g}, range [{self.spread['min']:.4g}, {self.spread['max']:.4g}]), c1={self.c1}"
        )
        if self.floor is not None:
            what = "the critic's D of archive 1 moved by" if self.measure == "wd" else "a state"
            text += f", at least {self.floor:.4g} ({what} two RBF kernel widths from the archive)"
        if self.alpha is not None:
            text += (
                f"; alpha={self.alpha:.4g} from J_range={self.task_return:.4g}, c2={self.c2}, "
                f"multiplier_max={self.multiplier_max}, {self._gap_text()}"
            )
        return text

    def _gap_text(self) -> str:
        to, level = self.balance_to, self.balance_level
        if to is not None and to != self.delta:
            return f"|D parked in the farthest corner {to:.4g} - level|={abs(to - self.level):.4g}"
        if level is None or level == self.level:
            return f"|delta - level|={abs(self.delta - self.level):.4g}"
        return f"|delta - lowest per-step D {level:.4g}|={abs(self.delta - level):.4g}"


def balance_ends(
    delta: float,
    level: float,
    orientation: int,
    *,
    balance_level: Optional[float] = None,
    balance_to: Optional[float] = None,
) -> Tuple[float, float]:
    """The two ``D`` values whose gap ``alpha: auto`` balances against the task: from ``balance_level``
    (default: the self-level) to ``balance_to`` (default: ``delta``; a ``balance_to`` on the near side of
    ``delta`` is raised to it, so a far point can only lower ``alpha``)."""
    start = float(level) if balance_level is None else float(balance_level)
    far_side = balance_to is not None and orientation * (float(balance_to) - delta) > 0
    return start, float(balance_to) if far_side else float(delta)


def calibrate(
    spread: SelfSpread,
    *,
    orientation: int,
    c1: float = DEFAULT_C1,
    task_returns: Optional[Sequence[float]] = None,
    multiplier_max: Optional[float] = None,
    c2: float = DEFAULT_C2,
    delta: Optional[float] = None,
    floor: Optional[float] = None,
    steps_per_episode: float = 1.0,
    balance_level: Optional[float] = None,
    balance_to: Optional[float] = None,
) -> Calibration:
    """``delta`` from a self-spread and, with ``task_returns`` and ``multiplier_max``, ``alpha`` (App. B.6).

    A given ``delta`` (the user's own, with ``alpha="auto"`` only) is kept and used for ``alpha``.
    ``floor``: see :func:`threshold_from_level` (not applied to a given ``delta``).
    ``balance_level``: the ``D`` the balance's gap is measured from (default: the self-level ``spread.mean``);
    ``balance_to``: the ``D`` it is measured to (default: ``delta``; a value on the near side of ``delta`` is
    raised to it).
    """
    chosen = delta is None
    delta = threshold_from_level(spread.mean, orientation, c1, floor=floor) if chosen else float(delta)
    result = Calibration(
        delta=delta,
        level=spread.mean,
        spread=spread.summary(),
        c1=c1,
        orientation=orientation,
        aggregate=spread.aggregate,
        measure=spread.measure,
        floor=float(floor) if chosen and floor is not None else None,
    )
    if task_returns is not None:
        if multiplier_max is None:
            raise ValueError("alpha='auto' needs multiplier_max (the multiplier bound) beside policy 1's returns.")
        result.task_return = task_return_range(task_returns)
        result.balance_level, result.balance_to = balance_ends(
            delta, spread.mean, orientation, balance_level=balance_level, balance_to=balance_to
        )
        result.alpha = alpha_from_balance(
            result.task_return,
            result.balance_to,
            multiplier_max,
            c2=c2,
            level=result.balance_level,
            steps_per_episode=steps_per_episode,
        )
        result.c2, result.multiplier_max = c2, multiplier_max
    return result
