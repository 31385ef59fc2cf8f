"""Unit tests of the intrinsic-reward math (rllib_sipo.diversity) against brute-force values."""

import math

import pytest
import torch

from rllib_sipo.diversity import (
    RBF_REWARD_FORMS,
    WD_REWARD_FORMS,
    WD_WEIGHT_CLIP,
    WassersteinCritic,
    WassersteinCritics,
    clip_critic_weights_,
    rbf_intrinsic_reward,
    rbf_log_mean_kernel,
    rbf_sigma2,
    wasserstein_critic_loss,
    wd_intrinsic_reward,
)

N_STATES, N_ARCHIVE, DIM = 23, 37, 5


def brute_force_mean_kernel(states, archive, sigma2):
    """Mean RBF kernel with a double Python loop over plain floats: the definition of Eq. 7."""
    rows = states.tolist()
    cols = archive.tolist()
    means = []
    for s in rows:
        total = 0.0
        for x in cols:
            total += math.exp(-sum((si - xi) ** 2 for si, xi in zip(s, x)) / (2.0 * sigma2))
        means.append(total / len(cols))
    return torch.tensor(means, dtype=torch.float64)


@pytest.fixture(scope="module")
def data():
    generator = torch.Generator().manual_seed(0)
    states = torch.rand(N_STATES, DIM, generator=generator, dtype=torch.float64) * 2 - 1
    archive = torch.rand(N_ARCHIVE, DIM, generator=generator, dtype=torch.float64) * 2 - 1 + 0.3
    sigma2 = 0.4
    return states, archive, sigma2, brute_force_mean_kernel(states, archive, sigma2)


def test_brute_force_reference_is_not_trivial(data):
    _, _, _, kernel = data
    assert kernel.min() > 1e-6
    assert kernel.max() < 0.9
    assert kernel.std() > 0.02


@pytest.mark.parametrize("chunk_size", [1, 5, N_ARCHIVE, 4096])
@pytest.mark.parametrize("state_chunk_size", [None, 1, 4, N_STATES, 1024])
def test_log_mean_kernel_matches_brute_force(data, chunk_size, state_chunk_size):
    states, archive, sigma2, kernel = data
    out = rbf_log_mean_kernel(states, archive, sigma2=sigma2, chunk_size=chunk_size, state_chunk_size=state_chunk_size)
    assert out.shape == (N_STATES,)
    assert out.dtype == torch.float64
    torch.testing.assert_close(out, kernel.log(), rtol=1e-5, atol=0)


@pytest.mark.parametrize("chunk_size", [3, N_ARCHIVE, 100])
def test_paper_form_matches_brute_force(data, chunk_size):
    states, archive, sigma2, kernel = data
    horizon = 7.0
    out = rbf_intrinsic_reward(states, archive, sigma2=sigma2, form="paper", horizon=horizon, chunk_size=chunk_size)
    torch.testing.assert_close(out, -kernel / horizon, rtol=1e-5, atol=0)
    assert (out < 0).all()


@pytest.mark.parametrize("chunk_size", [3, N_ARCHIVE, 100])
def test_log_form_matches_brute_force(data, chunk_size):
    states, archive, sigma2, kernel = data
    eps = 1e-3
    out = rbf_intrinsic_reward(states, archive, sigma2=sigma2, form="log", eps=eps, chunk_size=chunk_size)
    torch.testing.assert_close(out, -torch.log(kernel + eps), rtol=1e-5, atol=0)
    assert (out > 0).all()


def test_forms_rank_states_the_same_way(data):
    states, archive, sigma2, _ = data
    paper = rbf_intrinsic_reward(states, archive, sigma2=sigma2, form="paper")
    log = rbf_intrinsic_reward(states, archive, sigma2=sigma2, form="log")
    assert torch.equal(torch.argsort(paper), torch.argsort(log))


def test_float32_matches_float64(data):
    states, archive, sigma2, kernel = data
    out = rbf_log_mean_kernel(states.float(), archive.float(), sigma2=sigma2, chunk_size=8)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out.double(), kernel.log(), rtol=1e-5, atol=1e-6)


