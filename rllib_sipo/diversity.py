"""Intrinsic-reward math of SIPO (paper Sec. 5.2, Eq. 7 and 8; Alg. 1 lines 16-17 and 25-26).

Pure torch, no Ray imports: every function works on whatever device and floating dtype its inputs
have, and is unit-tested against brute-force values in ``tests/test_diversity.py``.

The intrinsic reward of a state ``s`` visited by the policy being trained is measured against the
archive ``X_j`` of states visited by an earlier policy ``j``. Two measures, each in two forms:

RBF kernel (Eq. 7), ``rbf_intrinsic_reward(..., form=...)``, ``K(s) = mean_{x in X_j} exp(-||s - x||^2 / (2 sigma^2))``:

- ``form="paper"``: Eq. 7 as written, ``r = -K(s) / H``. The reward lies in ``[-1/H, 0]``: negative,
  and closer to 0 the more novel the state. The per-episode diversity ``D_j = sum_h r_h`` is then
  negative too, so the threshold ``delta`` of the constraint ``D_j >= delta`` must be negative
  (e.g. ``delta = -0.3`` asks that the mean kernel similarity stay below 0.3).
- ``form="log"``: the authors' public code, ``r = -log(K(s) + eps)``. A positive "novelty" in
  ``[-log(1 + eps), -log(eps)]`` (about ``[0, 18.4]`` for ``eps = 1e-8``), so ``D_j`` and ``delta``
  are positive. The log keeps a useful gradient far from the archive, where ``K`` vanishes and the
  paper form saturates at 0. Computed from ``log K`` (never from ``K``), so it stays finite and
  accurate where ``K`` underflows.

The authors' code also min-max normalizes features to ``[-1, 1]`` and uses ``sigma^2 = 0.02 *
feature_dim`` (:func:`rbf_sigma2`); App. B.6 sweeps ``sigma^2`` and reports 0.02 as robust.

Wasserstein distance (Eq. 8), ``wd_intrinsic_reward(..., form=...)``, from a critic ``f``
(:class:`WassersteinCritic`; K of them batched in :class:`WassersteinCritics`), the dual potential of the 1-Wasserstein distance (Kantorovich-Rubinstein;
WGAN, Arjovsky et al. 2017), kept Lipschitz by clipping its weights to ``[-0.01, 0.01]``
(:func:`clip_critic_weights_`) and trained by ascent on ``mean f(current) - mean f(archive)``
(:func:`wasserstein_critic_loss`, Alg. 1 line 25):

- ``form="paper"``: Eq. 8, ``r_h = (f(s_h) - mean_{x in X_j} f(x)) / H``. Positive when the critic
  scores the state above the archive, so ``D_j`` (an estimate of the distance, up to the Lipschitz
  constant the clipping implies) and ``delta`` are positive.
- ``form="td"``: the authors' code, the temporal difference ``r_h = f(s_{h+1}) - f(s_h)``. The episode
  sum telescopes to ``f(s_last) - f(s_first)``: the reward is shaped (potential-based) instead of
  paid per step, and the archive mean drops out. ``D_j`` and ``delta`` are positive.

Which form a tuned example uses is stated in its YAML file; ``RBF_REWARD_FORMS`` and
``WD_REWARD_FORMS`` list the accepted names.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

RBF_REWARD_FORMS = ("paper", "log")
WD_REWARD_FORMS = ("paper", "td")

#: Weight clip of the Wasserstein critic (Sec. 5.2: "clip parameters to [-0.01, 0.01]"; Alg. 1 line 26).
WD_WEIGHT_CLIP = 0.01
#: Per-dimension kernel variance of the authors' code: ``sigma^2 = RBF_SIGMA2_PER_DIM * feature_dim``.
RBF_SIGMA2_PER_DIM = 0.02
#: ``eps`` inside ``-log(K + eps)`` of the log form: caps the reward at ``-log(eps)`` (about 18.4).
RBF_LOG_EPS = 1e-8


def _as_float_matrix(value, name: str) -> Tensor:
    tensor = torch.as_tensor(value)
    if not tensor.is_floating_point():
        raise TypeError(
            f"{name} has dtype {tensor.dtype}; the kernel needs floating point states. "
            f"Convert it first, e.g. {name}.float()."
        )
    if tensor.dim() != 2:
        raise ValueError(
            f"{name} has shape {tuple(tensor.shape)}; it must be 2-D (n_states, feature_dim). "
            f"Reshape it, e.g. {name}.reshape(-1, feature_dim)."
        )
    return tensor


def _check_states_and_archive(states, archive_states) -> tuple[Tensor, Tensor]:
    """Validate the pair and bring the archive to the states' device and dtype (a no-op when they match)."""
    states = _as_float_matrix(states, "states")
    archive = _as_float_matrix(archive_states, "archive_states")
    if states.shape[1] != archive.shape[1]:
        raise ValueError(
            f"states have feature_dim {states.shape[1]} but archive_states have {archive.shape[1]}; "
            "both must use the same feature pipeline (same features, normalization and frame stacking)."
        )
    if archive.shape[0] == 0:
        raise ValueError(
            "archive_states is empty (0 rows); the kernel mean over the archive is undefined. "
            "Pass the states of a finished policy, or skip this archive."
        )
    archive = archive.to(device=states.device, dtype=states.dtype)
    for name, tensor in (("states", states), ("archive_states", archive)):
        if not bool(torch.isfinite(tensor).all()):
            raise ValueError(f"{name} contains NaN or inf; the intrinsic reward needs finite features.")
    return states, archive


