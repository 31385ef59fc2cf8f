"""The PPO and RLlib settings SIPO trains with, checked before Ray starts (issue 27, item 7).

RLlib 2.61 accepts many out-of-range values without a word and trains with them: ``lr: -1`` ascends the
loss, ``train_batch_size_per_learner: 0`` samples one env step per iteration, ``gamma: 2`` grows
returns without bound. :data:`PPO_SETTING_RULES` holds one rule per numeric setting (the range each must
lie in for PPO to mean what it says), and :func:`check_ppo_settings` applies them, plus the one rule
between two settings (a minibatch no larger than the train batch). Plain data, no Ray:
``SIPOConfig.validate()`` calls it with the config's values, so the CLI's check before Ray
(``rllib_sipo.population.preflight``) refuses the same values with the same words (exit 2).

A refusal is a :class:`~rllib_sipo.algorithm.settings.SIPOSettingsError` naming the value, the rule
and the fix, like every SIPO setting's.
"""

from __future__ import annotations

from typing import Any, Callable, Dict, Mapping

from rllib_sipo.algorithm.settings import SIPOSettingsError, _is_int, _is_number

__all__ = ["PPO_SETTING_NAMES", "PPO_SETTING_RULES", "check_ppo_settings", "ppo_settings_of"]

Rule = Callable[[str, Any], None]


def _error(name: str, value: Any, rule: str, fix: str) -> SIPOSettingsError:
    return SIPOSettingsError(f"SIPOConfig: {name}={value!r} is invalid: {rule}. Fix: {fix}.")


def _number(low: float, *, strict: bool, high: float | None = None, fix: str, none_means: str = "") -> Rule:
    """A finite number ``> low`` (``strict``) or ``>= low``, and ``<= high`` if given."""
    rule = f"it must be a finite number {'>' if strict else '>='} {low:g}" + (
        f" and <= {high:g}" if high is not None else ""
    )
    rule += f", or None ({none_means})" if none_means else ""

    def check(name: str, value: Any) -> None:
        if value is None and none_means:
            return
        if not _is_number(value) or (value <= low if strict else value < low) or (high is not None and value > high):
            raise _error(name, value, rule, fix)

    return check


def _integer(low: int, *, fix: str, none_means: str = "") -> Rule:
    """An int ``>= low`` (not 4.0, not True), or None if ``none_means`` says what None does."""
    rule = f"it must be an int >= {low}" + (f", or None ({none_means})" if none_means else "")

    def check(name: str, value: Any) -> None:
        if value is None and none_means:
            return
        if not _is_int(value) or value < low:
            raise _error(name, value, rule, fix)

    return check


def _or_schedule(fixed: Rule, *, example: str) -> Rule:
    """``fixed``, or an RLlib schedule: a list of two or more ``[timestep, value]`` pairs, the first at
    timestep 0, timesteps ints that never decrease, every value a finite number >= 0 (linearly
    interpolated between the pairs by RLlib's ``Scheduler``)."""
    rule = (
        "a schedule must be a list of 2 or more [timestep, value] pairs, the first at timestep 0, "
        "timesteps ints >= 0 that never decrease, values finite numbers >= 0"
    )

    def check(name: str, value: Any) -> None:
        if not isinstance(value, (list, tuple)):
            fixed(name, value)
            return
        pairs = [tuple(p) if isinstance(p, (list, tuple)) else (p,) for p in value]
        ok = len(pairs) >= 2 and all(len(p) == 2 for p in pairs)
        ok = ok and all(_is_int(t) and t >= 0 and _is_number(v) and v >= 0 for t, v in pairs)
        ok = ok and pairs[0][0] == 0 and all(a[0] <= b[0] for a, b in zip(pairs, pairs[1:]))
        if not ok:
            raise _error(name, value, rule, f"pass a fixed value or a schedule such as {example}")

    return check


