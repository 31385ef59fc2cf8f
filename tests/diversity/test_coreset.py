"""The coreset RBF reward (rllib_sipo.diversity.coreset) against the exact kernel and brute-force values.

How each test was seen to fail (issue 14), one change to coreset.py at a time: dropping the cells'
spread (``t_perp = t_axis = sigma2``), the axis term (``squared = None``) or the normalizer fails the
formula test, the error bound and the spread test; removing the adjacent-floats guard of the midpoint fails the adjacent-floats test
(and five more, through empty cells); not assigning the states to the tree's cells (labels stay 0) fails
the exactness, summary, error-bound and subsample tests.
"""

import math

import pytest
import torch

from rllib_sipo.diversity import (
    RBF_CORESET_SIZE,
    RBF_ESTIMATORS,
    RBFCoreset,
    build_rbf_coreset,
    rbf_coreset_intrinsic_reward,
    rbf_coreset_log_mean_kernel,
    rbf_intrinsic_reward,
    rbf_log_mean_kernel,
    rbf_sigma2,
)
from rllib_sipo.diversity.coreset import _plan_splits

STACK, POSITION_DIM = 4, 2


def trajectory_archive(num_episodes: int, length: int, seed: int) -> torch.Tensor:
    """Stacked positions of smooth random walks in [-1, 1]^2 (d = 8), like the navigation env's archives."""
    generator = torch.Generator().manual_seed(seed)
    start = torch.rand(num_episodes, 1, POSITION_DIM, generator=generator, dtype=torch.float64) * 2 - 1
    velocity = torch.randn(num_episodes, 1, POSITION_DIM, generator=generator, dtype=torch.float64) * 0.05
    noise = torch.randn(num_episodes, length + STACK, POSITION_DIM, generator=generator, dtype=torch.float64) * 0.01
    steps = torch.arange(length + STACK, dtype=torch.float64)[None, :, None]
    positions = (start + velocity * steps + noise.cumsum(1)).clamp(-1, 1)
    stacked = torch.cat([positions[:, k : k + length] for k in range(STACK)], dim=2)
    return stacked.reshape(-1, STACK * POSITION_DIM)


@pytest.fixture(scope="module")
def walks():
    archive = trajectory_archive(400, 40, seed=0)  # 16,000 states
    near = trajectory_archive(50, 40, seed=1)  # another "policy": some states near the archive, some not
    generator = torch.Generator().manual_seed(2)
    far = torch.rand(500, archive.shape[1], generator=generator, dtype=torch.float64) * 2 - 1
    states, sigma2 = torch.cat([near, far]), rbf_sigma2(archive.shape[1])
    exact = {form: rbf_intrinsic_reward(states, archive, sigma2=sigma2, form=form) for form in ("paper", "log")}
    return archive, states, sigma2, exact


def reward_errors(walks, coreset):
    """Absolute error of the coreset reward against the exact one, per state, for both forms."""
    _, states, sigma2, exact = walks
    return {
        form: (rbf_coreset_intrinsic_reward(states, coreset, sigma2=sigma2, form=form) - exact[form]).abs()
        for form in exact
    }


def test_constants():
    assert RBF_ESTIMATORS == ("exact", "coreset")
    assert RBF_CORESET_SIZE == 4096


def test_exact_when_every_distinct_state_has_its_own_cell():
    generator = torch.Generator().manual_seed(0)
    distinct = torch.rand(30, 5, generator=generator, dtype=torch.float64) * 2 - 1
    archive = torch.cat([distinct, distinct[:10], distinct[:3]])  # duplicates carry weight
    states = torch.rand(20, 5, generator=generator, dtype=torch.float64) * 2 - 1
    coreset = build_rbf_coreset(archive, size=64)
    assert len(coreset) == 30 and coreset.num_states == 43
    assert torch.allclose(coreset.variances, torch.zeros(30, dtype=torch.float64), atol=1e-15)
    assert torch.allclose(coreset.axis_variances, torch.zeros(30, dtype=torch.float64), atol=1e-15)
    assert sorted(torch.round(coreset.log_weights.exp() * 43).tolist()) == [1.0] * 20 + [2.0] * 7 + [3.0] * 3
    for form in ("paper", "log"):
        exact = rbf_intrinsic_reward(states, archive, sigma2=0.3, form=form)
        approx = rbf_coreset_intrinsic_reward(states, coreset, sigma2=0.3, form=form)
        assert torch.allclose(approx, exact, rtol=0, atol=1e-12)


