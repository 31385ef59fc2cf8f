"""SIPO's hyperparameters, declared once (paper Sec. 5, App. B.6, D, Tables 9-12).

Plain data, no Ray: :class:`SIPOSettings` lists every setting with its type and default, and
:class:`rllib_sipo.algorithm.sipo.SIPOConfig` takes each of them in ``.training(...)``. The
allowed names of the choice-valued settings are declared here (the reward forms next to their math).
:func:`check_settings` holds every rule (one per setting, :data:`SETTING_RULES`), so the CLI can refuse
a bad setting before Ray starts and ``SIPOConfig.validate()`` refuses the same ones with the same words.
The settings renamed in 0.1.0 keep their old names for one release (:data:`DEPRECATED_SETTING_NAMES`,
mapped by :func:`renamed_settings` at every entry: :mod:`rllib_sipo.setting_names`); the rules here know
only the new names.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Literal, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from rllib_sipo.diversity.action_novelty import ACTION_NOVELTY_FORMS
from rllib_sipo.diversity.calibration import AUTO
from rllib_sipo.diversity.coreset import RBF_CORESET_SIZE, RBF_ESTIMATOR_CORESET, RBF_ESTIMATOR_EXACT, RBF_ESTIMATORS
from rllib_sipo.diversity.dvd import DVD_ARMS, DVD_EMBEDDINGS
from rllib_sipo.diversity.episode_diversity import EPISODE_AGGREGATES
from rllib_sipo.diversity.features import FeatureSpec
from rllib_sipo.diversity.rbf import RBF_REWARD_FORMS, RBF_SIGMA2_PER_DIM
from rllib_sipo.diversity.reward_switching import CONSTRAINT_MODES, FILTER_INTRINSIC
from rllib_sipo.diversity.wasserstein import WD_CRITIC_HIDDEN, WD_REWARD_FORMS, WD_WEIGHT_CLIP
from rllib_sipo.diversity.wasserstein_exact import WD_ESTIMATORS
from rllib_sipo.setting_names import DEPRECATED_SETTING_NAMES, SIPOSettingsError, renamed_settings

__all__ = [
    "ACTION_NOVELTY_FORMS",
    "ACTION_MEASURES",
    "CONSTRAINT_MODES",
    "DEPRECATED_SETTING_NAMES",
    "DIVERSITY_MEASURES",
    "FILTER_INTRINSIC",
    "FEATURE_NORMALIZATIONS",
    "INTRINSIC_REWARD_AT",
    "MULTIPLIER_LR_SCALES",
    "RBF_ESTIMATORS",
    "RBF_REWARD_FORMS",
    "SIPO_SETTING_NAMES",
    "SETTING_RULES",
    "SIPOSettings",
    "SIPOSettingsError",
    "WD_REWARD_FORMS",
    "check_settings",
    "renamed_settings",
]

DIVERSITY_MEASURES = ("rbf", "wd", "ce", "mmd", "dvd", "smerl")
#: The measures that score actions with the archived policies (they need archive_policy_checkpoints).
ACTION_MEASURES = ("ce",)
#: The measures whose per-episode D_j is compared with delta (SIPO's constraint); "mmd" (DIPG) has none.
CONSTRAINED_MEASURES = ("rbf", "wd", "ce")
FEATURE_NORMALIZATIONS = ("minmax", "none")
INTRINSIC_REWARD_AT = ("every_step", "episode_end")
MULTIPLIER_LR_SCALES = ("absolute", "delta")
#: The recurrent encoders ``recurrent_layer`` builds (App. D.2: a GRU).
RECURRENT_LAYERS = ("gru", "lstm")


@dataclass
class SIPOSettings:
    """SIPO's hyperparameters: name, type and default of each, nothing else.

    What each setting means, with the paper table it comes from, is written once, in the ``Args:``
    block of :meth:`rllib_sipo.algorithm.sipo.SIPOConfig.training` (so ``help()`` and IDEs show
    it where users set it); ``tests/algorithm/test_config.py`` checks that the two list the same
    names with the same types.
    """

    diversity_measure: str = "rbf"
    constraint_mode: str = "lagrangian"
    filter_intrinsic: str = "rejected"
    action_novelty_form: str = "nll"
    delta: Union[float, Literal["auto"], None] = None  # "auto": chosen by the population driver after policy 1
    alpha: Union[float, Literal["auto"]] = 1.0
    multiplier_max: float = 1.0
    multiplier_lr: float = 0.1
    multiplier_lr_scale: str = "absolute"
    multiplier_decrease_scale: float = 1.0
    multiplier_init: float = 0.0
    hold_multipliers: bool = False
    multiplier_warmup_iters: int = 0
    rbf_sigma2: Optional[float] = None
    rbf_variance_per_dim: float = RBF_SIGMA2_PER_DIM
    rbf_reward_form: str = "log"
    rbf_chunk_size: int = 1024
    rbf_estimator: str = RBF_ESTIMATOR_EXACT
    rbf_coreset_size: int = RBF_CORESET_SIZE
    wd_critic_lr: float = 1e-4
    wd_clip: float = WD_WEIGHT_CLIP
    wd_critic_hidden: Tuple[int, ...] = WD_CRITIC_HIDDEN
    wd_reward_form: str = "paper"
    wd_estimator: str = "critic"
    intrinsic_reward_horizon: float = 1.0
    value_norm_decay: float = 0.99
    diversity_aggregate: str = "sum"
    diversity_quantile: Optional[float] = None
    intrinsic_reward_cap: Optional[float] = None
    intrinsic_min_return: Optional[float] = None
    archive_start_fraction: float = 0.0
    intrinsic_reward_at: str = "every_step"
    diversity_features: Any = None
    feature_normalization: str = "minmax"
    feature_bounds: Optional[Tuple[Sequence[float], Sequence[float]]] = None
    state_stack: int = 4
    archives: List[str] = field(default_factory=list)
    archive_policy_checkpoints: List[str] = field(default_factory=list)
    archive_max_states: Optional[int] = 20000
    shared_policy: Optional[str] = None
    pbt_members: int = 0
    dvd_embedding: str = "actions"
    dvd_horizon: Optional[int] = None
    dvd_sigma2: Optional[float] = None
    dvd_arms: Tuple[float, ...] = DVD_ARMS
    smerl_latents: int = 0
    smerl_return_threshold: Optional[float] = None
    recurrent_layer: Optional[str] = None


SIPO_SETTING_NAMES = tuple(f.name for f in dataclasses.fields(SIPOSettings))


# --------------------------------------------------------------------------------------------------
# Validation: one pure function, no Ray, used by SIPOConfig.validate() and by the CLI before Ray starts.
# --------------------------------------------------------------------------------------------------


def _error(name: str, value: Any, rule: str, fix: str) -> SIPOSettingsError:
    return SIPOSettingsError(f"SIPOConfig: {name}={value!r} is invalid: {rule}. Fix: {fix}.")


def _is_number(value: Any) -> bool:
    """A finite real number (bools are not numbers here: ``True`` is a typo for a value)."""
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, (bool, np.bool_))
        and math.isfinite(value)
    )


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _number(
    minimum: float, *, strict: bool, fix: str, maximum: Optional[float] = None, none_means: Optional[str] = None
) -> Callable:
    """A rule: a finite number ``> minimum`` (``strict``) or ``>= minimum``, and ``< maximum`` if given;
    None too if ``none_means`` says what None does."""
    bound = f"> {minimum:g}" if strict else f">= {minimum:g}"
    rule = f"it must be a finite number {bound}" + (f" and < {maximum:g}" if maximum is not None else "")
    rule += f" or None ({none_means})" if none_means else ""

    def check(name: str, value: Any, values: Mapping[str, Any]) -> None:
        if value is None and none_means:
            return
        ok = _is_number(value) and (value > minimum if strict else value >= minimum)
        if not ok or (maximum is not None and value >= maximum):
            raise _error(name, value, rule, fix)

    return check


def _integer(minimum: int, fix: str, *, none_means: Optional[str] = None) -> Callable:
    """A rule: an int ``>= minimum`` (not a float such as 4.0, not a bool), or None if ``none_means``."""
    rule = f"it must be an int >= {minimum}" + (f" or None ({none_means})" if none_means else "")

    def check(name: str, value: Any, values: Mapping[str, Any]) -> None:
        if value is None and none_means:
            return
        if not _is_int(value) or value < minimum:
            raise _error(name, value, rule, fix)

    return check


def _choice(allowed: Sequence[str]) -> Callable:
    def check(name: str, value: Any, values: Mapping[str, Any]) -> None:
        if not isinstance(value, str) or value not in allowed:
            raise _error(name, value, f"it must be one of {list(allowed)}", f"set {name} to one of {list(allowed)}")

    return check


def _optional_choice(allowed: Sequence[str], *, none_means: str) -> Callable:
    def check(name: str, value: Any, values: Mapping[str, Any]) -> None:
        if value is not None and (not isinstance(value, str) or value not in allowed):
            raise _error(
                name,
                value,
                f"it must be one of {list(allowed)} or None ({none_means})",
                f"set {name} to one of {list(allowed)}, or leave it out",
            )

    return check


def _only_with(rule: Callable, setting: str, needed: str) -> Callable:
    """``rule``, and a value other than the default is refused unless ``setting == needed`` (it would be ignored)."""

    def check(name: str, value: Any, values: Mapping[str, Any]) -> None:
        rule(name, value, values)
        default = SIPOSettings.__dataclass_fields__[name].default
        if value != default and values.get(setting) != needed:
            raise _error(
                name,
                value,
                f"it only acts with {setting}={needed!r}, and {setting}={values.get(setting)!r}, so it would be ignored",
                f"set {setting}={needed!r}, or drop {name}",
            )

    return check


def _only_with_all(rule: Callable, **needed: str) -> Callable:
    """``rule``, and a value other than the default is refused unless every ``setting == value`` of ``needed``
    holds (e.g. the WD critic's settings: ``diversity_measure="wd"`` and ``wd_estimator="critic"``)."""

    def check(name: str, value: Any, values: Mapping[str, Any]) -> None:
        rule(name, value, values)
        default = SIPOSettings.__dataclass_fields__[name].default
        if isinstance(value, (list, tuple)) and isinstance(default, (list, tuple)):
            value, default = list(value), list(default)  # YAML gives [64, 64] for the default (64, 64)
        unmet = {setting: values.get(setting) for setting, wanted in needed.items() if values.get(setting) != wanted}
        if value != default and unmet:
            wanted = ", ".join(f"{s}={v!r}" for s, v in needed.items())
            actual = ", ".join(f"{s}={v!r}" for s, v in unmet.items())
            raise _error(
                name,
                value,
                f"it only acts with {wanted}, and {actual}, so it would be ignored",
                f"set {wanted}, or drop {name}",
            )

    return check


def _boolean(name: str, value: Any, values: Mapping[str, Any]) -> None:
    if not isinstance(value, (bool, np.bool_)):
        raise _error(name, value, "it must be True or False", f"pass {name}=True or {name}=False")


def _check_delta(name: str, value: Any, values: Mapping[str, Any]) -> None:
    """delta is the threshold of D_j >= delta (Eq. 2); its sign must fit the RBF reward form.

    The "log" form's novelty -log(mean_x K(s, x) + eps) is >= 0 (K <= 1), so D_j >= delta holds for
    every policy when delta <= 0 and the constraint never acts; the "paper" form's reward
    -(1/H) mean_x K(s, x) is < 0, so delta >= 0 is never met and every multiplier sits at multiplier_max.
    The Wasserstein forms take either sign.
    """
    archives = values.get("archives") or []
    if value is None and values.get("diversity_measure") == "mmd":
        return  # DIPG has no threshold: it maximizes the MMD to the closest archive (App. D.3)
    if value is None:
        if archives:
            raise _error(
                name,
                value,
                f"with {len(archives)} archive(s) the constraint D_j >= delta needs a number",
                "set delta, e.g. 1.2-1.4 x the diversity between two unconstrained policies (paper App. B.6)",
            )
        return
    if not _is_number(value):
        raise _error(name, value, "it must be a finite number (or None before any archive exists)", "pass e.g. 1.5")
    if values.get("diversity_measure") != "rbf":
        return
    form = values.get("rbf_reward_form")
    if form == "log" and value <= 0:
        raise _error(
            name,
            value,
            "with rbf_reward_form='log' the diversity D_j (a sum of -log kernel novelties) is >= 0, so "
            "D_j >= delta always holds and the constraint never acts",
            "pass delta > 0 (e.g. 1.2-1.4 x D(pi_0, pi_1), paper App. B.6), or rbf_reward_form='paper' for "
            "a negative threshold, or alpha=0 for unconstrained policies",
        )
    if form == "paper" and value >= 0:
        raise _error(
            name,
            value,
            "with rbf_reward_form='paper' the diversity D_j (a sum of -mean kernel values, Eq. 7) is < 0, "
            "so D_j >= delta is never met and every multiplier sits at multiplier_max",
            "pass delta < 0 (e.g. 1.2-1.4 x D(pi_0, pi_1), paper App. B.6), or rbf_reward_form='log' for "
            "a positive threshold",
        )


def _check_diversity_measure(name: str, value: Any, values: Mapping[str, Any]) -> None:
    """One of :data:`DIVERSITY_MEASURES`; "mmd" (DIPG, App. D.3) uses the exact kernel and no threshold;
    "auto" delta/alpha are calibrated from an archive's state spread, so only the state measures take them."""
    _choice(DIVERSITY_MEASURES)(name, value, values)
    if value in (*ACTION_MEASURES, "mmd"):
        for auto_name in ("delta", "alpha"):
            if isinstance(values.get(auto_name), str) and values.get(auto_name) == AUTO:
                raise _error(
                    name,
                    value,
                    f"{auto_name}='auto' is calibrated from an archive's state spread under a thresholded "
                    f"state measure (rbf, wd), which diversity_measure={value!r} is not",
                    f"pass a number for {auto_name} (App. D.4, CE: delta 3.8, alpha 1/1000 of the WD setting's; "
                    "App. D.3, DIPG: alpha 0.1 and no delta)",
                )
    if value == "dvd":
        _check_dvd(name, value, values)
    if value == "mmd" and values.get("rbf_estimator") != RBF_ESTIMATOR_EXACT:
        raise _error(
            name,
            value,
            f"DIPG's MMD needs the kernel means of the batch's own states and of the archive's, which only "
            f"rbf_estimator={RBF_ESTIMATOR_EXACT!r} computes (got rbf_estimator={values.get('rbf_estimator')!r})",
            f"set rbf_estimator={RBF_ESTIMATOR_EXACT!r} (and archive_max_states to bound the cost)",
        )


#: The multiplier settings DvD's bandit replaces (it sets every member's weight each iteration).
DVD_IGNORED_MULTIPLIER_SETTINGS = (
    "multiplier_init",
    "multiplier_max",
    "multiplier_lr",
    "multiplier_lr_scale",
    "multiplier_decrease_scale",
    "hold_multipliers",
    "multiplier_warmup_iters",
)


def _check_dvd(name: str, value: Any, values: Mapping[str, Any]) -> None:
    """DvD (App. D.3): a population objective (``log det K``) over PBT's members, weighted by a bandit.

    It needs ``pbt_members`` (the population) and episode-end rewards (one per episode), and refuses what
    it would ignore: a threshold ``delta`` and the multiplier settings (the bandit sets the weight)."""
    members = values.get("pbt_members")
    if not (_is_int(members) and members >= 2):
        raise _error(
            name,
            value,
            f"DvD's diversity is the log det of a kernel over a population trained jointly, and "
            f"pbt_members={members!r} trains one policy",
            "set pbt_members to the population size M >= 2 (e.g. method: dvd with pbt_members: 4)",
        )
    if values.get("delta") is not None:
        raise _error(
            name,
            value,
            f"DvD maximizes the population's log det K with no threshold, so delta={values.get('delta')!r} "
            "would be ignored",
            "drop delta (DvD's weight comes from its bandit, dvd_arms)",
        )
    if values.get("intrinsic_reward_at") != "episode_end":
        raise _error(
            name,
            value,
            f"DvD pays each whole episode's change of log det K at its last step, and "
            f"intrinsic_reward_at={values.get('intrinsic_reward_at')!r} asks for a reward at every step",
            "set intrinsic_reward_at='episode_end' (method: dvd does)",
        )
    defaults = SIPOSettings()
    for setting in DVD_IGNORED_MULTIPLIER_SETTINGS:
        given = values.get(setting, getattr(defaults, setting))
        if given != getattr(defaults, setting):
            raise _error(
                name,
                value,
                f"DvD's bandit sets every member's diversity weight each iteration (dvd_arms), so "
                f"{setting}={given!r} would be ignored",
                f"drop {setting}; choose the weights with dvd_arms (and alpha)",
            )


def _check_dvd_arms(name: str, value: Any, values: Mapping[str, Any]) -> None:
    ok = isinstance(value, (list, tuple)) and len(value) >= 1 and all(_is_number(a) and a >= 0 for a in value)
    if not ok:
        raise _error(
            name,
            value,
            "it must be a non-empty list of diversity weights >= 0",
            f"pass e.g. {list(DVD_ARMS)} (DvD's arms), or one weight for a fixed one",
        )


def _check_constraint_mode(name: str, value: Any, values: Mapping[str, Any]) -> None:
    """ "lagrangian" (GDA, Eq. 6) or "filter" (Sec. 6.3 ablation and RSPO, rllib_sipo.diversity.reward_switching)."""
    _choice(CONSTRAINT_MODES)(name, value, values)
    if value != "filter":
        return
    measure = values.get("diversity_measure")
    if measure not in CONSTRAINED_MEASURES:
        raise _error(
            name,
            value,
            f"the filter compares each episode's D_j with delta, and diversity_measure={measure!r} has no "
            "threshold (DIPG maximizes the MMD to the closest archive)",
            f"use constraint_mode='lagrangian' with {measure!r}, or diversity_measure in {list(CONSTRAINED_MEASURES)}",
        )
    multiplier_init = values.get("multiplier_init")
    if values.get("archives") and _is_number(multiplier_init) and multiplier_init == 0:
        raise _error(
            name,
            value,
            "the filter takes no dual step, so the multipliers stay at multiplier_init=0 and the filtered "
            "episodes' intrinsic objective weighs nothing",
            "set multiplier_init > 0, e.g. the WD setting's multiplier_max (App. D.4: the filter keeps the WD setting's "
            "hyperparameters)",
        )


def _check_diversity_aggregate(name: str, value: Any, values: Mapping[str, Any]) -> None:
    """``"excess"`` pays ``r_t - delta`` per step: a Lagrangian's threshold, for a measure that has one."""
    _choice(EPISODE_AGGREGATES)(name, value, values)
    if value != "excess":
        return
    mode, measure = values.get("constraint_mode", "lagrangian"), values.get("diversity_measure", "rbf")
    if mode != "lagrangian" or measure in ("mmd", "dvd"):
        raise _error(
            name,
            value,
            f"'excess' pays each step its reward minus delta under the Lagrangian, and constraint_mode={mode!r}, "
            f"diversity_measure={measure!r} (the filter switches whole episodes; DIPG and DvD have no threshold)",
            "use diversity_aggregate='mean' (or 'sum') with these, or constraint_mode='lagrangian'",
        )


def _auto_or(rule: Callable) -> Callable:
    """A rule that also accepts ``"auto"`` (chosen by the population driver after policy 1, App. B.6),
    but only without archives: with archives the value must be the driver's number."""

    def check(name: str, value: Any, values: Mapping[str, Any]) -> None:
        if isinstance(value, str) and value == AUTO:
            if values.get("archives"):
                raise _error(
                    name,
                    value,
                    "'auto' is chosen by the population driver after policy 1 and cannot be used with archives",
                    "run the population through train_population / rllib-sipo train, or set the value that "
                    "'rllib-sipo calibrate RUN_DIR' suggests",
                )
            return
        rule(name, value, values)

    return check


def _check_multiplier_lr_scale(name: str, value: Any, values: Mapping[str, Any]) -> None:
    _choice(MULTIPLIER_LR_SCALES)(name, value, values)
    if value == "delta" and values.get("archives") and values.get("delta") == 0:
        raise _error(
            name, value, "it divides the dual step by |delta|, and delta is 0", "use a non-zero delta or 'absolute'"
        )


def _check_intrinsic_reward_cap(name: str, value: Any, values: Mapping[str, Any]) -> None:
    if value is None:
        return
    if not _is_number(value) or value < 1:
        raise _error(
            name,
            value,
            "it must be None (no cap) or a number >= 1 (the cap is that many |delta| per state, and a cap below "
            "delta could never let D_j reach it)",
            "pass e.g. 2 (novelty beyond two thresholds is not paid), or None",
        )
    if values.get("diversity_measure", "rbf") not in ("rbf", "wd") or values.get("rbf_reward_form") == "paper":
        raise _error(
            name,
            value,
            "a cap in units of delta needs a novelty that grows from 0 (log-form SIPO-RBF, SIPO-WD)",
            "drop intrinsic_reward_cap, or use diversity_measure 'rbf' with rbf_reward_form 'log', or 'wd'",
        )


def _scales_by_horizon(values: Mapping[str, Any]) -> bool:
    """Whether the configured reward divides by ``H``: Eq. 7's and Eq. 8's "paper" forms and DIPG's witness."""
    measure = values.get("diversity_measure")
    return (
        measure == "mmd"
        or (measure == "rbf" and values.get("rbf_reward_form") == "paper")
        or (measure == "wd" and values.get("wd_reward_form") == "paper")
    )


def _check_intrinsic_reward_horizon(name: str, value: Any, values: Mapping[str, Any]) -> None:
    """A number > 0, and other than the default 1 only where the reward divides by it: the authors' RBF
    "log" form, WD's "td" form and CE have no ``1/H`` (it would be ignored)."""
    _number(0, strict=True, fix="pass a number > 0 (1 = no scaling)")(name, value, values)
    if value != SIPOSettings.intrinsic_reward_horizon and not _scales_by_horizon(values):
        forms = f"rbf_reward_form={values.get('rbf_reward_form')!r}, wd_reward_form={values.get('wd_reward_form')!r}"
        raise _error(
            name,
            value,
            "only the paper forms of Eq. 7 and 8 and DIPG divide by H, and with "
            f"diversity_measure={values.get('diversity_measure')!r} ({forms}) it would be ignored",
            "set rbf_reward_form='paper' (SIPO-RBF) or wd_reward_form='paper' (SIPO-WD), or drop intrinsic_reward_horizon",
        )


def _check_intrinsic_min_return(name: str, value: Any, values: Mapping[str, Any]) -> None:
    if value is not None and not _is_number(value):
        raise _error(
            name,
            value,
            "it must be None (every episode is paid) or a finite number (an episode's task return)",
            "pass the smallest task return that solves the task, e.g. half way from a random policy's return to "
            "a trained one's",
        )


def _check_multiplier_decrease_scale(name: str, value: Any, values: Mapping[str, Any]) -> None:
    if not _is_number(value) or not 0 < value <= 1:
        raise _error(
            name,
            value,
            "it must be a finite number in (0, 1]",
            "pass 1 (Eq. 6's symmetric step) or a fraction such as 0.1 (a met constraint's multiplier falls 10x slower)",
        )


def _check_multiplier_init(name: str, value: Any, values: Mapping[str, Any]) -> None:
    multiplier_max = values.get("multiplier_max")
    if not _is_number(value) or value < 0 or (_is_number(multiplier_max) and value > multiplier_max):
        raise _error(
            name,
            value,
            f"it must lie in [0, multiplier_max={multiplier_max}]",
            "lower multiplier_init or raise multiplier_max (Alg. 1 line 6 starts at 0)",
        )


def _check_wd_critic_hidden(name: str, value: Any, values: Mapping[str, Any]) -> None:
    if not isinstance(value, (list, tuple)) or not all(_is_int(h) and h >= 1 for h in value):
        raise _error(name, value, "it must be a list of positive ints (layer widths)", "pass e.g. [64, 64]")


def _check_diversity_features(name: str, value: Any, values: Mapping[str, Any]) -> None:
    try:
        FeatureSpec(value)
    except ValueError as error:
        raise SIPOSettingsError(f"SIPOConfig: {error}") from None


def _check_feature_bounds(name: str, value: Any, values: Mapping[str, Any]) -> None:
    if value is None:
        return
    fix = "pass [[low_1, ...], [high_1, ...]] with one finite bound per stacked feature and low <= high, or None"
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise _error(name, value, "it must be (low, high), two lists of equal length", fix)
    low, high = value
    if not all(isinstance(side, (list, tuple, np.ndarray)) for side in (low, high)) or len(low) != len(high):
        raise _error(name, value, "it must be (low, high), two lists of equal length", fix)
    if not len(low) or not all(_is_number(x) for x in [*low, *high]):
        raise _error(name, value, "every bound must be a finite number (and there must be at least one)", fix)
    if any(lo > hi for lo, hi in zip(low, high)):
        raise _error(name, value, "every low bound must be <= its high bound", fix)


def _check_archives(name: str, value: Any, values: Mapping[str, Any]) -> None:
    if not isinstance(value, (list, tuple)) or not all(isinstance(p, str) and p for p in value):
        raise _error(
            name,
            value,
            "it must be a list of archive paths (non-empty str)",
            "pass e.g. ['run/archives/archive_1.parquet'], or [] for the first policy",
        )


def _check_archive_policy_checkpoints(name: str, value: Any, values: Mapping[str, Any]) -> None:
    if not isinstance(value, (list, tuple)) or not all(isinstance(p, str) and p for p in value):
        raise _error(
            name,
            value,
            "it must be a list of Algorithm checkpoint paths (non-empty str), one per archive",
            "pass e.g. ['run/policy_1/SIPO_.../checkpoint_000009'], or [] (the population driver fills it)",
        )
    measure = values.get("diversity_measure")
    archives = values.get("archives") or []
    if measure not in ACTION_MEASURES:
        if value:
            raise _error(
                name,
                value,
                f"only the action-based measures {list(ACTION_MEASURES)} read the archived policies, and "
                f"diversity_measure={measure!r}",
                "drop archive_policy_checkpoints, or set diversity_measure='ce'",
            )
        return
    if len(value) != len(archives):
        raise _error(
            name,
            value,
            f"diversity_measure={measure!r} scores actions with the policy of every archive, so it needs one "
            f"checkpoint per archive ({len(archives)} archive(s), {len(value)} checkpoint(s))",
            "list the final checkpoint of each archive's policy in the order of archives (population.json's "
            "checkpoint_path; train_population and rllib-sipo train fill it)",
        )


def _check_shared_policy(name: str, value: Any, values: Mapping[str, Any]) -> None:
    if value is not None and (not isinstance(value, str) or not value):
        raise _error(
            name,
            value,
            "it must be None or a non-empty module id (str)",
            "pass e.g. shared_policy='shared' (one policy for every agent), or None",
        )


#: The measures PBT (``pbt_members``) can score the other members' current states with.
PBT_MEASURES = ("rbf", "wd", "dvd")


def _check_pbt_members(name: str, value: Any, values: Mapping[str, Any]) -> None:
    """PBT (paper Eq. 1): 0 = iterative learning, M >= 2 = M members jointly; the archives are the members."""
    if not _is_int(value) or value < 0 or value == 1:
        raise _error(
            name,
            value,
            "it must be 0 (iterative learning: one policy, constrained by archives) or an int M >= 2 "
            "(PBT: M policies trained jointly, each constrained against the others)",
            "pass e.g. pbt_members=4, or 0",
        )
    if not value:
        return
    conflicts = [
        ("archives", bool(values.get("archives")), "the members are each other's archives", "drop archives"),
        (
            "diversity_measure",
            values.get("diversity_measure") not in PBT_MEASURES,
            f"PBT scores the other members' current states, which only the state measures {list(PBT_MEASURES)} do",
            f"set diversity_measure to one of {list(PBT_MEASURES)}",
        ),
        (
            "constraint_mode",
            values.get("constraint_mode") != "lagrangian",
            "PBT is the constrained problem of Eq. 1, solved with the Lagrangian (GDA)",
            "drop constraint_mode",
        ),
        (
            "shared_policy",
            bool(values.get("shared_policy")),
            "every member already plays all agents of its episodes (one shared policy per member)",
            "drop shared_policy",
        ),
        (
            "feature_normalization",
            values.get("feature_normalization") == "minmax"
            and values.get("feature_bounds") is None
            and not (values.get("diversity_measure") == "dvd" and values.get("dvd_embedding") == "actions"),
            "min-max bounds come from archive files, and PBT has none",
            "set feature_bounds=[[low, ...], [high, ...]] (one per stacked feature), or feature_normalization='none'",
        ),
        (
            "rbf_estimator",
            values.get("rbf_estimator") != RBF_ESTIMATOR_EXACT,
            "a coreset summarizes a fixed archive, and PBT's archives change every batch",
            "drop rbf_estimator",
        ),
    ]
    for setting, conflict, rule, fix in conflicts:
        if conflict:
            raise _error(name, value, f"with {setting}={values.get(setting)!r}: {rule}", fix)
    for setting in ("delta", "alpha") if values.get("diversity_measure") != "dvd" else ("alpha",):
        if values.get(setting) is None or values.get(setting) == AUTO:
            raise _error(
                name,
                value,
                f"with {setting}={values.get(setting)!r}: PBT constrains every pair of members by D >= delta "
                "from the first iteration, and 'auto' is chosen from a first policy's archive, which PBT does not train",
                f"set {setting} to a number (e.g. the iterative example's value)",
            )


#: Settings SMERL (``smerl_latents``) would ignore: its one intrinsic head has no threshold, no constraint and
#: no multiplier (held at 1), no archive and no per-episode aggregate; each other than its default is refused.
SMERL_IGNORED = (
    "delta",
    "constraint_mode",
    "multiplier_max",
    "multiplier_lr",
    "multiplier_lr_scale",
    "multiplier_decrease_scale",
    "multiplier_init",
    "hold_multipliers",
    "multiplier_warmup_iters",
    "diversity_aggregate",
    "diversity_quantile",
    "intrinsic_reward_cap",
    "intrinsic_min_return",
    "intrinsic_reward_horizon",
    "archives",
    "archive_start_fraction",
    "archive_max_states",
    "pbt_members",
    "shared_policy",
)


def _check_smerl_latents(name: str, value: Any, values: Mapping[str, Any]) -> None:
    """SMERL (Kumar et al. 2020, App. D.3): 0 = not SMERL, M >= 2 = one policy conditioned on M latents, with
    ``diversity_measure="smerl"`` (either without the other is refused) and no setting it would ignore."""
    if not _is_int(value) or value < 0 or value == 1:
        raise _error(
            name,
            value,
            "it must be 0 (no latent) or an int M >= 2 (SMERL: one policy conditioned on M one-hot latents, each "
            "latent one policy of the population)",
            "pass e.g. smerl_latents=4 (= num_policies), or 0",
        )
    measure = values.get("diversity_measure")
    if bool(value) != (measure == "smerl"):
        raise _error(
            name,
            value,
            f"SMERL's latents and diversity_measure='smerl' go together, and diversity_measure={measure!r}",
            "write method: smerl with smerl_latents=M and smerl_return_threshold, or drop smerl_latents"
            if value
            else "set smerl_latents=M (the population's num_policies), or another diversity_measure",
        )
    if not value:
        return
    defaults = SIPOSettings()
    for setting in SMERL_IGNORED:
        given, default = values.get(setting), getattr(defaults, setting)
        if given != default and not (isinstance(given, (list, tuple)) and list(given) == list(default or [])):
            raise _error(
                name,
                value,
                f"SMERL's intrinsic reward alpha * log q(z | s) has no threshold, constraint, multiplier or archive, "
                f"so {setting}={given!r} would be ignored",
                f"drop {setting} (its default is {default!r})",
            )
    if values.get("alpha") == AUTO:
        raise _error(
            name,
            value,
            "alpha='auto' is calibrated for SIPO's constraint, which SMERL has not",
            "pass alpha=0.1 (App. D.3)",
        )
    if values.get("diversity_features") is None:
        raise _error(
            name,
            value,
            "SMERL appends the latent's one-hot to the observation, so the whole observation (diversity_features=None) "
            "would show the discriminator z itself",
            "set diversity_features to the env's own observation indices, e.g. [0, 1] (Navigation2D's position), "
            "{'slice': [0, d]}, or an 'info:KEY'",
        )
    if values.get("feature_normalization") == "minmax" and values.get("feature_bounds") is None:
        raise _error(
            name,
            value,
            "min-max bounds come from archive files, and SMERL has none",
            "set feature_bounds=[[low, ...], [high, ...]] (one per stacked feature), or feature_normalization='none'",
        )
    if values.get("smerl_return_threshold") is None:
        raise _error(
            name,
            value,
            "SMERL pays its intrinsic reward only to episodes whose task return reaches smerl_return_threshold, "
            "and none is given (no value fits every task)",
            "set smerl_return_threshold to 0.9 x the task's success return (App. D.3; e.g. 0.9 on Navigation2D, "
            "whose goal pays 1)",
        )


def _check_smerl_return_threshold(name: str, value: Any, values: Mapping[str, Any]) -> None:
    if value is None:
        return
    if not _is_number(value):
        raise _error(
            name, value, "it must be a finite number (a task return) or None", "pass 0.9 x the task's success return"
        )
    if not values.get("smerl_latents"):
        raise _error(
            name,
            value,
            f"only SMERL reads it, and smerl_latents={values.get('smerl_latents')!r}",
            "drop smerl_return_threshold (intrinsic_min_return gates the other measures), or write method: smerl",
        )


def _check_alpha(name: str, value: Any, values: Mapping[str, Any]) -> None:
    """A number >= 0 whose largest advantage weight ``alpha * multiplier_max`` is a float32: beyond that the
    combined advantage overflows once a constraint binds and the policy loss is 0 from then on."""
    _number(0, strict=False, fix="pass a number >= 0 (alpha=0 trains unconstrained, repeated PPO), or 'auto'")(
        name, value, values
    )
    weight = float(value) * float(values.get("multiplier_max", 1.0))
    if not math.isfinite(weight) or weight > float(np.finfo(np.float32).max):
        raise _error(
            name,
            value,
            f"alpha x multiplier_max = {weight:g} (multiplier_max={values.get('multiplier_max')!r}) is beyond float32's "
            f"{float(np.finfo(np.float32).max):g}, so the weighted advantages overflow once a constraint binds",
            "pass an alpha of the scale of the task reward per unit of diversity, e.g. 0.1-10 (Tables 9-12)",
        )


#: One rule per setting: ``rule(name, value, all_values)`` raises :class:`SIPOSettingsError`.
#: Zeros: alpha = 0 is the repeated-PPO baseline (kept); multiplier_max = 0 would clip every multiplier
#: to 0 and multiplier_lr = 0 would never move them, so both are refused with the setting that says so.
SETTING_RULES: Dict[str, Callable[[str, Any, Mapping[str, Any]], None]] = {
    "diversity_measure": _check_diversity_measure,
    "constraint_mode": _check_constraint_mode,
    "filter_intrinsic": _only_with(_choice(FILTER_INTRINSIC), "constraint_mode", "filter"),
    "action_novelty_form": _only_with(_choice(ACTION_NOVELTY_FORMS), "diversity_measure", "ce"),
    "delta": _auto_or(_check_delta),
    "alpha": _auto_or(_check_alpha),
    "multiplier_lr_scale": _check_multiplier_lr_scale,
    "multiplier_decrease_scale": _check_multiplier_decrease_scale,
    "diversity_aggregate": _check_diversity_aggregate,
    "diversity_quantile": _number(
        0,
        strict=True,
        maximum=1,
        none_means="D_j is the mean over episodes, Eq. 2",
        fix="pass e.g. 0.5 (D_j is the median episode's: a mixture of mostly archived episodes does not meet delta)",
    ),
    "intrinsic_reward_cap": _check_intrinsic_reward_cap,
    "intrinsic_min_return": _check_intrinsic_min_return,
    "archive_start_fraction": _number(
        0, strict=False, maximum=1, fix="pass e.g. 0.05 (the authors' code) or 0 (keep every archive state)"
    ),
    "multiplier_max": _number(
        0,
        strict=True,
        fix="pass a number > 0 (Table 12: 1; Table 10: 10); for unconstrained policies set alpha=0",
    ),
    "multiplier_lr": _number(
        0,
        strict=True,
        fix="pass a number > 0 (Table 12: 0.1); to keep the multipliers at multiplier_init set hold_multipliers=True",
    ),
    "multiplier_init": _check_multiplier_init,
    "hold_multipliers": _boolean,
    "multiplier_warmup_iters": _integer(0, "pass an int such as 0 (dual steps from the first iteration) or 10"),
    "rbf_sigma2": _number(
        0, strict=True, fix="pass a number > 0, or None", none_means="rbf_variance_per_dim x feature dim"
    ),
    "rbf_variance_per_dim": _number(0, strict=True, fix=f"pass a number > 0 (Table 9: {RBF_SIGMA2_PER_DIM})"),
    "rbf_reward_form": _choice(RBF_REWARD_FORMS),
    "rbf_chunk_size": _integer(1, "pass an int such as 1024"),
    "rbf_estimator": _choice(RBF_ESTIMATORS),
    "rbf_coreset_size": _only_with_all(
        _integer(1, f"pass an int such as {RBF_CORESET_SIZE}"), rbf_estimator=RBF_ESTIMATOR_CORESET
    ),
    # The WD critic's own settings (Sec. 5.2): ignored by SIPO-RBF and by the exact potential.
    "wd_critic_lr": _only_with_all(
        _number(0, strict=True, fix="pass a number > 0 (Table 12: 1e-4)"), diversity_measure="wd", wd_estimator="critic"
    ),
    "wd_clip": _only_with_all(
        _number(0, strict=True, fix=f"pass a number > 0 (Sec. 5.2: {WD_WEIGHT_CLIP})"),
        diversity_measure="wd",
        wd_estimator="critic",
    ),
    "wd_critic_hidden": _only_with_all(_check_wd_critic_hidden, diversity_measure="wd", wd_estimator="critic"),
    "wd_reward_form": _choice(WD_REWARD_FORMS),
    "wd_estimator": _only_with(_choice(WD_ESTIMATORS), "diversity_measure", "wd"),
    "intrinsic_reward_horizon": _check_intrinsic_reward_horizon,
    "value_norm_decay": _number(0, strict=False, maximum=1, fix="pass e.g. 0.99"),
    "intrinsic_reward_at": _choice(INTRINSIC_REWARD_AT),
    "diversity_features": _check_diversity_features,
    "feature_normalization": _choice(FEATURE_NORMALIZATIONS),
    "feature_bounds": _check_feature_bounds,
    "state_stack": _integer(1, "pass an int such as 4 (paper Sec. 5.2; 1 = no stacking)"),
    "archives": _check_archives,
    "archive_policy_checkpoints": _check_archive_policy_checkpoints,
    "archive_max_states": _integer(1, "pass an int such as 20000", none_means="every state"),
    "shared_policy": _check_shared_policy,
    "pbt_members": _check_pbt_members,
    "dvd_embedding": _only_with(_choice(DVD_EMBEDDINGS), "diversity_measure", "dvd"),
    "dvd_horizon": _only_with(
        _integer(1, "pass the env's episode length, e.g. 200", none_means="the env's time limit"),
        "diversity_measure",
        "dvd",
    ),
    "dvd_sigma2": _only_with(
        _number(0, strict=True, fix="pass a number > 0, or None", none_means="the embedding's length, App. D.3"),
        "diversity_measure",
        "dvd",
    ),
    "dvd_arms": _only_with_all(_check_dvd_arms, diversity_measure="dvd"),
    "smerl_latents": _check_smerl_latents,
    "smerl_return_threshold": _check_smerl_return_threshold,
    "recurrent_layer": _optional_choice(RECURRENT_LAYERS, none_means="RLlib's model_config decides: an MLP by default"),
}


def check_settings(values: Mapping[str, Any]) -> None:
    """Raises :class:`SIPOSettingsError` for the first SIPO setting in ``values`` that breaks its rule.

    ``values`` maps setting names (:data:`SIPO_SETTING_NAMES`) to values; missing ones take their
    defaults, unknown names are refused with the closest known ones. Pure: no Ray, no files
    (archive contents are checked by ``SIPOConfig.validate``).
    """
    unknown = [name for name in values if name not in SETTING_RULES]
    if unknown:
        close = difflib.get_close_matches(str(unknown[0]), SIPO_SETTING_NAMES, n=3)
        hint = f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
        if unknown[0] in DEPRECATED_SETTING_NAMES:  # read by the config entries, not by this pure check
            hint = f" It is the old name of {DEPRECATED_SETTING_NAMES[unknown[0]]!r}."
        raise SIPOSettingsError(
            f"SIPOConfig: unknown SIPO setting {unknown[0]!r}.{hint} Fix: use one of {list(SIPO_SETTING_NAMES)}."
        )
    defaults = SIPOSettings()
    merged = {name: values.get(name, getattr(defaults, name)) for name in SIPO_SETTING_NAMES}
    # Settings that others' rules read (the archives, for delta; the reward form) go first; PBT first of all
    # (it explains why archives or an "auto" value cannot be used).
    first = (
        "smerl_latents",
        "pbt_members",
        "archives",
        "diversity_measure",
        "constraint_mode",
        "rbf_reward_form",
        "multiplier_max",
    )
    for name in (*first, *(n for n in SIPO_SETTING_NAMES if n not in first)):
        SETTING_RULES[name](name, merged[name], merged)
