"""RBF-kernel intrinsic reward of SIPO-RBF (paper Sec. 5.2, Eq. 7; Alg. 1 line 16).

Pure torch, no Ray imports: every function works on whatever device and floating dtype its inputs
have, and is unit-tested against brute-force values in ``tests/diversity/test_rbf.py``.

The intrinsic reward of a state ``s`` visited by the policy being trained is measured against the
archive ``X_j`` of states visited by an earlier policy ``j``, with
``K(s) = mean_{x in X_j} exp(-||s - x||^2 / (2 sigma^2))``, in one of two forms
(``rbf_intrinsic_reward(..., form=...)``):

- ``form="paper"``: Eq. 7 as written, ``r = -K(s) / H``. The reward lies in ``[-1/H, 0]``: negative,
  and closer to 0 the more novel the state. The per-episode diversity ``D_j = sum_h r_h`` is then
  negative too, so the threshold ``delta`` of the constraint ``D_j >= delta`` must be negative
  (e.g. ``delta = -0.3`` asks that the mean kernel similarity stay below 0.3).
- ``form="log"``: the authors' public code, ``r = -log(K(s) + eps)``. A positive "novelty" in
  ``[-log(1 + eps), -log(eps)]``, so ``D_j`` and ``delta`` are positive. The log keeps a useful
  gradient far from the archive, where ``K`` vanishes and the paper form saturates at 0. Computed
  from ``log K`` (never from ``K``), so it stays finite and accurate where ``K`` underflows.

The authors' code also min-max normalizes features to ``[-1, 1]`` and uses ``sigma^2 = 0.02 *
feature_dim`` (:func:`rbf_sigma2`); App. B.6 sweeps ``sigma^2`` and reports 0.02 as robust.
``RBF_REWARD_FORMS`` lists the accepted form names; which one a tuned example uses is stated in
its YAML file.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from rllib_sipo.diversity.checks import check_positive

RBF_REWARD_FORMS = ("paper", "log")

#: Per-dimension kernel variance of the authors' code: ``sigma^2 = RBF_SIGMA2_PER_DIM * feature_dim``.
RBF_SIGMA2_PER_DIM = 0.02
#: ``eps`` inside ``-log(K + eps)`` of the log form: caps the reward at ``-log(eps)`` (about 18.4). The
#: authors' code uses 1e-5 (cap about 11.5): the two differ where the mean kernel falls below ~1e-4.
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
    term, paired with a column of ones in ``b``) is where :func:`log_sum_exp_of_factors` folds a per-row
    shift in for free.
    """
    center = archive.mean(dim=0)
    s = states - center
    x = archive - center
    scale = 0.5 / sigma2
    a = torch.cat([s * (2.0 * scale), -scale * s.square().sum(1, keepdim=True), torch.ones_like(s[:, :1])], dim=1)
    b = torch.cat([x, torch.ones_like(x[:, :1]), -scale * x.square().sum(1, keepdim=True)], dim=1)
    return a, b


def _add_squared_form(logits: Tensor, p_rows: Tensor, q_chunk: Tensor, buffer: Tensor) -> None:
    """``logits += (p_rows @ q_chunk.T) ** 2`` in place, with ``buffer`` as scratch (one extra product, one pass)."""
    projection = torch.mm(p_rows, q_chunk.T, out=buffer[: logits.numel()].view_as(logits))
    logits.addcmul_(projection, projection)


def _log_sum_exp_running_max(a: Tensor, b: Tensor, chunk_size: int, squared: tuple[Tensor, Tensor] | None) -> Tensor:
    """``logsumexp`` over the rows of ``b`` of the clamped logits ``a @ b.T (+ squared form)``, with a running
    (per-row max) logsumexp over chunks of ``b``.

    Two passes more per chunk than the fast path of :func:`log_sum_exp_of_factors` (row max, shift), but no
    assumption at all about the range of the logits: used for the rows the fast path flags.
    """
    n = a.shape[0]
    run_max = a.new_full((n,), -math.inf)
    run_sum = a.new_zeros(n)
    for start in range(0, b.shape[0], chunk_size):
        logits = a @ b[start : start + chunk_size].T
        if squared is not None:
            _add_squared_form(logits, squared[0], squared[1][start : start + chunk_size], torch.empty_like(logits))
        logits.clamp_(max=0.0)
        chunk_max = logits.amax(dim=1)
        new_max = torch.maximum(run_max, chunk_max)
        run_sum = run_sum * torch.exp(run_max - new_max) + logits.sub_(new_max[:, None]).exp_().sum(1)
        run_max = new_max
    return run_sum.log() + run_max