def _check_positive(value: float, name: str, fix: str) -> None:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool) or not (math.isfinite(number) and number > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}; {fix}")


def _check_chunk(value: int | None, name: str, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an int >= 1, got {value!r}; pass e.g. {name}=4096.")


def _kernel_logit_factors(states: Tensor, archive: Tensor, sigma2: float) -> tuple[Tensor, Tensor]:
    """Augmented matrices ``a, b`` with ``a @ b.T = -||s - x||^2 / (2 sigma2)`` (before clamping).

    ``-(|s|^2 + |x|^2 - 2 s.x) / (2 sigma2) = [s / sigma2, -|s|^2 / (2 sigma2), 1] . [x, 1, -|x|^2 / (2 sigma2)]``,
    so one matrix product yields the scaled logits with no elementwise pass over the ``N x M`` block.
    Both sides are first centred on the archive mean: distances do not change, but the norms shrink,
    which reduces the cancellation error of the expanded form. Column ``d`` of ``a`` (the ``-|s|^2``
    term) is where callers fold a per-row shift in for free.
    """
    center = archive.mean(dim=0)
    s = states - center
    x = archive - center
    scale = 0.5 / sigma2
    a = torch.cat([s * (2.0 * scale), -scale * s.square().sum(1, keepdim=True), torch.ones_like(s[:, :1])], dim=1)
    b = torch.cat([x, torch.ones_like(x[:, :1]), -scale * x.square().sum(1, keepdim=True)], dim=1)
    return a, b


def _log_sum_kernel_exact(a: Tensor, b: Tensor, chunk_size: int) -> Tensor:
    """``logsumexp_x`` of the clamped logits with a running (per-row max) logsumexp over archive chunks.

    Two passes more per chunk than the fast path of :func:`rbf_log_mean_kernel` (row max, shift), but no
    assumption at all about the range of the logits: used for the rows the fast path flags.
    """
    n = a.shape[0]
    run_max = a.new_full((n,), -math.inf)
    run_sum = a.new_zeros(n)
    for start in range(0, b.shape[0], chunk_size):
        logits = (a @ b[start : start + chunk_size].T).clamp_(max=0.0)
        chunk_max = logits.amax(dim=1)
        new_max = torch.maximum(run_max, chunk_max)
        run_sum = run_sum * torch.exp(run_max - new_max) + logits.sub_(new_max[:, None]).exp_().sum(1)
        run_max = new_max
    return run_sum.log() + run_max


def rbf_log_mean_kernel(
    states,
    archive_states,
    *,
    sigma2: float,
    chunk_size: int = 1024,
    state_chunk_size: int | None = 512,
) -> Tensor:
    """``log(mean_x exp(-||s - x||^2 / (2 sigma2)))`` for every row ``s`` of ``states`` (shape ``(N,)``).

    This is ``log K(s)`` of Eq. 7 (Alg. 1 line 16) with ``x`` over the rows of ``archive_states``. Both
    RBF reward forms derive from it; working in log space keeps it finite and accurate when the kernel
    underflows (a state far from every archived state), which happens routinely in float32.

    Vectorized: the logits ``-||s - x||^2 / (2 sigma2)`` of a ``state_chunk_size x chunk_size`` block come
    from one matrix product of augmented matrices (``|s|^2 + |x|^2 - 2 s.x`` folded into it) and are
    clamped at 0 (squared distances clamped at 0 against rounding). The loop runs over archive chunks
    (outer) and state chunks (inner); peak extra memory is one block, ``state_chunk_size x chunk_size``
    elements (``N x chunk_size`` when ``state_chunk_size`` is None), never ``N x archive size``.

    Chunks are combined by a logsumexp whose per-row shift is the exact row maximum over the first archive
    chunk: every row's sum then holds a term equal to 1, so it cannot underflow, and the shift is folded
    into the matrix product, so later chunks need only clamp, exp and a row sum. A row whose later chunk
    is so much closer that the sum overflows (more than ``log(finfo.max)`` above the first chunk's best,
    about 88 nats in float32) is recomputed with a fully running-max logsumexp. Both paths are exact up to
    rounding; the result for each row does not depend on the chunk sizes beyond rounding. The rounding of
    the expanded squared distance is about ``finfo.eps * |s - mean(X)|^2 / (2 sigma2)`` nats per logit
    (features are centred on the archive mean first); e.g. at most ~1e-5 in float32 for 72 features in
    ``[-1, 1]`` with ``sigma2 = rbf_sigma2(72)``. Use float64 inputs where that matters.

    Args:
        states: ``(N, d)`` floating point tensor; its device and dtype are used throughout.
        archive_states: ``(M, d)``, ``M >= 1``; moved to ``states``' device and dtype (no copy when they
            already match; keep the archive there to avoid a copy per call).
        sigma2: kernel variance ``sigma^2 > 0`` (see :func:`rbf_sigma2`).
        chunk_size: archive rows per block.
        state_chunk_size: state rows per block, or None for all states in one block. The defaults make a
            block 512 x 1024 (2 MiB in float32) whatever the batch size: small enough that the clamp, exp
            and row-sum passes stay in cache. Measured on this project's CPU against the earlier 1024 x 4096:
            15% faster at d = 8, 5% at d = 72, on one and on two threads (issue "Performance").
    """
    states, archive = _check_states_and_archive(states, archive_states)
    _check_positive(sigma2, "sigma2", "pass a positive kernel variance, e.g. sigma2=rbf_sigma2(feature_dim).")
    _check_chunk(chunk_size, "chunk_size")
    _check_chunk(state_chunk_size, "state_chunk_size", allow_none=True)
    n, m = states.shape[0], archive.shape[0]
    if n == 0:
        return states.new_empty(0)
    row_block = n if state_chunk_size is None else min(state_chunk_size, n)
    col_block = min(chunk_size, m)

    a, b = _kernel_logit_factors(states, archive, sigma2)
    buffer = a.new_empty(row_block * col_block)
    shift = a.new_empty(n)
    total = a.new_empty(n)
    unshifted = a[:, -2].clone()
    for col in range(0, m, col_block):
        b_chunk = b[col : col + col_block]
        for row in range(0, n, row_block):
            rows = slice(row, row + row_block)
            a_rows = a[rows]
            block = buffer[: a_rows.shape[0] * b_chunk.shape[0]].view(a_rows.shape[0], b_chunk.shape[0])
            logits = torch.mm(a_rows, b_chunk.T, out=block)
            if col == 0:
                shift[rows] = logits.clamp_(max=0.0).amax(dim=1)
                total[rows] = logits.sub_(shift[rows, None]).exp_().sum(1)
            else:
                # The shifted logit of d^2 = 0 is -shift: clamping there is the d^2 >= 0 clamp.
                logits.clamp_(max=-shift[rows, None])
                total[rows] += logits.exp_().sum(1)
        if col == 0:
            a[:, -2] -= shift
    log_mean = total.log() + shift - math.log(m)

    overflowed = ~torch.isfinite(log_mean)
    if bool(overflowed.any()):
        a_rows = a[overflowed]
        a_rows[:, -2] = unshifted[overflowed]
        log_mean[overflowed] = _log_sum_kernel_exact(a_rows, b, col_block) - math.log(m)
    return log_mean


def rbf_intrinsic_reward(
    states,
    archive_states,
    *,
    sigma2: float,
    form: str,
    horizon: float = 1.0,
    eps: float = RBF_LOG_EPS,
    chunk_size: int = 1024,
    state_chunk_size: int | None = 512,
) -> Tensor:
    """RBF intrinsic reward (Eq. 7, Alg. 1 line 16) of each row of ``states`` against one archive; shape ``(N,)``.

    ``form="paper"``: ``-(1/horizon) * K(s)`` with ``K(s) = mean_x exp(-||s - x||^2 / (2 sigma2))``;
    negative, closer to 0 for more novel states (so ``delta`` is negative). ``horizon`` is Eq. 7's ``H``.

    ``form="log"``: ``-log(K(s) + eps)`` (the authors' public code); a positive novelty bounded by
    ``-log(eps)`` (so ``delta`` is positive). Computed as ``-logaddexp(log K, log eps)``, finite even
    when ``K`` underflows. ``horizon`` does not apply (the authors' form has no ``1/H``).

    ``chunk_size`` and ``state_chunk_size`` bound memory; see :func:`rbf_log_mean_kernel`.
    """
    if form not in RBF_REWARD_FORMS:
        raise ValueError(
            f"form={form!r} is not an RBF reward form; choose one of {RBF_REWARD_FORMS} "
            "('paper': Eq. 7, negative reward, negative delta; 'log': authors' code, positive novelty, positive delta)."
        )
    _check_positive(horizon, "horizon", "pass the episode horizon H of Eq. 7 (or 1.0 for no scaling).")
    _check_positive(eps, "eps", "pass a small positive constant, e.g. eps=1e-8.")
    log_kernel = rbf_log_mean_kernel(
        states, archive_states, sigma2=sigma2, chunk_size=chunk_size, state_chunk_size=state_chunk_size
    )
    if form == "paper":
        return log_kernel.exp().neg_().div_(horizon)
    return torch.logaddexp(log_kernel, log_kernel.new_tensor(math.log(eps))).neg_()


def rbf_sigma2(feature_dim: int, *, gamma: float = RBF_SIGMA2_PER_DIM) -> float:
    """Kernel variance of the authors' code, ``sigma^2 = gamma * feature_dim``.

    Scaling with the dimension keeps the typical logit ``-||s - x||^2 / (2 sigma^2)`` independent of
    ``feature_dim`` for features normalized to ``[-1, 1]``; App. B.6 sweeps ``sigma^2`` and finds 0.02
    robust, which is this rule's per-dimension ``gamma``. E.g. GRF, 18 features x 4 stacked frames:
    ``rbf_sigma2(72) == 1.44``.
    """
    if isinstance(feature_dim, bool) or not isinstance(feature_dim, int) or feature_dim < 1:
        raise ValueError(
            f"feature_dim must be an int >= 1, got {feature_dim!r}; pass the width of the diversity features."
        )
    _check_positive(gamma, "gamma", "pass the per-dimension variance, e.g. gamma=0.02 (App. B.6).")
    return float(gamma) * feature_dim


class WassersteinCritics(torch.nn.Module):
    """``K`` independent critics ``f_1..f_K: R^d -> R``, the dual potentials of Eq. 8, one per archive.

    Each critic is a ReLU MLP (``hidden`` widths, default ``(64, 64)``) with a scalar head. The ``K``
    critics are stored as stacked weights ``(K, d_in, d_out)`` and evaluated together with one batched
    matrix multiply per layer, so SIPO-WD with ``K`` archives costs a few kernel launches per minibatch
    instead of ``K`` separate networks (issue "Performance": the critic updates must not dominate).
    Critics share no parameters; each layer is initialized like ``torch.nn.Linear`` (uniform in
    ``+-1/sqrt(d_in)``).

    The Lipschitz constraint of the dual (``||f||_L <= 1``) is enforced WGAN-style by clipping every
    weight after each optimizer step (:func:`clip_critic_weights_`, Alg. 1 line 26); call it once after
    construction too, since the default initialization exceeds ``WD_WEIGHT_CLIP``.
    """

    def __init__(self, num_critics: int, feature_dim: int, hidden: Sequence[int] = (64, 64)):
        super().__init__()
        for value, name in ((num_critics, "num_critics"), (feature_dim, "feature_dim")):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}; pass the number of archives / feature width.")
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

    def __init__(self, feature_dim: int, hidden: Sequence[int] = (64, 64)):
        super().__init__(1, feature_dim, hidden)

    def forward(self, states: Tensor) -> Tensor:
        """Scores ``f(s)``: shape ``(N,)`` for ``states`` of shape ``(N, d)``."""
        return self.score(0, states)


def clip_critic_weights_(critic: torch.nn.Module, clip: float) -> None:
    """Clip every parameter of ``critic`` to ``[-clip, clip]`` in place (WGAN weight clipping, Alg. 1 line 26)."""
    _check_positive(clip, "clip", f"pass the weight clip, e.g. clip={WD_WEIGHT_CLIP} (Sec. 5.2).")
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
        _check_positive(horizon, "horizon", "pass the episode horizon H of Eq. 8 (or 1.0 for no scaling).")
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
