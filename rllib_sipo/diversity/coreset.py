"""An RBF intrinsic reward whose cost does not grow with the archive: a Gaussian coreset (issue 14).

The exact reward of :mod:`rllib_sipo.diversity.rbf` (Eq. 7, both forms) costs ``O(M d)`` per state for an
archive of ``M`` states. Archives of long runs hold millions of states, so the exact kernel either
subsamples them away or dominates the iteration. This module summarizes an archive once into at most
``C`` weighted cells and evaluates the kernel mean against the cells: ``O(C d)`` per state, whatever ``M``.

Why a coreset and not random Fourier features. The authors' log form ``-log(K(s) + eps)`` with
``eps = 1e-8`` needs ``K`` to a small *relative* error wherever ``K > ~eps``: a state five kernel widths
from the archive has ``K ~ 1e-6`` and a novelty of ~14 nats. Random Fourier features estimate ``K`` with
an *absolute* error of order ``1/sqrt(F)`` (0.01 at ``F = 4096``), can return ``K <= 0``, and on this
package's navigation archives give log-form rewards off by 12-14 nats (``benchmarks/intrinsic_reward.py
--part accuracy``). A coreset keeps the kernel a positive mixture of the archive's own mass, so its error
is relative: far from the archive both ``K`` and its error vanish together.

The summary (:func:`build_rbf_coreset`). The archive is cut by a k-d tree: each round splits the cells
with the widest bounding box (greedy, so the largest cell extent shrinks first, whatever the cell's
count) at the midpoint of their widest dimension, until there are ``C`` cells or every cell holds copies
of one state. Each cell ``c`` keeps its share of the archive ``w_c = n_c / M``, its mean ``mu_c``, its
principal axis ``e_c`` (power iteration on the cell's covariance), the variance ``l_c`` of its states
along ``e_c`` and their mean variance ``v_c`` across it (over the other ``d - 1`` directions).

The kernel (:func:`rbf_coreset_log_mean_kernel`). Each cell's states are replaced by a Gaussian with the
same mean and that covariance, ``Sigma_c = v_c I + (l_c - v_c) e_c e_c^T``, whose kernel mean is closed
form (the RBF kernel convolved with a Gaussian is a Gaussian of covariance ``T_c = sigma^2 I + Sigma_c``):

    ``K(s) ~= sum_c w_c sigma^d det(T_c)^(-1/2) exp(-(s - mu_c)^T T_c^(-1) (s - mu_c) / 2)``, with
    ``(s - mu)^T T^(-1) (s - mu) = ||s - mu||^2 / t_perp - (1 / t_perp - 1 / t_axis) ((s - mu) . e)^2``,
    ``t_perp = sigma^2 + v``, ``t_axis = sigma^2 + l``.

It is exact for cells of identical states (``l_c = v_c = 0``), so a coreset with at least as many cells
as the archive has distinct states reproduces the exact kernel. Why the axis: an archive holds
trajectories, so a cell is mostly a short piece of a curve, and the states scored against it often lie
along that curve; an isotropic Gaussian with the same mean squared spread underestimates the kernel
there, a systematic error that adds up over an episode's ``D_j``. Measured on the navigation archives at
``C = 1024`` (the archives of ``benchmarks/intrinsic_reward.py --part accuracy``): mean log-form error
0.0068 nats with the axis, 0.024 with isotropic cells, 0.034 with plain weighted centroids. Each
logit stays ``<= 0`` (a log kernel plus a log weight), so the blocked, underflow-safe logsumexp of the
exact kernel (:func:`~rllib_sipo.diversity.rbf.log_sum_exp_of_factors`) does the work: one matrix product
for the isotropic part and one for the axis term per block, about twice the exact kernel's cost per
cell (and the axis product is skipped when every cell is a single state).

The cells do not depend on ``sigma^2``: one coreset serves any kernel width. Their error does: it is small
when the cells are narrow next to ``sigma``; ``benchmarks/intrinsic_reward.py`` measures it against the
exact kernel as a function of ``C`` on real archives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from rllib_sipo.diversity.checks import check_positive
from rllib_sipo.diversity.rbf import (
    RBF_LOG_EPS,
    _as_float_matrix,
    check_chunks,
    check_reward_form,
    log_sum_exp_of_factors,
    rbf_reward_from_log_kernel,
)

__all__ = [
    "RBF_CORESET_PLAN_STATES",
    "RBF_CORESET_SIZE",
    "RBF_ESTIMATORS",
    "RBF_ESTIMATOR_CORESET",
    "RBF_ESTIMATOR_EXACT",
    "RBFCoreset",
    "build_rbf_coreset",
    "rbf_coreset_intrinsic_reward",
    "rbf_coreset_log_mean_kernel",
]

#: The RBF reward's kernel mean over every archived state (:func:`~rllib_sipo.diversity.rbf.rbf_intrinsic_reward`).
RBF_ESTIMATOR_EXACT = "exact"
#: The RBF reward's kernel mean over the archive's coreset (this module).
RBF_ESTIMATOR_CORESET = "coreset"
#: The names ``SIPOConfig.training(rbf_estimator=...)`` accepts.
RBF_ESTIMATORS = (RBF_ESTIMATOR_EXACT, RBF_ESTIMATOR_CORESET)
#: Default number of cells ``C``: on this package's navigation archives (README, "Intrinsic rewards whose cost
#: does not grow with the archive") the reward's error at 4096 cells is at most 3.6e-4 (paper form) and 0.029
#: nats (log form, mean 0.002), and every episode's D_j is within 0.3%.
RBF_CORESET_SIZE = 4096
#: Archives larger than this choose their split planes on a uniform subsample of this many states (then
#: every state is assigned to its cell and counted): the tree costs O(plan d) per round, not O(M d).
RBF_CORESET_PLAN_STATES = 1 << 18
#: Archive rows per pass when the cells' means and variances are accumulated (bounds the float64 copy).
_ACCUMULATE_ROWS = 1 << 20
#: Power-iteration steps for each cell's principal axis (a curve piece's axis dominates: a few suffice).
_AXIS_ITERATIONS = 6


@dataclass(frozen=True)
class RBFCoreset:
    """A weighted Gaussian summary of one archive (see the module docstring); build it with :func:`build_rbf_coreset`.

    Per cell (``C`` of them): ``centers`` ``(C, d)``, the mean state; ``axes`` ``(C, d)``, the unit principal
    axis; ``axis_variances`` ``(C,)``, the states' variance along it; ``variances`` ``(C,)``, their mean
    variance across it (over the other ``d - 1`` directions); ``log_weights`` ``(C,)``,
    ``log(cell count / num_states)`` (they logsumexp to 0). ``num_states``: ``M``, the archive's size.
    """

    centers: Tensor
    axes: Tensor
    axis_variances: Tensor
    variances: Tensor
    log_weights: Tensor
    num_states: int

    def __len__(self) -> int:
        return self.centers.shape[0]

    @property
    def feature_dim(self) -> int:
        return self.centers.shape[1]

    def to(self, device=None, dtype=None) -> "RBFCoreset":
        """The same coreset on ``device`` in ``dtype`` (no copy when they already match)."""
        return RBFCoreset(
            centers=self.centers.to(device=device, dtype=dtype),
            axes=self.axes.to(device=device, dtype=dtype),
            axis_variances=self.axis_variances.to(device=device, dtype=dtype),
            variances=self.variances.to(device=device, dtype=dtype),
            log_weights=self.log_weights.to(device=device, dtype=dtype),
            num_states=self.num_states,
        )


def _check_size(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an int >= 1, got {value!r}; pass e.g. {name}={RBF_CORESET_SIZE}.")
    return value


def _plan_splits(plan: Tensor, size: int) -> tuple[list[tuple[Tensor, Tensor, Tensor]], Tensor]:
    """The k-d tree's split rounds on ``plan`` states, and each plan state's cell.

    Per round, ``(next cell id, dim, threshold)`` per cell.

    Round ``r`` starts with ``n`` cells; ``next cell id[p]`` is the id of the child that cell ``p``'s states
    above ``threshold[p]`` along ``dim[p]`` move to (``-1`` and ``+inf``: ``p`` does not split). The cells
    with the widest bounding box split first, at the midpoint of that box's widest dimension; a cell of
    identical states (width 0) never splits, so both children of a split are never empty.
    """
    d = plan.shape[1]
    labels = torch.zeros(plan.shape[0], dtype=torch.long, device=plan.device)
    rounds = []
    n = 1
    while n < size:
        index = labels[:, None].expand(-1, d)
        low = plan.new_full((n, d), math.inf).scatter_reduce_(0, index, plan, "amin")
        high = plan.new_full((n, d), -math.inf).scatter_reduce_(0, index, plan, "amax")
        width, dim = (high - low).max(dim=1)
        k = min(size - n, int((width > 0).sum()))
        if k == 0:
            break
        split = torch.topk(width, k).indices
        low_d = low.gather(1, dim[:, None]).squeeze(1)
        high_d = high.gather(1, dim[:, None]).squeeze(1)
        middle = low_d + 0.5 * (high_d - low_d)
        # Adjacent floats: the midpoint may round up to the top, which would leave the upper child empty.
        middle = torch.where(middle >= high_d, low_d, middle)
        threshold = plan.new_full((n,), math.inf)
        threshold[split] = middle[split]
        child = torch.full((n,), -1, dtype=torch.long, device=plan.device)
        child[split] = torch.arange(n, n + k, device=plan.device)
        rounds.append((child, dim, threshold))
        labels = _descend(plan, labels, child, dim, threshold)
        n += k
    return rounds, labels


def _descend(states: Tensor, labels: Tensor, child: Tensor, dim: Tensor, threshold: Tensor) -> Tensor:
    """One round of the tree: each state above its cell's threshold moves to that cell's new child."""
    above = states.gather(1, dim[labels][:, None]).squeeze(1) > threshold[labels]
    return torch.where(above, child[labels], labels)


def build_rbf_coreset(
    archive_states,
    *,
    size: int = RBF_CORESET_SIZE,
    plan_states: int = RBF_CORESET_PLAN_STATES,
    seed: int = 0,
) -> RBFCoreset:
    """Summarize ``archive_states`` ``(M, d)`` into at most ``size`` weighted Gaussian cells (module docstring).

    Built once per archive (and feature normalization); the result lives on the archive's device, in its
    dtype (sums are accumulated in float64). Cost: ``O(P d log C)`` for the split planes and ``O(P d)`` per
    power-iteration step of the axes, with ``P = min(M, plan_states)``, plus ``O(M (d + log C))`` to assign
    and count every state. With ``M <= plan_states`` the tree is built on every state and the result is
    deterministic; larger archives plan on a uniform subsample drawn with ``seed`` (the splits and the axes
    come from it; every state is still counted in its cell's weight, mean and variances).
    """
    archive = _as_float_matrix(archive_states, "archive_states")
    size = _check_size(size, "size")
    plan_states = _check_size(plan_states, "plan_states")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"seed must be an int, got {seed!r}; pass e.g. seed=0.")
    m, d = archive.shape
    if m == 0:
        raise ValueError(
            "archive_states is empty (0 rows); a coreset summarizes the states of a finished policy. "
            "Pass a non-empty archive, or skip this archive."
        )
    if not bool(torch.isfinite(archive).all()):
        raise ValueError("archive_states contains NaN or inf; the intrinsic reward needs finite features.")

    plan = archive
    if m > plan_states:
        generator = torch.Generator(device="cpu").manual_seed(seed)
        plan = archive[torch.randperm(m, generator=generator)[:plan_states].to(archive.device)]
    rounds, plan_labels = _plan_splits(plan, size)
    labels = plan_labels
    if plan is not archive:
        labels = torch.zeros(m, dtype=torch.long, device=archive.device)
        for child, dim, threshold in rounds:
            labels = _descend(archive, labels, child, dim, threshold)
    num_cells = int(labels.max()) + 1

    counts = torch.bincount(labels, minlength=num_cells).to(torch.float64)
    sums = archive.new_zeros((num_cells, d), dtype=torch.float64)
    for rows in _row_chunks(m):
        sums.index_add_(0, labels[rows], archive[rows].to(torch.float64))
    centers = sums / counts[:, None]
    axes = _principal_axes(plan, plan_labels, centers)
    spread = archive.new_zeros(num_cells, dtype=torch.float64)
    along = archive.new_zeros(num_cells, dtype=torch.float64)
    for rows in _row_chunks(m):
        residual = archive[rows].to(torch.float64) - centers[labels[rows]]
        spread.index_add_(0, labels[rows], residual.square().sum(1))
        along.index_add_(0, labels[rows], (residual * axes[labels[rows]]).sum(1).square())
    total = spread / counts  # mean squared distance to the center
    axis_variances = along / counts
    variances = (total - axis_variances).clamp_(min=0.0) / max(d - 1, 1) if d > 1 else torch.zeros_like(total)
    # An axis that is not the widest direction (an isotropic cell, an unconverged iteration): isotropic cell.
    isotropic = axis_variances < variances
    axis_variances = torch.where(isotropic, total / d, axis_variances)
    variances = torch.where(isotropic, total / d, variances)
    return RBFCoreset(
        centers=centers.to(archive.dtype),
        axes=axes.to(archive.dtype),
        axis_variances=axis_variances.to(archive.dtype),
        variances=variances.to(archive.dtype),
        log_weights=(counts / m).log().to(archive.dtype),
        num_states=m,
    )


def _row_chunks(m: int):
    return (slice(start, start + _ACCUMULATE_ROWS) for start in range(0, m, _ACCUMULATE_ROWS))


def _principal_axes(plan: Tensor, labels: Tensor, centers: Tensor) -> Tensor:
    """Each cell's unit principal axis, by power iteration on the covariance of its ``plan`` states.

    Starts from the axis of the cell's largest per-dimension variance; ``_AXIS_ITERATIONS`` steps of
    ``e <- sum_x ((x - mu) . e) (x - mu)``, normalized, on the residuals ``x - mu`` in the plan's dtype
    (an axis needs no float64). A cell of identical states keeps its start axis (its variances are 0, so
    the axis does not matter).
    """
    num_cells, d = centers.shape
    residual = plan - centers.to(plan.dtype)[labels]
    axes = residual.new_zeros((num_cells, d))
    per_dim = residual.new_zeros((num_cells, d)).index_add_(0, labels, residual.square())
    axes.scatter_(1, per_dim.argmax(dim=1, keepdim=True), 1.0)
    for _ in range(_AXIS_ITERATIONS):
        projection = (residual * axes[labels]).sum(1, keepdim=True)
        step = residual.new_zeros((num_cells, d)).index_add_(0, labels, projection * residual)
        norm = step.norm(dim=1, keepdim=True)
        axes = torch.where(norm > 0, step / norm.clamp(min=torch.finfo(norm.dtype).tiny), axes)
    return axes.to(centers.dtype)


def _coreset_logit_factors(states: Tensor, coreset: RBFCoreset, sigma2: float):
    """Augmented ``a, b`` and the squared form ``(p, q)`` with ``a @ b.T + (p @ q.T)^2`` = each cell's logit.

    The logit is ``log w + (d-1)/2 log(sigma2 / t_perp) + 1/2 log(sigma2 / t_axis) - ||s - mu||^2 / (2 t_perp)
    + g ((s - mu) . e)^2`` with ``g = (1 / t_perp - 1 / t_axis) / 2 >= 0`` (module docstring). The isotropic part is
    ``[s, -|s|^2 / 2, 1, 0] . [mu / t_perp, 1 / t_perp, log w + lognorm - |mu|^2 / (2 t_perp), 1]`` (the last
    column pair carries the logsumexp's per-row shift); the axis term is ``([s, 1] . [sqrt(g) e,
    -sqrt(g) mu.e])^2``, or None when every cell is a single state. Both sides are centred on the archive
    mean (the weighted mean of the centers) to shrink the norms and the cancellation error.
    """
    d = states.shape[1]
    weights = coreset.log_weights.exp()
    center = (weights[:, None] * coreset.centers).sum(0) / weights.sum()
    s = states - center
    mu = coreset.centers - center
    t_perp = coreset.variances + sigma2
    t_axis = coreset.axis_variances + sigma2
    log_norm = 0.5 * ((d - 1) * (math.log(sigma2) - t_perp.log()) + (math.log(sigma2) - t_axis.log()))
    constant = coreset.log_weights + log_norm - mu.square().sum(1) / (2.0 * t_perp)
    ones_s, ones_c = torch.ones_like(s[:, :1]), torch.ones_like(t_perp[:, None])
    a = torch.cat([s, -0.5 * s.square().sum(1, keepdim=True), ones_s, torch.zeros_like(ones_s)], dim=1)
    b = torch.cat([mu / t_perp[:, None], 1.0 / t_perp[:, None], constant[:, None], ones_c], dim=1)
    root_g = (0.5 * (1.0 / t_perp - 1.0 / t_axis)).clamp_(min=0.0).sqrt_()
    if not bool((root_g > 0).any()):
        return a, b, None
    p = torch.cat([s, ones_s], dim=1)
    q = torch.cat([root_g[:, None] * coreset.axes, -(root_g * (mu * coreset.axes).sum(1))[:, None]], dim=1)
    return a, b, (p, q)


def rbf_coreset_log_mean_kernel(
    states,
    coreset: RBFCoreset,
    *,
    sigma2: float,
    chunk_size: int = 1024,
    state_chunk_size: int | None = 512,
) -> Tensor:
    """The coreset's estimate of ``log K(s) = log mean_x exp(-||s - x||^2 / (2 sigma2))`` per row; shape ``(N,)``.

    The counterpart of :func:`~rllib_sipo.diversity.rbf.rbf_log_mean_kernel` (same blocking, same
    underflow safety, ``chunk_size`` now counting cells): ``O(N C d)`` work whatever the archive's size,
    about twice the exact kernel's per cell (two matrix products per block).
    The coreset is moved to ``states``' device and dtype (keep it there to avoid a copy per call).
    """
    states = _as_float_matrix(states, "states")
    if not isinstance(coreset, RBFCoreset):
        raise TypeError(
            f"coreset is a {type(coreset).__name__}; pass the RBFCoreset that build_rbf_coreset(archive) returns."
        )
    if states.shape[1] != coreset.feature_dim:
        raise ValueError(
            f"states have feature_dim {states.shape[1]} but the coreset has {coreset.feature_dim}; both must "
            "use the same feature pipeline (same features, normalization and frame stacking)."
        )
    if not bool(torch.isfinite(states).all()):
        raise ValueError("states contains NaN or inf; the intrinsic reward needs finite features.")
    check_positive(sigma2, "sigma2", "pass a positive kernel variance, e.g. sigma2=rbf_sigma2(feature_dim).")
    check_chunks(chunk_size, state_chunk_size)
    n = states.shape[0]
    if n == 0:
        return states.new_empty(0)
    coreset = coreset.to(device=states.device, dtype=states.dtype)
    a, b, squared = _coreset_logit_factors(states, coreset, float(sigma2))
    row_block = n if state_chunk_size is None else min(state_chunk_size, n)
    col_block = min(chunk_size, len(coreset))
    return log_sum_exp_of_factors(a, b, shift_column=-1, row_block=row_block, col_block=col_block, squared=squared)


def rbf_coreset_intrinsic_reward(
    states,
    coreset: RBFCoreset,
    *,
    sigma2: float,
    form: str,
    horizon: float = 1.0,
    eps: float = RBF_LOG_EPS,
    chunk_size: int = 1024,
    state_chunk_size: int | None = 512,
) -> Tensor:
    """The RBF intrinsic reward (Eq. 7 or the authors' log form) of each row of ``states`` from a coreset.

    Same forms and arguments as :func:`~rllib_sipo.diversity.rbf.rbf_intrinsic_reward`, with the archive
    replaced by its :class:`RBFCoreset`.
    """
    check_reward_form(form, horizon, eps)
    log_kernel = rbf_coreset_log_mean_kernel(
        states, coreset, sigma2=sigma2, chunk_size=chunk_size, state_chunk_size=state_chunk_size
    )
    return rbf_reward_from_log_kernel(log_kernel, form=form, horizon=horizon, eps=eps)
