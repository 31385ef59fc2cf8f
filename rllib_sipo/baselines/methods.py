"""The methods of the paper's comparison by name: ``method: rspo`` in place of the flags that make RSPO.

SIPO's baselines and ablations (paper Sec. 6, Tables 1, 3-5; App. D.3-D.4) run under the same driver as
SIPO and differ from it by a few settings. A :class:`Method` names them once:

- ``defines``: the settings that make the method what it is (RSPO: the action measure, the filter, its
  novelty form and rejection-rate weight). A config that gives one of them another value is refused: it
  would not be that method any more.
- ``defaults``: the paper's hyperparameters for it (App. D.3-D.4), used where the config leaves the
  setting out (a value the config gives wins).

:func:`method_config` expands ``method`` in a config dict (the YAML ``config:`` block, ``--config``,
``train_population``); :func:`method_settings` gives the same settings for ``SIPOConfig().training(...)``;
:func:`method_of` names the method a config's flags amount to, so configs written as flags keep working
and are reported under their method's name. ``delta`` is per task for every thresholded method (App.
B.6): write it, or ``delta: auto`` for the state measures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Tuple

from rllib_sipo.setting_names import renamed_settings

#: The config key that names a method.
METHOD_KEY = "method"


class MethodError(ValueError):
    """A config names an unknown method or contradicts the settings that define it."""


@dataclass(frozen=True)
class Method:
    """One method of the comparison: what defines it, its paper hyperparameters, what it needs."""

    name: str
    title: str
    source: str
    defines: Mapping[str, Any] = field(default_factory=dict)
    defaults: Mapping[str, Any] = field(default_factory=dict)
    #: Settings the config must give (no value fits every task).
    needs: Tuple[str, ...] = ()


METHODS: Dict[str, Method] = {
    m.name: m
    for m in (
        Method("sipo-rbf", "SIPO-RBF", "Sec. 5.2, Eq. 7", defines={"diversity_measure": "rbf"}),
        Method("sipo-wd", "SIPO-WD", "Sec. 5.2, Eq. 8", defines={"diversity_measure": "wd"}),
        Method("ppo", "repeated PPO", "no diversity term: alpha = 0", defines={"alpha": 0.0}),
        Method(
            "fix-l",
            "fix-L",
            "Sec. 6.3, Table 5; App. D.4: the multiplier held at 0.2",
            defines={"hold_multipliers": True},
            defaults={"multiplier_init": 0.2},
        ),
        Method(
            "filter",
            "filter",
            "Sec. 6.3, Table 5; App. D.4: reward switching with a state measure, the WD setting's weight",
            defines={"constraint_mode": "filter"},
            defaults={
                "diversity_measure": "wd",
                "filter_intrinsic": "every",
                "multiplier_init": 10.0,
                "multiplier_max": 10.0,
            },
        ),
        Method(
            "dipg",
            "DIPG",
            "Masood & Doshi-Velez 2019; App. D.3: MMD against the closest archive, coefficient 0.1",
            defines={"diversity_measure": "mmd"},
            defaults={"alpha": 0.1},
        ),
        Method(
            "ce",
            "CE",
            "Sec. 6.3, Table 5; App. D.4: action cross-entropy, threshold 3.8, 1/1000 of WD's intrinsic scale",
            defines={"diversity_measure": "ce"},
            defaults={
                "action_novelty_form": "nll",
                "intrinsic_reward_at": "every_step",
                "diversity_aggregate": "mean",
                "delta": 3.8,
                "alpha": 0.001,
                "multiplier_init": 10.0,
                "multiplier_max": 10.0,
            },
        ),
        Method(
            "rspo",
            "RSPO",
            "Zhou et al. 2022; App. D.3: reward switching on action novelty (the authors' form and weight)",
            defines={
                "diversity_measure": "ce",
                "action_novelty_form": "rspo",
                "constraint_mode": "filter",
                "filter_intrinsic": "rejection_rate",
            },
            defaults={
                "intrinsic_reward_at": "every_step",
                "diversity_aggregate": "mean",
                "alpha": 0.01,
                "multiplier_init": 1.0,
                "multiplier_max": 1.0,
            },
            needs=("delta",),
        ),
        Method(
            "dvd",
            "DvD",
            "Parker-Holder et al. 2020; App. D.3: log det of an RBF kernel over the members' one-hot action "
            "embeddings, sigma^2 = the embedding's length, the weight chosen by Thompson sampling",
            defines={"diversity_measure": "dvd"},
            defaults={
                "dvd_embedding": "actions",
                "dvd_arms": [0.0, 0.5],
                "intrinsic_reward_at": "episode_end",
                "alpha": 1.0,
                "state_stack": 1,
                "feature_normalization": "none",
            },
            needs=("pbt_members",),
        ),
        Method(
            "smerl",
            "SMERL",
            "Kumar et al. 2020; App. D.3: one latent-conditioned policy, alpha log q(z | s) above a return threshold",
            defines={"diversity_measure": "smerl"},
            defaults={"alpha": 0.1},
            needs=("smerl_latents", "smerl_return_threshold"),
        ),
        Method(
            "pbt",
            "PBT",
            "Eq. 1, Sec. 4.1, Tables 1 and 5: the M policies trained jointly",
            needs=("pbt_members",),
        ),
    )
}


def method_config(name: str, config: Mapping[str, Any]) -> Dict[str, Any]:
    """``config`` (without ``method``) as method ``name``: its defining settings, then its paper
    hyperparameters where ``config`` leaves them out; ``config``'s own values win over the hyperparameters.
    The old names of renamed settings are read as their new ones, with a DeprecationWarning
    (:mod:`rllib_sipo.setting_names`)."""
    config = renamed_settings(config, where=f"method={name!r}")
    method = METHODS.get(name) if isinstance(name, str) else None
    if method is None:
        raise MethodError(
            f"method={name!r} is not a method of the comparison: choose one of {sorted(METHODS)}. Fix: e.g. "
            "method: rspo, or leave method out and write the settings."
        )
    conflicts = {k: config[k] for k, v in method.defines.items() if k in config and config[k] != v}
    if conflicts:
        given = ", ".join(f"{k}={v!r}" for k, v in conflicts.items())
        wanted = ", ".join(f"{k}={method.defines[k]!r}" for k in conflicts)
        raise MethodError(
            f"method={name!r} is {method.title} by {wanted}, and the config sets {given}: it would not be "
            f"{method.title}. Fix: drop {', '.join(conflicts)}, or the method."
        )
    missing = [k for k in method.needs if config.get(k) is None]
    if missing:
        raise MethodError(
            f"method={name!r} needs {', '.join(missing)} in the config ({method.title}: no value fits every task). "
            f"Fix: set {missing[0]} (e.g. the tuned example's)."
        )
    return {**method.defaults, **config, **method.defines}


def method_settings(name: str, **settings: Any) -> Dict[str, Any]:
    """The SIPO settings of method ``name`` with ``settings`` over its hyperparameters, for ``training()``:
    ``SIPOConfig().training(**method_settings("rspo", delta=1.2))``."""
    return method_config(name, settings)


def expand_method(config: Mapping[str, Any]) -> Dict[str, Any]:
    """A config dict with its ``method`` (if any) replaced by the method's settings (:func:`method_config`)."""
    config = dict(config)
    if METHOD_KEY not in config:
        return config
    return method_config(config.pop(METHOD_KEY), config)


def method_of(config: Mapping[str, Any]) -> str:
    """The method a config's settings amount to (the flag combinations written before ``method`` existed)."""
    measure = config.get("diversity_measure", "rbf")
    if measure == "dvd":
        return "dvd"
    if config.get("pbt_members"):
        return "pbt"
    if measure == "smerl":
        return "smerl"
    if config.get("alpha") in (0, 0.0):
        return "ppo"
    if measure == "mmd":
        return "dipg"
    if measure == "ce":
        filtered = config.get("constraint_mode") == "filter" and config.get("action_novelty_form") == "rspo"
        return "rspo" if filtered else "ce"
    if config.get("constraint_mode") == "filter":
        return "filter"
    if config.get("hold_multipliers"):
        return "fix-l"
    return "sipo-wd" if measure == "wd" else "sipo-rbf"