def log_sum_exp_of_factors(
    a: Tensor,
    b: Tensor,
    *,
    shift_column: int,
    row_block: int,
    col_block: int,
    squared: tuple[Tensor, Tensor] | None = None,
) -> Tensor:
    """``log sum_c exp(min(a_s . b_c [+ (p_s . q_c)^2], 0))`` for every row ``s`` of ``a`` (shape ``(N,)``), blocked.

    The engine of every RBF kernel mean here: the exact one (:func:`rbf_log_mean_kernel`) and the
    coreset one (:mod:`rllib_sipo.diversity.coreset`, which adds the squared form ``squared = (p, q)``).
    Callers pass augmented factors whose logit is ``<= 0`` in exact arithmetic (a log kernel plus a log
    weight), so the clamp at 0 only removes rounding; column ``shift_column`` of ``a`` must pair with a
    column of ones in ``b``, so that adding ``-shift`` to it shifts every logit of that row by ``-shift``.
    ``a`` is modified in place there (and restored for the rows that need the slow path).

    The loop runs over ``col_block`` rows of ``b`` (outer) and ``row_block`` rows of ``a`` (inner); peak
    extra memory is one ``row_block x col_block`` block (two with ``squared``). Chunks are combined by a
    logsumexp whose per-row shift is the exact row maximum over the first chunk of ``b``: every row's sum
    then holds a term equal to 1, so it cannot underflow, and the shift is folded into the matrix product,
    so later chunks need only clamp, exp and a row sum. A row whose later chunk is so much larger that the
    sum overflows (more than ``log(finfo.max)`` above the first chunk's best, about 88 nats in float32) is
    recomputed with a fully running-max logsumexp. Both paths are exact up to rounding; the result does not
    depend on the block sizes beyond rounding.
    """
    n, m = a.shape[0], b.shape[0]
    buffer = a.new_empty(row_block * col_block)
    scratch = a.new_empty(row_block * col_block) if squared is not None else None
    shift = a.new_empty(n)
    total = a.new_empty(n)
    unshifted = a[:, shift_column].clone()
    for col in range(0, m, col_block):
        b_chunk = b[col : col + col_block]
        for row in range(0, n, row_block):
            rows = slice(row, row + row_block)
            a_rows = a[rows]
            block = buffer[: a_rows.shape[0] * b_chunk.shape[0]].view(a_rows.shape[0], b_chunk.shape[0])
            logits = torch.mm(a_rows, b_chunk.T, out=block)
            if squared is not None:
                _add_squared_form(logits, squared[0][rows], squared[1][col : col + col_block], scratch)
            if col == 0:
                shift[rows] = logits.clamp_(max=0.0).amax(dim=1)
                total[rows] = logits.sub_(shift[rows, None]).exp_().sum(1)
            else:
                # The shifted logit's upper bound 0 is -shift after the shift: clamping there is the clamp at 0.
                logits.clamp_(max=-shift[rows, None])
                total[rows] += logits.exp_().sum(1)
        if col == 0:
            a[:, shift_column] -= shift
    log_sum = total.log() + shift

    overflowed = ~torch.isfinite(log_sum)
    if bool(overflowed.any()):
        a_rows = a[overflowed]
        a_rows[:, shift_column] = unshifted[overflowed]
        rows_squared = None if squared is None else (squared[0][overflowed], squared[1])
        log_sum[overflowed] = _log_sum_exp_running_max(a_rows, b, col_block, rows_squared)
    return log_sum