def test_state_equal_to_an_archive_row():
    archive = torch.tensor([[0.5, -0.25], [3.0, 3.0]], dtype=torch.float64)
    states = archive[:1].clone()
    expected = math.log((1.0 + math.exp(-(2.5**2 + 3.25**2) / 2.0)) / 2.0)
    out = rbf_log_mean_kernel(states, archive, sigma2=1.0)
    assert out.item() == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("layout", ["self_in_first_chunk_or_far", "near_twin_then_self"])
def test_kernel_never_exceeds_one_in_float32(layout):
    # Every state is also an archive row, every other row is far (<= e^-72 each), so log K = -log(128)
    # up to float32 rounding of |s|^2 + |x|^2 - 2 s.x, about 1e-2 nats on the self distance at sigma2 = 1e-4.
    # Clamping the squared distance at 0 keeps each kernel term <= 1, so log K <= -log(128) holds exactly.
    # "near_twin_then_self": the first chunk holds a twin 72 nats away, so the self row is reached in a
    # later chunk through the shifted fast path (no overflow) and its clamp is exercised.
    generator = torch.Generator().manual_seed(3)
    states = torch.randn(64, 16, generator=generator) * 0.5 + 30.0
    twins = states + 0.02 * torch.randn(64, 16, generator=generator)
    far = torch.randn(64, 16, generator=generator) * 0.5 + 30.0
    if layout == "self_in_first_chunk_or_far":
        archive, chunk_size = torch.cat([states, far]), 16
    else:
        archive, chunk_size = torch.cat([twins, states]), 64
    out = rbf_log_mean_kernel(states, archive, sigma2=1e-4, chunk_size=chunk_size)
    assert (out <= -math.log(128.0)).all()
    torch.testing.assert_close(out, torch.full((64,), -math.log(128.0)), rtol=0, atol=2e-2)


def test_float32_accuracy_far_from_the_origin():
    # Features near 30 in every dimension: without centring, |s|^2 ~ 1.4e4 and float32 cancellation in the
    # expanded squared distance costs ~1e-3 nats; centred on the archive mean it is ~1e-6.
    generator = torch.Generator().manual_seed(4)
    archive = torch.randn(200, 16, generator=generator, dtype=torch.float64) * 0.5 + 30.0
    states = torch.randn(50, 16, generator=generator, dtype=torch.float64) * 0.5 + 30.0
    exact = torch.logsumexp(-torch.cdist(states, archive).square() / 2.0, dim=1) - math.log(200)
    out = rbf_log_mean_kernel(states.float(), archive.float(), sigma2=1.0, chunk_size=64)
    torch.testing.assert_close(out.double(), exact, rtol=0, atol=2e-5)


def test_underflowing_kernel_stays_finite_in_float32():
    # exp(-d^2 / (2 sigma2)) = exp(-1e6) is 0 in float32 and float64; the log kernel is exactly known.
    states = torch.zeros(6, 4)
    archive = torch.full((9, 4), 10.0)
    sigma2 = 2e-4
    assert torch.exp(torch.tensor(-400.0 / (2 * sigma2))).item() == 0.0
    log_kernel = rbf_log_mean_kernel(states, archive, sigma2=sigma2, chunk_size=4)
    assert torch.isfinite(log_kernel).all()
    torch.testing.assert_close(log_kernel, torch.full((6,), -400.0 / (2 * sigma2)), rtol=1e-6, atol=0)

    log_form = rbf_intrinsic_reward(states, archive, sigma2=sigma2, form="log", eps=1e-8)
    assert torch.isfinite(log_form).all()
    torch.testing.assert_close(log_form, torch.full((6,), -math.log(1e-8)), rtol=1e-6, atol=0)

    paper_form = rbf_intrinsic_reward(states, archive, sigma2=sigma2, form="paper")
    assert (paper_form == 0).all()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_later_chunk_far_closer_than_first_chunk(dtype):
    # The first archive chunk is far (logit -1e5), a later one holds the state itself (logit 0):
    # the sum shifted by the first chunk's maximum overflows and the exact fallback must take over.
    states = torch.zeros(3, 2, dtype=dtype)
    archive = torch.cat([torch.full((4, 2), 10.0, dtype=dtype), torch.zeros(1, 2, dtype=dtype)])
    log_kernel = rbf_log_mean_kernel(states, archive, sigma2=1e-3, chunk_size=4, state_chunk_size=2)
    torch.testing.assert_close(log_kernel, torch.full((3,), -math.log(5.0), dtype=dtype), rtol=1e-6, atol=0)


