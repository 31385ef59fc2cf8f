"""Calibrating the constraint from a population's archives: ``delta="auto"``, ``alpha="auto"``, ``rllib-sipo calibrate``.

The math lives in :mod:`rllib_sipo.diversity.calibration`; this module feeds it the archives exactly
as training sees them: the population's diversity measure, reward form, features (already stacked
in the archive), min-max normalization with bounds from the archives, ``rbf_sigma2`` from
``rbf_variance_per_dim`` x stacked feature dim, the start-of-episode cut, episode-end scoring, and the
per-episode aggregate (:mod:`rllib_sipo.diversity.episode_diversity`).

* :func:`auto_calibration`: after policy 1, the ``delta`` (and ``alpha``) the rest of the population uses.
* :func:`diversity_report`: the ``D`` matrix between archives, each archive's self-spread and
  threshold, and a verdict per pair (rendered by :mod:`rllib_sipo.population.calibration_report`
  for ``rllib-sipo calibrate RUN_DIR``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch

from rllib_sipo.archives.format import read_archive
from rllib_sipo.diversity.calibration import (
    AUTO,
    DEFAULT_C1,
    DEFAULT_C2,
    DEFAULT_WD_CRITIC_STEPS,
    EXCESS_C2,
    FLOOR_KERNEL_WIDTHS,
    RBF_LOG_DELTA_FLOOR,
    Calibration,
    SelfSpread,
    calibrate,
    displaced_copy,
    fit_potential,
    lowest_per_step_diversity,
    measure_orientation,
    parked_at_corners,
    rbf_leave_one_out,
    threshold_from_level,
    wd_split_half,
)
from rllib_sipo.diversity.episode_diversity import PER_STEP_AGGREGATES, aggregate_episode, episode_start_mask
from rllib_sipo.diversity.features import minmax_bounds, minmax_normalize
from rllib_sipo.diversity.rbf import rbf_intrinsic_reward, rbf_sigma2
from rllib_sipo.population.manifest import CALIBRATION as MANIFEST_CALIBRATION

#: What ``delta: auto`` sets for every one of these settings the config leaves out (a value the user writes
#: wins): the settings with which SIPO found other strategies on tasks nobody tuned (the guide's "What
#: ``delta: auto`` decides", benchmarks/own_envs.py). ``alpha`` is chosen with ``delta`` after policy 1 (App.
#: B.6's balance); the dual step is a share of ``delta`` (a deficit of one ``delta`` moves ``lambda_j`` by
#: ``multiplier_lr``), so its speed does not depend on the measure's units.
AUTO_DEFAULTS = {
    "alpha": AUTO,
    "multiplier_lr_scale": "delta",
    "multiplier_lr": 0.5,
    # A met constraint's multiplier falls 10x slower than an unmet one's rises: with Eq. 6's symmetric step,
    # policy 2 of the two-route grid (tests/two_route_grid.py) took a detour, met delta, lost its multiplier
    # within a few iterations and went back to the archived route (docs/results/own_envs.md).
    "multiplier_decrease_scale": 0.1,
}
#: Per measure, what ``auto`` adds for every-step scoring (not with ``intrinsic_reward_at: episode_end``, one
#: scored state per episode):
#:
#: - SIPO-RBF: the paper's form (Eq. 7, ``r = -mean K(s, x) <= 0``) summed over the episode. Only the steps a
#:   policy spends near archived states cost, so a route that shares start and goal with the archived one
#:   but leaves it in between gains, wandering or parking far away gains nothing more than that, and
#:   reaching the goal sooner never costs diversity. The log form's novelty (``>= 0``, growing with the
#:   squared distance) pays a policy for staying away from the goal instead (docs/results/own_envs.md).
#:   The sum is policy 1's value; after it, :func:`aggregate_for_endings` keeps it where archive 1's
#:   episodes end by themselves at a goal and takes the excess where running to the time limit is the task.
#: - SIPO-WD: ``D_j`` is the mean intrinsic reward per step, so a policy cannot meet the threshold by
#:   wandering longer (the WD reward is a positive novelty too).
AUTO_MEASURE_DEFAULTS = {
    "rbf": {"rbf_reward_form": "paper", "diversity_aggregate": "sum"},
    "wd": {"diversity_aggregate": "mean"},
}


#: The setting ``delta: auto`` chooses from archive 1 itself for SIPO-RBF's every-step scoring, where the
#: config leaves it out (:func:`aggregate_for_endings`); policy 1, which has no archive, keeps the default.
AGGREGATE_SETTING = "diversity_aggregate"


def auto_default_values() -> Dict[str, Any]:
    """Every setting ``delta: auto`` may fill in: its value, or ``{measure: value}`` where it depends on the
    measure (:data:`AUTO_MEASURE_DEFAULTS`, every-step scoring only). Read by the configuration reference."""
    values: Dict[str, Any] = dict(AUTO_DEFAULTS)
    for measure, defaults in AUTO_MEASURE_DEFAULTS.items():
        for name, value in defaults.items():
            values.setdefault(name, {})[measure] = value
    values[AGGREGATE_SETTING]["rbf"] = ("sum", "excess")  # policy 1's default, then aggregate_for_endings
    return values


SAME, CLOSE, DIFFERENT = "same strategy", "close", "different"
#: Manifest key of the chosen values (written once after policy 1, read on every resume).
CALIBRATION = MANIFEST_CALIBRATION
CALIBRATION_AUTO = "auto"  # which settings were "auto"
CALIBRATION_ARCHIVE = "archive"
EVENT_CALIBRATED = "calibrated"
#: Tune's per-trial result log, and the return it holds (RLlib's key).
RESULT_FILE = "result.json"
RETURN_GROUP, RETURN_NAME = "env_runners", "episode_return_mean"


@dataclass
class MeasureSettings:
    """The settings that decide how ``D`` is measured, read off a ``SIPOConfig`` (or anything with its attributes)."""

    diversity_measure: str
    rbf_reward_form: str
    wd_reward_form: str
    rbf_sigma2: Optional[float]
    rbf_variance_per_dim: float
    diversity_aggregate: str
    intrinsic_reward_horizon: float
    intrinsic_reward_at: str
    feature_normalization: str
    feature_bounds: Optional[Any]
    archive_start_fraction: float
    wd_critic_lr: float
    wd_clip: float
    wd_critic_hidden: Sequence[int]
    wd_estimator: str = "critic"
    seed: int = 0
    extra: Dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_config(cls, config) -> "MeasureSettings":
        names = [f for f in cls.__dataclass_fields__ if f not in ("seed", "extra")]
        values = {name: getattr(config, name) for name in names}
        return cls(**values, seed=int(getattr(config, "seed", None) or 0))

    @property
    def orientation(self) -> int:
        return measure_orientation(self.diversity_measure, self.rbf_reward_form)

    @property
    def form(self) -> str:
        return self.rbf_reward_form if self.diversity_measure == "rbf" else self.wd_reward_form


def load_archive_episodes(paths: Sequence[str], settings: MeasureSettings) -> List[List[np.ndarray]]:
    """Per archive, its episodes' scored feature rows, normalized as training normalizes them.

    Bounds: ``feature_bounds`` or the min/max over all rows of all ``paths`` (the learner's rule for
    the archives it is given). Episode-end scoring keeps each episode's final state; otherwise the
    first ``archive_start_fraction`` of an average episode is dropped.
    """
    archives = [read_archive(p) for p in paths]
    if settings.feature_bounds is not None:
        low, high = (np.asarray(b, dtype=np.float32) for b in settings.feature_bounds)
    else:
        low, high = minmax_bounds([a.features for a in archives])
    out = []
    for archive in archives:
        table = archive.table
        ids = table.column("episode_id").to_numpy()
        steps = table.column("timestep").to_numpy()
        features = archive.features
        if settings.feature_normalization == "minmax":
            features = minmax_normalize(features, low, high)
        if settings.intrinsic_reward_at == "episode_end":
            keep = archive.final_state_mask()
        else:
            keep = episode_start_mask(ids, steps, settings.archive_start_fraction)
        out.append([features[(ids == e) & keep] for e in np.unique(ids)])
    return out


def _sigma2(settings: MeasureSettings, dim: int) -> float:
    return (
        settings.rbf_sigma2 if settings.rbf_sigma2 is not None else rbf_sigma2(dim, gamma=settings.rbf_variance_per_dim)
    )


def delta_floor(episodes: Sequence[np.ndarray], settings: MeasureSettings) -> Optional[float]:
    """The smallest ``delta`` that ``auto`` chooses for this archive, in ``D``'s own units; None: no floor.

    * Log-form SIPO-RBF with a per-state ``D`` (episode-end scoring or the ``"mean"`` aggregate):
      :data:`RBF_LOG_DELTA_FLOOR`, the novelty of a state two kernel widths from the archive (a summed
      every-step ``D`` scales with the episode, so no constant is its floor; the paper form has ``D <= 0``).
    * SIPO-WD (any aggregate): ``D`` of the archive's :func:`displaced_copy`, moved by
      :data:`FLOOR_KERNEL_WIDTHS` kernel widths ``sigma`` (``rbf_sigma2``, or ``rbf_variance_per_dim`` x feature dim:
      the width SIPO-RBF would use on these features), under a critic trained as training trains it
      (:func:`cross_diversity`). On the navigation task the split-half self-spread of an archive whose
      end states sit on one spot is 0.002-0.06, while a policy on the same landmark reaches 0.2-0.3.
    """
    per_state = settings.intrinsic_reward_at == "episode_end" or settings.diversity_aggregate in PER_STEP_AGGREGATES
    if settings.diversity_measure == "rbf":
        return RBF_LOG_DELTA_FLOOR if settings.rbf_reward_form == "log" and per_state else None
    if settings.diversity_measure != "wd":
        return None
    dim = next(len(e[0]) for e in episodes if len(e))
    distance = FLOOR_KERNEL_WIDTHS * float(np.sqrt(_sigma2(settings, dim)))
    moved = displaced_copy(episodes, distance, seed=settings.seed)
    return float(np.nanmean(cross_diversity(moved, episodes, settings)))


def farthest_parked_diversity(episodes: Sequence[np.ndarray], settings: MeasureSettings, state_stack: int) -> float:
    """The largest ``D`` against the archive of a policy that parks on one corner of the feature box (SIPO-WD's
    ``alpha: auto``, :data:`~rllib_sipo.diversity.calibration.MAX_PARKED_CORNERS`): ``[-1, 1]`` per
    feature under min-max normalization, else the archive's own range; episodes of the archive's mean length."""
    rows = np.concatenate([np.asarray(e, np.float64) for e in episodes if len(e)])
    if settings.feature_normalization == "minmax":
        low, high = -np.ones(rows.shape[1]), np.ones(rows.shape[1])
    else:
        low, high = rows.min(axis=0), rows.max(axis=0)
    length = max(1, int(round(np.mean([len(e) for e in episodes if len(e)]))))
    parked = parked_at_corners(rows.shape[1], state_stack, low=low, high=high, length=length, seed=settings.seed)
    return float(np.nanmax(cross_diversity(parked, episodes, settings)))


def balance_points(
    episodes: Sequence[np.ndarray], settings: MeasureSettings, state_stack: int
) -> Tuple[Optional[float], Optional[float]]:
    """Where ``alpha: auto``'s balance starts and ends beyond the self-level and ``delta`` (None: those):
    under ``excess`` from the form's lowest per-step ``D``; for SIPO-WD up to a policy parked in the
    farthest corner (:func:`farthest_parked_diversity`). Used by ``auto`` and by ``rllib-sipo calibrate``."""
    excess = settings.diversity_aggregate == "excess"
    lowest = lowest_per_step_diversity(settings.diversity_measure, settings.rbf_reward_form) if excess else None
    farthest = (
        farthest_parked_diversity(episodes, settings, state_stack) if settings.diversity_measure == "wd" else None
    )
    return lowest, farthest


def self_spread(episodes: Sequence[np.ndarray], settings: MeasureSettings) -> SelfSpread:
    """ "The same strategy again": leave-one-episode-out (RBF) or split-half critic (WD) per episode."""
    horizon = settings.intrinsic_reward_horizon
    if settings.diversity_measure == "rbf":
        dim = next(len(e[0]) for e in episodes if len(e))
        return rbf_leave_one_out(
            episodes,
            sigma2=_sigma2(settings, dim),
            form=settings.rbf_reward_form,
            aggregate=settings.diversity_aggregate,
            horizon=horizon,
        )
    return wd_split_half(
        episodes,
        form=settings.wd_reward_form,
        aggregate=settings.diversity_aggregate,
        horizon=horizon,
        estimator=settings.wd_estimator,
        lr=settings.wd_critic_lr,
        clip=settings.wd_clip,
        hidden=tuple(settings.wd_critic_hidden),
        seed=settings.seed,
    )


def cross_diversity(
    current: Sequence[np.ndarray], reference: Sequence[np.ndarray], settings: MeasureSettings
) -> np.ndarray:
    """``D`` of each episode of ``current`` against the whole ``reference`` archive (what training measures).

    SIPO-WD trains a critic with ``current`` as the policy's states and ``reference`` as the archive
    (as :func:`~rllib_sipo.diversity.calibration.wd_split_half` does for two halves of one archive).
    """
    current = [np.asarray(e, np.float64) for e in current if len(e)]
    ref = torch.from_numpy(np.concatenate([np.asarray(e, np.float64) for e in reference if len(e)]))
    horizon = settings.intrinsic_reward_horizon
    if settings.diversity_measure == "rbf":
        sigma2 = _sigma2(settings, ref.shape[1])
        per_episode = [
            rbf_intrinsic_reward(
                torch.from_numpy(e), ref, sigma2=sigma2, form=settings.rbf_reward_form, horizon=horizon
            ).numpy()
            for e in current
        ]
    else:
        critic, ref_mean = fit_potential(
            torch.from_numpy(np.concatenate(current)),
            ref,
            estimator=settings.wd_estimator,
            steps=DEFAULT_WD_CRITIC_STEPS,
            lr=settings.wd_critic_lr,
            clip=settings.wd_clip,
            hidden=tuple(settings.wd_critic_hidden),
            seed=settings.seed,
        )
        with torch.no_grad():
            scores = [critic(torch.from_numpy(e)).numpy() for e in current]
        per_episode = [(s - ref_mean) / horizon if settings.wd_reward_form == "paper" else np.diff(s) for s in scores]
    return np.asarray([aggregate_episode(r, settings.diversity_aggregate) for r in per_episode])


#: Settings that mean something only together, filled only where the config sets none of them: the dual step.
#: ``multiplier_lr`` is a step in D's units under ``multiplier_lr_scale: absolute`` and a share of delta under
#: ``delta``, so a ``multiplier_lr`` the user wrote keeps its own scale, and a user who tuned the step up keeps
#: Eq. 6's symmetric one.
AUTO_DEFAULT_PAIRS = (("multiplier_lr", "multiplier_lr_scale", "multiplier_decrease_scale"),)


def with_auto_defaults(config: Dict[str, Any]) -> Dict[str, Any]:
    """``config`` with :data:`AUTO_DEFAULTS` (and its measure's :data:`AUTO_MEASURE_DEFAULTS`) for the
    settings it leaves out, where ``delta`` is ``"auto"``.

    Only for the measures ``auto`` calibrates (SIPO-RBF, SIPO-WD) under the Lagrangian; every other
    config is returned unchanged (as a copy). A pair of :data:`AUTO_DEFAULT_PAIRS` is filled only where
    the config sets neither of its settings; with ``intrinsic_reward_at: episode_end`` (one scored state
    per episode, whose mean and sum agree) the measure's form and aggregate are left as they are.
    """
    config = dict(config)
    measure = config.get("diversity_measure", "rbf")
    if config.get("delta") != AUTO or measure not in AUTO_MEASURE_DEFAULTS:
        return config
    if config.get("constraint_mode", "lagrangian") != "lagrangian":
        return config
    defaults = dict(AUTO_DEFAULTS)
    for pair in AUTO_DEFAULT_PAIRS:
        if any(name in config for name in pair):
            for name in pair:
                defaults.pop(name, None)
    if config.get("intrinsic_reward_at") != "episode_end":
        defaults.update(AUTO_MEASURE_DEFAULTS[measure])
    return {**defaults, **config}


def chosen_from_archive(config: Mapping[str, Any]) -> List[str]:
    """The settings of ``config`` (what the user wrote) that ``delta: auto`` chooses from archive 1 itself:
    ``diversity_aggregate`` for SIPO-RBF with every-step scoring under the Lagrangian when the config does
    not set it (:func:`aggregate_for_endings`); nothing otherwise."""
    if config.get("delta") != AUTO or AGGREGATE_SETTING in config:
        return []
    if config.get("diversity_measure", "rbf") != "rbf" or config.get("constraint_mode", "lagrangian") != "lagrangian":
        return []
    return [] if config.get("intrinsic_reward_at") == "episode_end" else [AGGREGATE_SETTING]


@dataclass(frozen=True)
class EpisodeEndings:
    """How archive 1's episodes ended and what they returned, and the ``diversity_aggregate`` that follows."""

    episodes: int
    terminated: int
    #: Mean env return of the terminated / truncated episodes (None where there is none).
    terminated_return: Optional[float] = None
    truncated_return: Optional[float] = None

    @property
    def survival(self) -> bool:
        """True where running to the time limit is what the task rewards: some archived episodes were
        truncated and they returned at least as much as those that terminated (a pole dropped, a fall)."""
        if self.truncated_return is None:
            return False
        return self.terminated_return is None or self.truncated_return >= self.terminated_return

    @property
    def aggregate(self) -> str:
        return "excess" if self.survival else "sum"

    def describe(self) -> str:
        returns = ", ".join(
            f"{kind} {value:.4g}"
            for kind, value in (("terminated", self.terminated_return), ("truncated", self.truncated_return))
            if value is not None
        )
        kind = "rewards running to its time limit" if self.survival else "ends by itself at its goal"
        return (
            f"diversity_aggregate {self.aggregate}: {self.terminated} of archive 1's {self.episodes} episodes "
            f"terminated (mean return {returns}), so the task {kind}"
        )


def aggregate_for_endings(archive_path: str) -> EpisodeEndings:
    """SIPO-RBF's ``diversity_aggregate`` for a population, from how policy 1's archived episodes end.

    Under the paper's form (Eq. 7, ``r <= 0`` near archived states) the **sum** charges every step spent
    near the archive. Where episodes end by themselves at a goal (archive 1's terminated episodes return
    more than its truncated ones, or none was truncated) that is what tells routes apart: every route ends
    at the goal, and a route that leaves the archived one in between pays less, while wandering longer pays
    more. Where running to the time limit is the task (its truncated episodes return at least as much as
    the terminated ones: a survival task such as CartPole, also while policy 1 still drops the pole in some
    episodes), ending early *is* failing the task, and the sum pays for it: on CartPole a scripted policy
    that drops the pole at step 100 scores ``D`` -85 against the centre archive, one that holds the cart 1 m
    to the left for 500 steps -256 (docs/results/own_envs.md). There the mean per step measures the share of
    time spent near the archive, whenever the episode ends (dropping the pole scores as the centre does,
    -0.77; holding left -0.51, right -0.24), and **excess** pays it as a Markov reward, ``r_t - delta`` per
    step (``"mean"``'s ``r_t / T`` made policy 2 fail at once: :mod:`rllib_sipo.diversity.episode_diversity`).
    """
    table = read_archive(archive_path).table
    ids = table.column("episode_id").to_numpy()
    terminated = table.column("terminated").to_numpy(zero_copy_only=False).astype(bool)
    returns = table.column("episode_return").to_numpy(zero_copy_only=False).astype(np.float64)
    by_ending: Dict[bool, List[float]] = {True: [], False: []}
    for episode in np.unique(ids):
        rows = ids == episode
        by_ending[bool(terminated[rows].any())].append(float(returns[rows][0]))

    def mean(values: List[float]) -> Optional[float]:
        return float(np.mean(values)) if values else None

    return EpisodeEndings(
        episodes=len(by_ending[True]) + len(by_ending[False]),
        terminated=len(by_ending[True]),
        terminated_return=mean(by_ending[True]),
        truncated_return=mean(by_ending[False]),
    )


def auto_calibration(
    config,
    archive_path: str,
    *,
    policy_returns: Optional[Sequence[float]] = None,
    delta: Optional[float] = None,
    c1: float = DEFAULT_C1,
    c2: Optional[float] = None,
) -> Calibration:
    """``delta`` from archive 1's self-spread and, given policy 1's per-iteration returns, ``alpha`` (App. B.6).

    ``c2``: App. B.6's (:data:`DEFAULT_C2`), or :data:`EXCESS_C2` under ``diversity_aggregate="excess"``.

    ``delta``: keep this threshold (``alpha="auto"`` alone) instead of choosing one.
    """
    settings = MeasureSettings.from_config(config)
    (episodes,) = load_archive_episodes([archive_path], settings)
    spread = self_spread(episodes, settings)
    excess = settings.diversity_aggregate == "excess"
    lowest, farthest = balance_points(episodes, settings, int(config.state_stack)) if policy_returns else (None, None)
    return calibrate(
        spread,
        orientation=settings.orientation,
        c1=c1,
        task_returns=policy_returns,
        multiplier_max=config.multiplier_max if policy_returns is not None else None,
        c2=(EXCESS_C2 if excess else DEFAULT_C2) if c2 is None else c2,
        delta=delta,
        floor=delta_floor(episodes, settings) if delta is None else None,
        # "excess" pays the per-step gap on every scored step: alpha balances it over an average episode,
        # from the lowest per-step D the form pays (no policy is charged more than the balance priced).
        steps_per_episode=float(np.mean([len(e) for e in episodes])) if excess else 1.0,
        balance_level=lowest,
        balance_to=farthest,
    )


def trial_returns(trial_path: str) -> List[float]:
    """Policy ``i``'s per-iteration ``env_runners/episode_return_mean`` from its Tune trial's ``result.json``."""
    from rllib_sipo.archives import storage

    path = storage.join(trial_path, RESULT_FILE)
    if not storage.exists(path):
        raise FileNotFoundError(
            f"{path} is missing: alpha='auto' reads policy 1's training returns from it. Fix: keep the Tune trial "
            "directory of policy 1, or set alpha by hand."
        )
    returns = []
    for line in storage.read_text(path).splitlines():
        if line.strip():
            value = (json.loads(line).get(RETURN_GROUP) or {}).get(RETURN_NAME)
            returns.append(float("nan") if value is None else float(value))
    return returns


def verdict(d: float, level: float, delta: float) -> str:
    """``different`` at or beyond the threshold, ``same strategy`` at or below the self-level, ``close`` between."""
    if d >= delta:
        return DIFFERENT
    if d <= level:
        return SAME
    return CLOSE


def diversity_report(config, archive_paths: Sequence[str], *, c1: float = DEFAULT_C1) -> Dict[str, Any]:
    """The ``D`` matrix between archives (row i's episodes against archive j), self-spreads, thresholds, verdicts."""
    settings = MeasureSettings.from_config(config)
    episodes = load_archive_episodes(archive_paths, settings)
    n = len(episodes)
    spreads = [self_spread(e, settings) for e in episodes]
    levels = [s.mean for s in spreads]
    deltas = []
    for level, archive in zip(levels, episodes):
        try:
            floor = delta_floor(archive, settings)
            deltas.append(threshold_from_level(level, settings.orientation, c1, floor=floor))
        except ValueError:
            deltas.append(float("nan"))
    matrix = np.full((n, n), np.nan)
    for i in range(n):
        for j in range(n):
            if i != j:
                matrix[i, j] = float(np.nanmean(cross_diversity(episodes[i], episodes[j], settings)))
    verdicts = {
        f"{i + 1}-{j + 1}": verdict(matrix[i, j], levels[j], deltas[j]) for i in range(n) for j in range(n) if i != j
    }
    return {
        "measure": settings.diversity_measure,
        "form": settings.form,
        "aggregate": settings.diversity_aggregate,
        "c1": c1,
        "self_spread": [s.summary() for s in spreads],
        "delta": deltas,
        "matrix": matrix.tolist(),
        "verdicts": verdicts,
    }