def check_chunks(chunk_size: int, state_chunk_size: int | None) -> None:
    """Validate the block sizes of :func:`rbf_log_mean_kernel` and its coreset counterpart."""
    _check_chunk(chunk_size, "chunk_size")
    _check_chunk(state_chunk_size, "state_chunk_size", allow_none=True)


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
    clamped at 0 (squared distances clamped at 0 against rounding), then combined by the blocked
    logsumexp of :func:`log_sum_exp_of_factors`. The loop runs over archive chunks (outer) and state
    chunks (inner); peak extra memory is one block, ``state_chunk_size x chunk_size`` elements
    (``N x chunk_size`` when ``state_chunk_size`` is None), never ``N x archive size``. The result for each
    row does not depend on the chunk sizes beyond rounding. The rounding of the expanded squared distance
    is about ``finfo.eps * |s - mean(X)|^2 / (2 sigma2)`` nats per logit (features are centred on the
    archive mean first); e.g. at most ~1e-5 in float32 for 72 features in ``[-1, 1]`` with
    ``sigma2 = rbf_sigma2(72)``. Use float64 inputs where that matters.

    The cost is ``O(N M d)`` for an archive of ``M`` states; :mod:`rllib_sipo.diversity.coreset` gives a
    summary of the archive whose cost does not grow with ``M``.

    Args:
        states: ``(N, d)`` floating point tensor; its device and dtype are used throughout.
        archive_states: ``(M, d)``, ``M >= 1``; moved to ``states``' device and dtype (no copy when they
            already match; keep the archive there to avoid a copy per call).
        sigma2: kernel variance ``sigma^2 > 0`` (see :func:`rbf_sigma2`).
        chunk_size: archive rows per block.
        state_chunk_size: state rows per block, or None for all states in one block. The defaults make a
            block 512 x 1024 (2 MiB in float32) whatever the batch size: small enough that the clamp, exp
            and row-sum passes stay in cache (``benchmarks/intrinsic_reward.py --tune`` times other sizes).
    """
    states, archive = _check_states_and_archive(states, archive_states)
    check_positive(sigma2, "sigma2", "pass a positive kernel variance, e.g. sigma2=rbf_sigma2(feature_dim).")
    check_chunks(chunk_size, state_chunk_size)
    n, m = states.shape[0], archive.shape[0]
    if n == 0:
        return states.new_empty(0)
    row_block = n if state_chunk_size is None else min(state_chunk_size, n)
    a, b = _kernel_logit_factors(states, archive, sigma2)
    log_sum = log_sum_exp_of_factors(a, b, shift_column=-2, row_block=row_block, col_block=min(chunk_size, m))
    return log_sum - math.log(m)


def check_reward_form(form: str, horizon: float, eps: float) -> None:
    """Validate the arguments shared by every RBF reward (exact or coreset) before anything is computed."""
    if form not in RBF_REWARD_FORMS:
        raise ValueError(
            f"form={form!r} is not an RBF reward form; choose one of {RBF_REWARD_FORMS} "
            "('paper': Eq. 7, negative reward, negative delta; 'log': authors' code, positive novelty, positive delta)."
        )
    check_positive(horizon, "horizon", "pass the episode horizon H of Eq. 7 (or 1.0 for no scaling).")
    check_positive(eps, "eps", "pass a small positive constant, e.g. eps=1e-8.")


def rbf_reward_from_log_kernel(
    log_kernel: Tensor, *, form: str, horizon: float = 1.0, eps: float = RBF_LOG_EPS
) -> Tensor:
    """The RBF reward of either form (Eq. 7 or the authors' log form) from ``log K(s)``; see :func:`rbf_intrinsic_reward`."""
    check_reward_form(form, horizon, eps)
    if form == "paper":
        return log_kernel.exp().neg_().div_(horizon)
    return torch.logaddexp(log_kernel, log_kernel.new_tensor(math.log(eps))).neg_()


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
    check_reward_form(form, horizon, eps)
    log_kernel = rbf_log_mean_kernel(
        states, archive_states, sigma2=sigma2, chunk_size=chunk_size, state_chunk_size=state_chunk_size
    )
    return rbf_reward_from_log_kernel(log_kernel, form=form, horizon=horizon, eps=eps)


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
    check_positive(gamma, "gamma", "pass the per-dimension variance, e.g. gamma=0.02 (App. B.6).")
    return float(gamma) * feature_dim