def test_mixed_near_and_far_rows():
    # Rows near the archive and a row 1e4 nats away share one block; each row gets its own shift.
    states = torch.tensor([[0.0, 0.0], [50.0, 50.0], [0.1, 0.0]], dtype=torch.float64)
    archive = torch.tensor([[0.0, 0.0], [0.2, 0.0]], dtype=torch.float64)
    sigma2 = 0.05
    far_logits = (-(50.0**2 + 50.0**2) / 0.1, -(49.8**2 + 50.0**2) / 0.1)
    expected = torch.tensor(
        [
            math.log((1 + math.exp(-0.04 / 0.1)) / 2),
            far_logits[1] + math.log((1 + math.exp(far_logits[0] - far_logits[1])) / 2),
            math.log(math.exp(-0.01 / 0.1)),
        ],
        dtype=torch.float64,
    )
    for chunk_size in (1, 2):
        out = rbf_log_mean_kernel(states, archive, sigma2=sigma2, chunk_size=chunk_size)
        torch.testing.assert_close(out, expected, rtol=1e-9, atol=0)


def test_archive_is_moved_to_the_states_dtype(data):
    states, archive, sigma2, kernel = data
    out = rbf_log_mean_kernel(states.float(), archive, sigma2=sigma2)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out.double(), kernel.log(), rtol=1e-5, atol=1e-6)


def test_empty_states_give_empty_rewards(data):
    _, archive, sigma2, _ = data
    assert rbf_intrinsic_reward(archive[:0], archive, sigma2=sigma2, form="log").shape == (0,)


def test_rbf_sigma2():
    assert rbf_sigma2(72) == pytest.approx(1.44)
    assert rbf_sigma2(18) == pytest.approx(0.36)
    assert rbf_sigma2(10, gamma=0.5) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="feature_dim"):
        rbf_sigma2(0)
    with pytest.raises(ValueError, match="gamma"):
        rbf_sigma2(4, gamma=-1.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"form": "exp"}, r"form='exp'.*\('paper', 'log'\)"),
        ({"sigma2": 0.0}, r"sigma2 must be a finite number > 0, got 0.0.*rbf_sigma2"),
        ({"sigma2": -1.0}, r"sigma2.*got -1.0"),
        ({"sigma2": float("nan")}, r"sigma2.*got nan"),
        ({"horizon": 0}, r"horizon.*got 0"),
        ({"eps": 0.0}, r"eps.*got 0.0"),
        ({"chunk_size": 0}, r"chunk_size must be an int >= 1, got 0"),
        ({"state_chunk_size": 0}, r"state_chunk_size must be an int >= 1, got 0"),
    ],
)
def test_rbf_validation_errors(data, kwargs, match):
    states, archive, _, _ = data
    arguments = {"sigma2": 1.0, "form": "log", **kwargs}
    with pytest.raises(ValueError, match=match):
        rbf_intrinsic_reward(states, archive, **arguments)


def test_rbf_shape_errors(data):
    states, archive, _, _ = data
    with pytest.raises(ValueError, match=r"feature_dim 5 but archive_states have 4"):
        rbf_intrinsic_reward(states, archive[:, :4], sigma2=1.0, form="log")
    with pytest.raises(ValueError, match=r"archive_states is empty"):
        rbf_intrinsic_reward(states, archive[:0], sigma2=1.0, form="log")
    with pytest.raises(ValueError, match=r"states has shape \(23, 5, 1\); it must be 2-D"):
        rbf_intrinsic_reward(states[..., None], archive, sigma2=1.0, form="log")
    with pytest.raises(TypeError, match=r"dtype torch.int64"):
        rbf_intrinsic_reward(torch.zeros(2, 5, dtype=torch.long), archive, sigma2=1.0, form="log")
    with pytest.raises(ValueError, match=r"archive_states contains NaN"):
        rbf_intrinsic_reward(states, torch.full_like(archive, math.nan), sigma2=1.0, form="log")


