"""DvD's math (Parker-Holder et al. 2020, "Effective Diversity in Population Based RL"; paper App. D.3).

Plain numpy, no Ray: the behavioural embedding of a trajectory, the population's diversity
``log det K`` of an RBF kernel between the members' embeddings, the per-episode policy-gradient
reward derived from it, and the Thompson-sampling bandit that picks the diversity weight.

Embedding (App. D.3): the one-hot actions along a trajectory, concatenated. Trajectories of different
lengths need one length, so :func:`trajectory_embedding` takes the first ``horizon`` steps and pads
a shorter trajectory with zero rows (no action: an episode that ended early contributes nothing
after its end, so two policies that take the same actions and stop at different times differ only by
the steps one of them still takes). Continuous actions use the action vector in place of the one-hot;
a state embedding uses the diversity features of the reached states the same way.

Diversity: member ``k``'s embedding ``Phi_k`` is the mean of its episodes' embeddings, and

    K_ij = exp(-||Phi_i - Phi_j||^2 / (2 sigma^2)),   Div = log det(K + eps I)

with ``sigma^2`` = the embedding's length (App. D.3) and ``eps`` = :data:`DVD_JITTER`. ``K`` has ones on
its diagonal, so ``det K <= 1`` and ``Div <= M log(1 + eps) ~ 0``: the maximum, reached when every pair
of members is far apart (``K = I``). Identical members make ``K`` the all-ones matrix, singular, whose
``log det`` is ``-inf``; the jitter makes it finite: ``log(M + eps) + (M - 1) log eps``, about
``-13.8 (M - 1)`` for ``eps = 1e-6``, the minimum.

Reward (ours; the DvD paper optimizes ``Div`` with evolution strategies, not a policy gradient):
episode ``e`` of member ``k`` is paid, at its last step,

    r_e = log det K(Phi with Phi_k replaced by phi_e) - log det K(Phi)

the change of the population's diversity if this episode's embedding stood for its member. To first
order ``r_e = g_k . (phi_e - Phi_k)`` with ``g_k = d Div / d Phi_k``, and ``E[phi_e] = Phi_k``, so
``E_e[r_e grad log p(e)] = g_k . grad_theta_k E[phi_e] = grad_theta_k Div``: the REINFORCE estimate of
the diversity's gradient (``g_k . Phi_k`` is the baseline that makes the reward centred). Unlike the
linearization, the substitution is exact for large changes and needs no derivative of ``log det``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

#: ``eps`` of ``log det(K + eps I)``: keeps identical members' (singular) kernel finite (about
#: ``-13.8`` per repeated member), and is far below any off-diagonal gap that matters.
DVD_JITTER = 1e-6
#: ``dvd_embedding`` values: the taken actions (App. D.3) or the reached states' diversity features.
DVD_EMBEDDINGS = ("actions", "states")
#: The DvD paper's arms of the diversity weight (DvD_ES ``BayesianBandits(arms=[0, 0.5])``).
DVD_ARMS = (0.0, 0.5)
#: Iterations whose returns the bandit's feedback compares with (DvD_ES: ``rolling(5).max()``): an
#: iteration improved if its population return beats the best of the previous ``DVD_LOOKBACK``.
DVD_LOOKBACK = 5
#: The bandit's posteriors count the feedback of the last ``DVD_WINDOW`` iterations (DvD_ES: 50).
DVD_WINDOW = 50


def step_rows(actions: np.ndarray, action_space: Any) -> np.ndarray:
    """``(T, w)`` rows, one per step, of the actions ``actions`` of one trajectory: one-hot for a
    ``Discrete(n)`` space (``w = n``), concatenated one-hots for ``MultiDiscrete`` (``w = sum(nvec)``),
    the flattened action vector for a ``Box`` (``w`` = its size)."""
    import gymnasium as gym

    actions = np.asarray(actions)
    if isinstance(action_space, gym.spaces.Discrete):
        rows = np.zeros((len(actions), int(action_space.n)), np.float64)
        rows[np.arange(len(actions)), actions.reshape(-1).astype(np.int64) - int(action_space.start)] = 1.0
        return rows
    if isinstance(action_space, gym.spaces.MultiDiscrete):
        nvec = np.asarray(action_space.nvec).reshape(-1)
        parts = actions.reshape(len(actions), -1).astype(np.int64)
        rows = [np.eye(int(n))[parts[:, i]] for i, n in enumerate(nvec)]
        return np.concatenate(rows, axis=1) if rows else np.zeros((len(actions), 0))
    if isinstance(action_space, gym.spaces.Box):
        return actions.reshape(len(actions), -1).astype(np.float64)
    raise ValueError(
        f"DvD's action embedding takes Discrete, MultiDiscrete or Box actions, not {action_space!r}. Fix: "
        "dvd_embedding='states' (the diversity features of the reached states)."
    )


def step_width(action_space: Any) -> int:
    """``w`` of :func:`step_rows` for ``action_space``."""
    return step_rows(np.asarray(action_space.sample())[None], action_space).shape[1]


def trajectory_embedding(rows: np.ndarray, horizon: int) -> np.ndarray:
    """The ``(horizon * w,)`` embedding of a trajectory's ``(T, w)`` step rows: the first ``horizon``
    rows concatenated, zero rows after a trajectory that ended before ``horizon``."""
    rows = np.asarray(rows, dtype=np.float64)
    padded = np.zeros((int(horizon), rows.shape[1]))
    kept = rows[: int(horizon)]
    padded[: len(kept)] = kept
    return padded.reshape(-1)


def rbf_kernel_matrix(embeddings: np.ndarray, sigma2: float) -> np.ndarray:
    """``(M, M)``: ``exp(-||x_i - x_j||^2 / (2 sigma^2))`` between the rows of ``embeddings``."""
    x = np.asarray(embeddings, dtype=np.float64)
    squared = np.maximum(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1), 0.0)
    return np.exp(-squared / (2.0 * float(sigma2)))


def log_det_kernel(embeddings: np.ndarray, sigma2: float, jitter: float = DVD_JITTER) -> float:
    """``log det(K + jitter I)`` of :func:`rbf_kernel_matrix`: DvD's population diversity."""
    kernel = rbf_kernel_matrix(embeddings, sigma2)
    sign, value = np.linalg.slogdet(kernel + jitter * np.eye(len(kernel)))
    # K is positive semi-definite, so K + jitter I is positive definite; a non-positive sign is round-off.
    return float(value) if sign > 0 else float(len(kernel) * math.log(jitter))