def test_kernel_matches_the_gaussian_mixture_formula():
    """The evaluation itself, cell by cell, with the covariance written out and solved (no expansion):
    ``sum_c w_c sigma^d det(T_c)^(-1/2) exp(-(s - mu_c)^T T_c^(-1) (s - mu_c) / 2)``,
    ``T_c = sigma^2 I + v_c (I - e_c e_c^T) + l_c e_c e_c^T``."""
    archive = trajectory_archive(20, 10, seed=3)
    coreset = build_rbf_coreset(archive, size=16)
    assert float(coreset.axis_variances.max()) > 10 * float(coreset.variances.max()) > 0  # curve pieces
    generator = torch.Generator().manual_seed(4)
    states = torch.rand(7, archive.shape[1], generator=generator, dtype=torch.float64) * 2 - 1
    sigma2, d = 0.2, archive.shape[1]
    eye = torch.eye(d, dtype=torch.float64)
    expected = torch.zeros(len(states), dtype=torch.float64)
    for c in range(len(coreset)):
        e = coreset.axes[c]
        assert float(e.norm()) == pytest.approx(1.0, abs=1e-12)
        outer = torch.outer(e, e)
        t = sigma2 * eye + coreset.variances[c] * (eye - outer) + coreset.axis_variances[c] * outer
        diff = states - coreset.centers[c]
        quad = (diff * torch.linalg.solve(t, diff.T).T).sum(1)
        expected += coreset.log_weights[c].exp() * sigma2 ** (d / 2) / torch.linalg.det(t).sqrt() * torch.exp(-quad / 2)
    out = rbf_coreset_log_mean_kernel(states, coreset, sigma2=sigma2, chunk_size=5, state_chunk_size=3)
    assert torch.allclose(out, expected.log(), rtol=0, atol=1e-12)


def test_axes_are_the_cells_principal_directions():
    """Each axis is the top eigenvector of its cell's covariance, with the variances along and across it
    (to the precision of the power iteration's few steps)."""
    archive = trajectory_archive(20, 10, seed=3)
    coreset = build_rbf_coreset(archive, size=8)
    _, labels = _plan_splits(archive, 8)  # the cells of the tree the coreset was built on
    for c in range(8):
        residual = archive[labels == c] - coreset.centers[c]
        covariance = residual.T @ residual / len(residual)
        values, vectors = torch.linalg.eigh(covariance)
        assert abs(float(vectors[:, -1] @ coreset.axes[c])) == pytest.approx(1.0, abs=1e-5)
        assert float(coreset.axis_variances[c]) == pytest.approx(float(values[-1]), rel=1e-4)
        assert float(coreset.variances[c]) == pytest.approx(float(values[:-1].mean()), rel=1e-4)


def test_cells_summarize_the_archive(walks):
    archive = walks[0]
    coreset = build_rbf_coreset(archive, size=512)
    assert len(coreset) == 512 and coreset.feature_dim == 8 and coreset.num_states == len(archive)
    weights = coreset.log_weights.exp()
    assert float(weights.sum()) == pytest.approx(1.0, abs=1e-12)
    assert torch.allclose((weights[:, None] * coreset.centers).sum(0), archive.mean(0), atol=1e-12)
    # Total second moment = between-cell part + within-cell part (along the axis + across it).
    between = (weights[:, None] * (coreset.centers - archive.mean(0)).square()).sum()
    within = (weights * (coreset.axis_variances + (archive.shape[1] - 1) * coreset.variances)).sum()
    assert float(between + within) == pytest.approx(
        float((archive - archive.mean(0)).square().sum(1).mean()), rel=1e-10
    )


def test_error_bound_at_fixed_size(walks):
    """Against the exact kernel on a 16k-state archive, 2,500 states, C = 1024 (deterministic: no seed).

    Measured here: paper max 8.0e-4, mean 2.4e-4; log max 0.042 nats, mean 0.0077 (C = 256: 4.8e-3 and 0.12).
    """
    errors = reward_errors(walks, build_rbf_coreset(walks[0], size=1024))
    assert float(errors["paper"].max()) < 1.1e-3
    assert float(errors["paper"].mean()) < 3.5e-4
    assert float(errors["log"].max()) < 0.06
    assert float(errors["log"].mean()) < 0.011