def test_form_constants():
    assert RBF_REWARD_FORMS == ("paper", "log")
    assert WD_REWARD_FORMS == ("paper", "td")


def test_critic_shapes_and_architecture():
    critic = WassersteinCritic(6, hidden=(8, 4))
    assert [tuple(w.shape) for w in critic.weights] == [(1, 6, 8), (1, 8, 4), (1, 4, 1)]
    assert critic.layer_widths == [6, 8, 4, 1]
    assert critic(torch.zeros(10, 6)).shape == (10,)
    assert WassersteinCritic(3).layer_widths == [3, 64, 64, 1]
    with pytest.raises(ValueError, match="num_critics"):
        WassersteinCritics(0, 3)
    with pytest.raises(ValueError, match="hidden"):
        WassersteinCritics(2, 3, hidden=(8, 0))


def _as_linear_stack(critics: WassersteinCritics, index: int) -> torch.nn.Sequential:
    """Critic ``index`` rebuilt from plain ``torch.nn.Linear`` layers (the brute-force reference)."""
    layers = []
    for weight, bias in zip(critics.weights, critics.biases):
        linear = torch.nn.Linear(weight.shape[1], weight.shape[2])
        with torch.no_grad():
            linear.weight.copy_(weight[index].T)
            linear.bias.copy_(bias[index, 0])
        layers += [linear, torch.nn.ReLU()]
    return torch.nn.Sequential(*layers[:-1])


def test_batched_critics_match_independent_mlps():
    torch.manual_seed(0)
    critics = WassersteinCritics(3, 5, hidden=(16, 8))
    references = [_as_linear_stack(critics, j) for j in range(3)]
    states = torch.randn(40, 5)
    per_critic = torch.randn(3, 12, 5)
    with torch.no_grad():
        expected_shared = torch.stack([ref(states).squeeze(-1) for ref in references])
        expected_own = torch.stack([ref(per_critic[j]).squeeze(-1) for j, ref in enumerate(references)])
        torch.testing.assert_close(critics(states), expected_shared)
        torch.testing.assert_close(critics(per_critic), expected_own)
        for j in range(3):
            torch.testing.assert_close(critics.score(j, states), expected_shared[j])
    # The critics are independent: the loss of critic 1 has no gradient on critic 0's or 2's weights.
    losses = wasserstein_critic_loss(critics, states, per_critic)
    assert losses.shape == (3,)
    losses[1].backward()
    for weight in critics.weights:
        assert weight.grad[[0, 2]].abs().sum().item() == 0.0
        assert weight.grad[1].abs().sum().item() > 0.0


def test_clip_critic_weights():
    torch.manual_seed(0)
    critic = WassersteinCritic(4)
    with torch.no_grad():
        for parameter in critic.parameters():
            parameter.mul_(100.0)
    clip_critic_weights_(critic, 0.05)
    values = torch.cat([p.detach().flatten() for p in critic.parameters()])
    assert values.abs().max().item() == pytest.approx(0.05)
    with pytest.raises(ValueError, match="clip"):
        clip_critic_weights_(critic, 0.0)


def _train_critic(states, archive, steps, lr=5e-3, clip=WD_WEIGHT_CLIP, seed=0):
    """Alg. 1 lines 25-26: RMSprop ascent on the dual objective, weights clipped after every step."""
    torch.manual_seed(seed)
    critic = WassersteinCritic(states.shape[1])
    clip_critic_weights_(critic, clip)
    optimizer = torch.optim.RMSprop(critic.parameters(), lr=lr)
    # Ops this small run ~10x faster on one thread than with OpenMP synchronization on two.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for _ in range(steps):
            optimizer.zero_grad()
            wasserstein_critic_loss(critic, states, archive).backward()
            optimizer.step()
            clip_critic_weights_(critic, clip)
    finally:
        torch.set_num_threads(threads)
    return critic