def substitution_rewards(
    member_embeddings: np.ndarray,
    episode_embeddings: np.ndarray,
    episode_members: Sequence[int],
    sigma2: float,
    jitter: float = DVD_JITTER,
) -> np.ndarray:
    """``(E,)``: episode ``e``'s ``log det K`` with its embedding in place of its member's (row
    ``episode_members[e]`` of ``member_embeddings``) minus the population's ``log det K``."""
    members = np.asarray(member_embeddings, dtype=np.float64)
    base = log_det_kernel(members, sigma2, jitter)
    rewards = np.zeros(len(episode_embeddings))
    for e, (embedding, k) in enumerate(zip(episode_embeddings, episode_members)):
        swapped = members.copy()
        swapped[int(k)] = embedding
        rewards[e] = log_det_kernel(swapped, sigma2, jitter) - base
    return rewards


@dataclass
class ThompsonBandit:
    """DvD's adaptive diversity weight: Thompson sampling over ``arms`` with Beta posteriors.

    Each iteration trains with one arm's weight; :meth:`observe` then gets the iteration's population
    return. The feedback is 1 if that return beats the best of the previous ``lookback`` iterations'
    returns, else 0 (no feedback before ``lookback`` returns exist). Arm ``i``'s posterior is
    ``Beta(1 + successes_i, 1 + failures_i)`` over the feedback of the last ``window`` iterations.
    :meth:`choose` picks an arm uniformly at random until ``lookback`` returns are known, then the arm
    with the largest posterior sample (DvD_ES's ``BayesianBandits``, without pandas).
    """

    arms: Sequence[float] = DVD_ARMS
    lookback: int = DVD_LOOKBACK
    window: int = DVD_WINDOW
    seed: Optional[int] = None
    #: Population returns observed, one per iteration, in order.
    returns: List[float] = field(default_factory=list)
    #: ``(arm, feedback)`` of every iteration that had feedback, in order.
    history: List[tuple] = field(default_factory=list)
    #: The arm the current iteration trains with (None before the first :meth:`choose`).
    arm: Optional[int] = None

    def __post_init__(self):
        self.arms = [float(a) for a in self.arms]
        self._rng = np.random.default_rng(self.seed)

    @property
    def weight(self) -> float:
        """The current arm's diversity weight (0 before the first :meth:`choose`)."""
        return self.arms[self.arm] if self.arm is not None else 0.0

    def posteriors(self) -> List[tuple]:
        """``(a_i, b_i)`` of every arm's Beta posterior over the last ``window`` feedbacks."""
        recent = self.history[-self.window :]
        wins = [sum(f for a, f in recent if a == i) for i in range(len(self.arms))]
        plays = [sum(1 for a, _ in recent if a == i) for i in range(len(self.arms))]
        return [(1.0 + w, 1.0 + n - w) for w, n in zip(wins, plays)]

    def choose(self) -> int:
        """The arm of the next iteration (also kept as :attr:`arm`)."""
        if len(self.returns) < self.lookback:
            self.arm = int(self._rng.integers(len(self.arms)))
        else:
            samples = [self._rng.beta(a, b) for a, b in self.posteriors()]
            self.arm = int(np.argmax(samples))
        return self.arm

    def observe(self, population_return: float) -> Optional[float]:
        """Feeds back the current arm's iteration return; returns the feedback (1, 0, or None: none yet,
        or a NaN return, which is not recorded)."""
        if population_return is None or not math.isfinite(float(population_return)):
            return None
        earlier = self.returns[-self.lookback :]
        self.returns.append(float(population_return))
        if len(earlier) < self.lookback or self.arm is None:
            return None
        feedback = float(population_return > max(earlier))
        self.history.append((self.arm, feedback))
        return feedback

    def get_state(self) -> Dict[str, Any]:
        return {
            "arms": list(self.arms),
            "lookback": self.lookback,
            "window": self.window,
            "returns": list(self.returns),
            "history": [list(h) for h in self.history],
            "arm": self.arm,
            "rng": self._rng.bit_generator.state,
        }

    def set_state(self, state: Dict[str, Any]) -> None:
        self.arms = [float(a) for a in state["arms"]]
        self.lookback, self.window = int(state["lookback"]), int(state["window"])
        self.returns = [float(r) for r in state["returns"]]
        self.history = [(int(a), float(f)) for a, f in state["history"]]
        self.arm = state["arm"]
        self._rng.bit_generator.state = state["rng"]


__all__ = [
    "DVD_ARMS",
    "DVD_EMBEDDINGS",
    "DVD_JITTER",
    "DVD_LOOKBACK",
    "DVD_WINDOW",
    "ThompsonBandit",
    "log_det_kernel",
    "rbf_kernel_matrix",
    "step_rows",
    "step_width",
    "substitution_rewards",
    "trajectory_embedding",
]