def test_error_shrinks_with_the_size(walks):
    maxima = {}
    for size in (256, 1024, 4096):
        errors = reward_errors(walks, build_rbf_coreset(walks[0], size=size))
        maxima[size] = (float(errors["paper"].max()), float(errors["log"].max()))
    for small, large in ((256, 1024), (1024, 4096)):
        assert maxima[large][0] < maxima[small][0] and maxima[large][1] < maxima[small][1]
    assert (
        maxima[256][0] > 1.1e-3 and maxima[256][1] > 0.06
    )  # the bounds of test_error_bound_at_fixed_size would catch a too-small coreset


def test_cell_spread_cuts_the_error(walks):
    """The cells' Gaussians against plain weighted centroids and against isotropic cells (no axis)."""
    coreset = build_rbf_coreset(walks[0], size=1024)
    zeros = torch.zeros_like(coreset.variances)
    centroids = RBFCoreset(coreset.centers, coreset.axes, zeros, zeros, coreset.log_weights, coreset.num_states)
    d = coreset.feature_dim
    mean_variance = (coreset.axis_variances + (d - 1) * coreset.variances) / d
    isotropic = RBFCoreset(
        coreset.centers, coreset.axes, mean_variance, mean_variance, coreset.log_weights, coreset.num_states
    )
    errors = {
        name: reward_errors(walks, c)
        for name, c in (("axis", coreset), ("centroids", centroids), ("isotropic", isotropic))
    }
    # Measured: log-form mean error 0.0077 (axis), 0.016 (centroids), 0.019 (isotropic); paper max 8.0e-4,
    # 2.5e-3, 1.4e-3.
    for other in ("centroids", "isotropic"):
        assert float(errors["axis"]["log"].mean()) < 0.6 * float(errors[other]["log"].mean())
        assert float(errors["axis"]["paper"].max()) < 0.7 * float(errors[other]["paper"].max())


def test_log_form_far_from_the_archive(walks):
    """Where K underflows, the reward is -log(eps), finite, as the exact one.

    Far away the log-kernel's own error grows (here -20,059 against -21,028: a cell's Gaussian has wider
    tails than its states), but both forms saturate there: ``K`` is 0 and the log form is capped by eps.
    """
    archive, _, sigma2, _ = walks
    coreset = build_rbf_coreset(archive.float(), size=256)
    far = torch.full((3, archive.shape[1]), 30.0)
    reward = rbf_coreset_intrinsic_reward(far, coreset, sigma2=sigma2, form="log")
    assert torch.isfinite(reward).all()
    assert torch.allclose(reward, torch.full((3,), -math.log(1e-8)), atol=1e-6)
    log_kernel = rbf_coreset_log_mean_kernel(far, coreset, sigma2=sigma2)
    exact = rbf_log_mean_kernel(far, archive.float(), sigma2=sigma2)
    assert torch.isfinite(log_kernel).all() and bool((log_kernel < -1000).all()) and bool((exact < -1000).all())


def test_float32_matches_float64(walks):
    archive, states, sigma2, _ = walks
    coreset = build_rbf_coreset(archive, size=512)
    out64 = rbf_coreset_intrinsic_reward(states, coreset, sigma2=sigma2, form="log")
    out32 = rbf_coreset_intrinsic_reward(states.float(), coreset.to(dtype=torch.float32), sigma2=sigma2, form="log")
    assert out32.dtype == torch.float32
    assert torch.allclose(out32.double(), out64, atol=1e-4)


@pytest.mark.parametrize("chunk_size, state_chunk_size", [(1, 1), (7, None), (100, 33), (4096, 512)])
def test_chunking_does_not_change_the_result(walks, chunk_size, state_chunk_size):
    archive, states, sigma2, _ = walks
    states = states[::50]  # near and far states, few enough for 1 x 1 blocks
    coreset = build_rbf_coreset(archive, size=128)
    reference = rbf_coreset_log_mean_kernel(states, coreset, sigma2=sigma2, chunk_size=128, state_chunk_size=None)
    out = rbf_coreset_log_mean_kernel(
        states, coreset, sigma2=sigma2, chunk_size=chunk_size, state_chunk_size=state_chunk_size
    )
    assert torch.allclose(out, reference, rtol=0, atol=1e-12)