def _clouds(dim=4, n=256, seed=0):
    generator = torch.Generator().manual_seed(seed)
    direction = torch.zeros(dim)
    direction[0] = 1.0

    def cloud(offset):
        return torch.randn(n, dim, generator=generator) * 0.3 + offset * direction

    return cloud(0.0), cloud(2.0), cloud(0.5), cloud(4.0)


def test_critic_weights_stay_clipped_after_rmsprop_steps():
    archive, current, _, _ = _clouds()
    critic = _train_critic(current, archive, steps=300)
    values = torch.cat([p.detach().flatten() for p in critic.parameters()])
    assert values.abs().max().item() <= WD_WEIGHT_CLIP
    # lr >> clip, so RMSprop pushes weights onto the boundary: the clip is active, not vacuous.
    assert (values.abs() == WD_WEIGHT_CLIP).float().mean().item() > 0.5


def test_critic_training_increases_the_dual_objective():
    archive, current, _, _ = _clouds()
    untrained = _train_critic(current, archive, steps=0)
    trained = _train_critic(current, archive, steps=200)
    gap_before = -wasserstein_critic_loss(untrained, current, archive).item()
    gap_after = -wasserstein_critic_loss(trained, current, archive).item()
    assert gap_after > 0
    assert gap_after > 10 * abs(gap_before)


def test_wd_paper_reward_is_larger_for_the_farther_cloud():
    archive, current, near, far = _clouds()
    critic = _train_critic(current, archive, steps=200)
    with torch.no_grad():
        archive_mean = critic(archive).mean()
        reward_near = wd_intrinsic_reward(critic(near), None, archive_mean, form="paper", horizon=10.0)
        reward_far = wd_intrinsic_reward(critic(far), None, archive_mean, form="paper", horizon=10.0)
        reward_archive = wd_intrinsic_reward(critic(archive), None, archive_mean, form="paper")
    assert reward_near.shape == (256,)
    assert reward_archive.mean().abs().item() < 1e-7
    assert reward_near.mean().item() > 0
    assert reward_far.mean().item() > 2 * reward_near.mean().item()


def test_wd_paper_form_formula():
    scores = torch.tensor([1.0, 2.0, -3.0])
    out = wd_intrinsic_reward(scores, None, 0.5, form="paper", horizon=4.0)
    torch.testing.assert_close(out, torch.tensor([0.125, 0.375, -0.875]))
    out_tensor_mean = wd_intrinsic_reward(scores, scores * 100, torch.tensor(0.5), form="paper", horizon=4.0)
    torch.testing.assert_close(out_tensor_mean, out)


def test_wd_td_form_telescopes():
    torch.manual_seed(1)
    critic = WassersteinCritic(3)
    trajectory = torch.randn(50, 3)
    with torch.no_grad():
        scores = critic(trajectory)
    rewards = wd_intrinsic_reward(scores[1:], scores[:-1], 123.0, form="td")
    assert rewards.shape == (49,)
    torch.testing.assert_close(rewards, scores[1:] - scores[:-1])
    assert rewards.sum().item() == pytest.approx((scores[-1] - scores[0]).item(), abs=1e-6)
    assert rewards.abs().sum().item() > 2 * abs((scores[-1] - scores[0]).item())


def test_wd_validation_errors():
    scores = torch.zeros(4)
    with pytest.raises(ValueError, match=r"form='rbf'.*\('paper', 'td'\)"):
        wd_intrinsic_reward(scores, scores, 0.0, form="rbf")
    with pytest.raises(ValueError, match="needs scores_prev"):
        wd_intrinsic_reward(scores, None, 0.0, form="td")
    with pytest.raises(ValueError, match=r"scores_prev has shape \(3,\) but scores_next has \(4,\)"):
        wd_intrinsic_reward(scores, scores[:3], 0.0, form="td")
    with pytest.raises(ValueError, match="horizon"):
        wd_intrinsic_reward(scores, None, 0.0, form="paper", horizon=-1.0)