#: One rule per numeric PPO/RLlib setting (the attribute name on ``PPOConfig``): ``rule(name, value)``
#: raises :class:`SIPOSettingsError`. The ranges are those under which PPO's update means what its
#: name says (Schulman et al. 2017; RLlib's ``PPOConfig.training`` docs); RLlib itself checks only a few.
PPO_SETTING_RULES: Dict[str, Rule] = {
    "lr": _or_schedule(
        _number(0, strict=True, fix="pass a learning rate > 0, e.g. 3e-4 (a negative one ascends the loss)"),
        example="[[0, 3e-4], [1000000, 1e-5]]",
    ),
    "train_batch_size_per_learner": _integer(
        1, fix="pass the env steps per learner per iteration, e.g. 4000", none_means="train_batch_size / num_learners"
    ),
    "train_batch_size": _integer(1, fix="pass the env steps per iteration, e.g. 4000"),
    "minibatch_size": _integer(
        1, fix="pass the SGD minibatch size, e.g. 128", none_means="one minibatch of the whole train batch"
    ),
    "num_epochs": _integer(1, fix="pass the passes over each train batch, e.g. 10 (Table 12)"),
    "gamma": _number(0, strict=False, high=1, fix="pass a discount in [0, 1], e.g. 0.99"),
    "lambda_": _number(0, strict=False, high=1, fix="pass a GAE lambda in [0, 1], e.g. 0.95"),
    "clip_param": _number(0, strict=True, fix="pass PPO's clip range epsilon > 0, e.g. 0.2"),
    "vf_clip_param": _number(0, strict=True, fix="pass a value-loss clip > 0, e.g. 10.0 (large: barely clipped)"),
    "vf_loss_coeff": _number(0, strict=False, fix="pass a value-loss weight >= 0, e.g. 1.0"),
    "kl_coeff": _number(0, strict=False, fix="pass an initial KL weight >= 0, e.g. 0.2 (0: no KL term)"),
    "kl_target": _number(0, strict=True, fix="pass a KL target > 0, e.g. 0.01"),
    "entropy_coeff": _or_schedule(
        _number(0, strict=False, fix="pass an entropy bonus weight >= 0, e.g. 0.0 or 0.01"),
        example="[[0, 0.01], [1000000, 0.0]]",
    ),
    "grad_clip": _number(0, strict=True, fix="pass a gradient clip > 0, e.g. 40.0, or None", none_means="no clip"),
    "num_env_runners": _integer(0, fix="pass the remote env runners, e.g. 2 (0: sample in the local process)"),
    "num_envs_per_env_runner": _integer(1, fix="pass the vectorized envs per env runner, e.g. 1"),
    "num_learners": _integer(0, fix="pass the remote learners, e.g. 0 (learn in the local process) or 2"),
}

PPO_SETTING_NAMES = tuple(PPO_SETTING_RULES)

#: The attribute ``PPOConfig`` stores a setting under, where that differs from its name.
_ATTRIBUTES = {"train_batch_size_per_learner": "_train_batch_size_per_learner"}


def ppo_settings_of(config: Any) -> Dict[str, Any]:
    """The values :func:`check_ppo_settings` checks, as a ``PPOConfig`` holds them (the per-learner
    batch as the user set it, None when it is derived from ``train_batch_size``)."""
    return {name: getattr(config, _ATTRIBUTES.get(name, name)) for name in PPO_SETTING_NAMES}


def check_ppo_settings(values: Mapping[str, Any]) -> None:
    """Raises :class:`SIPOSettingsError` for the first setting in ``values`` that breaks its rule in
    :data:`PPO_SETTING_RULES`, then for a minibatch larger than the train batch it is cut from (RLlib
    refuses that one too, later and in other words). Names not in the table are not checked here."""
    for name, rule in PPO_SETTING_RULES.items():
        if name in values:
            rule(name, values[name])
    minibatch = values.get("minibatch_size")
    batch_name = "train_batch_size_per_learner" if values.get("train_batch_size_per_learner") else "train_batch_size"
    batch = values.get(batch_name)
    if _is_int(minibatch) and _is_int(batch) and minibatch > batch:
        raise _error(
            "minibatch_size",
            minibatch,
            f"PPO cuts each train batch ({batch_name}={batch}) into minibatches of this size, so it cannot be larger",
            f"lower minibatch_size to at most {batch}, or raise {batch_name}",
        )
