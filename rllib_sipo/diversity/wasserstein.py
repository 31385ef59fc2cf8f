"""Wasserstein intrinsic reward of SIPO-WD (paper Sec. 5.2, Eq. 8; Alg. 1 lines 17, 25-26).

Pure torch, no Ray imports; unit-tested in ``tests/diversity/test_wasserstein.py``.

The reward comes from a critic ``f`` (:class:`WassersteinCritic`; K of them batched in
:class:`WassersteinCritics`), the dual potential of the 1-Wasserstein distance
(Kantorovich-Rubinstein; WGAN, Arjovsky et al. 2017), kept Lipschitz by clipping its weights to
``[-0.01, 0.01]`` (:func:`clip_critic_weights_`) and trained by ascent on
``mean f(current) - mean f(archive)`` (:func:`wasserstein_critic_loss`, Alg. 1 line 25), in one of
two forms (``wd_intrinsic_reward(..., form=...)``):

- ``form="paper"``: Eq. 8, ``r_h = (f(s_h) - mean_{x in X_j} f(x)) / H``. Positive when the critic
  scores the state above the archive, so ``D_j`` (an estimate of the distance, up to the Lipschitz
  constant the clipping implies) and ``delta`` are positive.
- ``form="td"``: the authors' code, the temporal difference ``r_h = f(s_{h+1}) - f(s_h)``. The episode
  sum telescopes to ``f(s_last) - f(s_first)``: the reward is shaped (potential-based) instead of
  paid per step, and the archive mean drops out. ``D_j`` and ``delta`` are positive.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from rllib_sipo.diversity.checks import check_positive

WD_REWARD_FORMS = ("paper", "td")
#: Hidden layers of each critic (App. D.3: "a 2-layer network with 64 units").
WD_CRITIC_HIDDEN = (64, 64)

#: Weight clip of the Wasserstein critic (Sec. 5.2: "clip parameters to [-0.01, 0.01]"; Alg. 1 line 26).
WD_WEIGHT_CLIP = 0.01


class WassersteinCritics(torch.nn.Module):
    """``K`` independent critics ``f_1..f_K: R^d -> R``, the dual potentials of Eq. 8, one per archive.

    Each critic is a ReLU MLP (``hidden`` widths, default ``(64, 64)``) with a scalar head. The ``K``
    critics are stored as stacked weights ``(K, d_in, d_out)`` and evaluated together with one batched
    matrix multiply per layer, so SIPO-WD with ``K`` archives costs a few kernel launches per minibatch
    instead of ``K`` separate networks, so the critic updates stay a small part of an iteration.
    Critics share no parameters; each layer is initialized like ``torch.nn.Linear`` (uniform in
    ``+-1/sqrt(d_in)``).

    The Lipschitz constraint of the dual (``||f||_L <= 1``) is enforced WGAN-style by clipping every
    weight after each optimizer step (:func:`clip_critic_weights_`, Alg. 1 line 26); call it once after
    construction too, since the default initialization exceeds ``WD_WEIGHT_CLIP``.
    """

    def __init__(self, num_critics: int, feature_dim: int, hidden: Sequence[int] = WD_CRITIC_HIDDEN):
        super().__init__()
        for value, name in ((num_critics, "num_critics"), (feature_dim, "feature_dim")):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(
                    f"{name} must be an int >= 1, got {value!r}; pass the number of archives / feature width."
                )
        if any(isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in hidden):
            raise ValueError(f"hidden must be positive ints, got {tuple(hidden)!r}; e.g. hidden=(64, 64).")
        widths = [feature_dim, *hidden, 1]
        self.weights = torch.nn.ParameterList(
            torch.nn.Parameter(torch.empty(num_critics, w_in, w_out)) for w_in, w_out in zip(widths[:-1], widths[1:])
        )
        self.biases = torch.nn.ParameterList(torch.nn.Parameter(torch.empty(num_critics, 1, w)) for w in widths[1:])
        self.num_critics = num_critics
        self.feature_dim = feature_dim
        self.reset_parameters()

    def reset_parameters(self) -> None:
        with torch.no_grad():
            for weight, bias in zip(self.weights, self.biases):
                bound = 1.0 / math.sqrt(weight.shape[1])
                weight.uniform_(-bound, bound)
                bias.uniform_(-bound, bound)

    @property
    def layer_widths(self) -> list[int]:
        """``[d, *hidden, 1]``."""
        return [self.feature_dim] + [w.shape[2] for w in self.weights]

    def forward(self, states: Tensor) -> Tensor:
        """Scores, shape ``(K, N)``.

        ``states`` of shape ``(N, d)`` are scored by every critic; ``(K, N, d)`` gives critic ``j`` its
        own states ``states[j]`` (e.g. a sample of archive ``j``).
        """
        x = states.unsqueeze(0).expand(self.num_critics, -1, -1) if states.dim() == 2 else states
        return self._scores(x, slice(None))

    def score(self, index: int, states: Tensor) -> Tensor:
        """Critic ``index`` alone on ``states`` of shape ``(N, d)``: shape ``(N,)`` (archives of any size)."""
        return self._scores(states.unsqueeze(0), slice(index, index + 1))[0]

    def _scores(self, x: Tensor, critics: slice) -> Tensor:
        """The MLP of the ``critics`` (a slice of the K) on ``x`` of shape ``(len(critics), N, d)``."""
        last = len(self.weights) - 1
        for layer, (weight, bias) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(bias[critics], x, weight[critics])
            if layer < last:
                x = torch.relu(x)
        return x.squeeze(-1)


class WassersteinCritic(WassersteinCritics):
    """One critic ``f_phi: R^d -> R`` (a :class:`WassersteinCritics` of size 1): scores shape ``(N,)``."""

    def __init__(self, feature_dim: int, hidden: Sequence[int] = WD_CRITIC_HIDDEN):
        super().__init__(1, feature_dim, hidden)

    def forward(self, states: Tensor) -> Tensor:
        """Scores ``f(s)``: shape ``(N,)`` for ``states`` of shape ``(N, d)``."""
        return self.score(0, states)


def clip_critic_weights_(critic: torch.nn.Module, clip: float) -> None:
    """Clip every parameter of ``critic`` to ``[-clip, clip]`` in place (WGAN weight clipping, Alg. 1 line 26)."""
    check_positive(clip, "clip", f"pass the weight clip, e.g. clip={WD_WEIGHT_CLIP} (Sec. 5.2).")
    with torch.no_grad():
        for parameter in critic.parameters():
            parameter.clamp_(-clip, clip)


def wasserstein_critic_loss(critic: torch.nn.Module, states: Tensor, archive_states: Tensor) -> Tensor:
    """To minimize: ``-(mean f(states) - mean f(archive_states))``, per critic.

    Minimizing it is gradient ascent on the dual objective of Eq. 8 (Alg. 1 line 25): the critic learns
    to score the current policy's states above the archive, so its gap estimates the distance.
    A scalar for a :class:`WassersteinCritic`; for :class:`WassersteinCritics` with ``states`` ``(N, d)``
    and per-critic archive samples ``(K, n, d)``, a ``(K,)`` vector (sum it for one backward pass).
    """
    return critic(archive_states).mean(dim=-1) - critic(states).mean(dim=-1)


def wd_intrinsic_reward(
    scores_next: Tensor,
    scores_prev: Tensor | None,
    archive_mean_score: float | Tensor,
    *,
    form: str,
    horizon: float = 1.0,
) -> Tensor:
    """Wasserstein intrinsic reward (Eq. 8, Alg. 1 line 17) from critic scores, one value per step.

    ``form="paper"``: ``(f(s_next) - mean_x f(x)) / horizon`` with ``archive_mean_score = mean_x f(x)``
    over the archive (``scores_prev`` is ignored and may be None).

    ``form="td"``: ``f(s_next) - f(s_prev)`` (the authors' code); over an episode the sum telescopes to
    ``f(s_last) - f(s_first)``. ``archive_mean_score`` cancels and ``horizon`` is not applied.
    """
    if form not in WD_REWARD_FORMS:
        raise ValueError(
            f"form={form!r} is not a Wasserstein reward form; choose one of {WD_REWARD_FORMS} "
            "('paper': Eq. 8, score minus archive mean; 'td': authors' code, temporal difference of scores)."
        )
    scores_next = torch.as_tensor(scores_next)
    if form == "paper":
        check_positive(horizon, "horizon", "pass the episode horizon H of Eq. 8 (or 1.0 for no scaling).")
        return (scores_next - archive_mean_score) / horizon
    if scores_prev is None:
        raise ValueError("form='td' needs scores_prev (critic scores of the states before each step); got None.")
    scores_prev = torch.as_tensor(scores_prev, device=scores_next.device)
    if scores_prev.shape != scores_next.shape:
        raise ValueError(
            f"scores_prev has shape {tuple(scores_prev.shape)} but scores_next has {tuple(scores_next.shape)}; "
            "pass one previous score per next score."
        )
    return scores_next - scores_prev