def test_large_archive_plans_on_a_subsample(walks):
    archive = walks[0]
    coreset = build_rbf_coreset(archive, size=256, plan_states=2000, seed=5)
    assert len(coreset) == 256 and coreset.num_states == len(archive)
    weights = coreset.log_weights.exp()
    assert float(weights.sum()) == pytest.approx(1.0, abs=1e-12)  # every state counted, not only the plan
    assert torch.allclose((weights[:, None] * coreset.centers).sum(0), archive.mean(0), atol=1e-12)
    same = build_rbf_coreset(archive, size=256, plan_states=2000, seed=5)
    assert torch.equal(same.centers, coreset.centers)
    full_plan = reward_errors(walks, build_rbf_coreset(archive, size=256))
    sub_plan = reward_errors(walks, coreset)
    assert float(sub_plan["log"].mean()) < 2.0 * float(full_plan["log"].mean())


def test_adjacent_floats_split():
    low = torch.tensor(1.0)
    high = torch.nextafter(low, torch.tensor(2.0))
    archive = torch.stack([low, high, high]).reshape(3, 1)
    coreset = build_rbf_coreset(archive, size=8)
    assert len(coreset) == 2
    assert sorted(torch.round(coreset.log_weights.exp() * 3).tolist()) == [1.0, 2.0]


def test_one_cell_is_the_whole_archive():
    archive = trajectory_archive(5, 10, seed=6)
    coreset = build_rbf_coreset(archive, size=1)
    assert len(coreset) == 1
    assert torch.allclose(coreset.centers[0], archive.mean(0))


def test_empty_states(walks):
    archive, _, sigma2, _ = walks
    coreset = build_rbf_coreset(archive, size=16)
    assert rbf_coreset_intrinsic_reward(archive[:0], coreset, sigma2=sigma2, form="log").shape == (0,)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"size": 0}, r"size must be an int >= 1, got 0"),
        ({"size": 2.5}, r"size must be an int >= 1, got 2.5"),
        ({"size": True}, r"size must be an int >= 1, got True"),
        ({"plan_states": 0}, r"plan_states must be an int >= 1, got 0"),
        ({"seed": "a"}, r"seed must be an int, got 'a'"),
    ],
)
def test_build_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        build_rbf_coreset(torch.zeros(4, 2), **kwargs)


def test_build_rejects_bad_archives():
    with pytest.raises(ValueError, match="archive_states is empty"):
        build_rbf_coreset(torch.zeros(0, 3))
    with pytest.raises(ValueError, match="NaN or inf"):
        build_rbf_coreset(torch.tensor([[0.0, math.nan]]))
    with pytest.raises(TypeError, match="floating point"):
        build_rbf_coreset(torch.zeros(3, 2, dtype=torch.long))
    with pytest.raises(ValueError, match="must be 2-D"):
        build_rbf_coreset(torch.zeros(3))


def test_reward_validation(walks):
    archive, states, sigma2, _ = walks
    coreset = build_rbf_coreset(archive, size=16)
    with pytest.raises(ValueError, match="feature_dim 3 but the coreset has 8"):
        rbf_coreset_intrinsic_reward(states[:, :3], coreset, sigma2=sigma2, form="log")
    with pytest.raises(TypeError, match="pass the RBFCoreset"):
        rbf_coreset_intrinsic_reward(states, archive, sigma2=sigma2, form="log")
    with pytest.raises(ValueError, match="form='exp' is not an RBF reward form"):
        rbf_coreset_intrinsic_reward(states, coreset, sigma2=sigma2, form="exp")
    with pytest.raises(ValueError, match="sigma2 must be a finite number > 0"):
        rbf_coreset_intrinsic_reward(states, coreset, sigma2=0.0, form="log")
    with pytest.raises(ValueError, match="NaN or inf"):
        rbf_coreset_intrinsic_reward(torch.full((1, 8), math.inf), coreset, sigma2=sigma2, form="log")
    with pytest.raises(ValueError, match="chunk_size must be an int >= 1"):
        rbf_coreset_intrinsic_reward(states, coreset, sigma2=sigma2, form="log", chunk_size=0)
