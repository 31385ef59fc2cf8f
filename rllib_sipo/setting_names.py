"""SIPO's renamed settings, declared once: the old name of each, and the one function that maps them.

The multiplier settings were called ``lambda_*`` beside PPO's ``lambda_`` (the GAE lambda) in the same
config, and ``rbf_gamma`` is a per-dimension variance (``sigma^2 = rbf_gamma x feature dim``) where
"gamma" usually means an inverse width. The old names keep working for one release:
:func:`renamed_settings` maps a config dict (or keyword arguments) to the new names, with a
``DeprecationWarning`` per old name, at every entry: ``SIPOConfig.training(...)``, YAML ``config:``
blocks and ``--config`` (:mod:`rllib_sipo.population.experiment`), the configs of ``train_population``
and ``train_sweep``, and ``method_config`` / ``method_settings``. What the package recorded itself before
the rename (the configs and calibration in ``population.json``, ``sweep.json``, Tune's trial params, the
config in a checkpoint) maps the same way, silently (``warn=False``): resuming a run directory written
with the old names works as before.

Glue: plain data and one function, importing no layer, so that every layer may call it, the baselines
(the bottom layer) included. :class:`SIPOSettingsError` is defined here for the same reason;
:mod:`rllib_sipo.algorithm.settings` exports it with the rules.
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any, Dict, Mapping

__all__ = ["DEPRECATED_SETTING_NAMES", "DEPRECATION_NOTE", "SIPOSettingsError", "renamed_settings"]

#: Old setting name -> new name (renamed in 0.1.0; the old names are removed in the next release).
DEPRECATED_SETTING_NAMES: Dict[str, str] = {
    "lambda_init": "multiplier_init",
    "lambda_max": "multiplier_max",
    "lambda_lr": "multiplier_lr",
    "lambda_lr_scale": "multiplier_lr_scale",
    "lambda_decrease_scale": "multiplier_decrease_scale",
    "lambda_warmup_iters": "multiplier_warmup_iters",
    "fixed_lambda": "hold_multipliers",
    "rbf_gamma": "rbf_variance_per_dim",
}


#: What every warning for an old name says (the CLI shows the warnings that say it).
DEPRECATION_NOTE = "is deprecated and is removed in the next release"
_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep


class SIPOSettingsError(ValueError):
    """A SIPO setting breaks a rule; the message names the value, the rule and the fix."""


def _outside_the_package() -> int:
    """The ``stacklevel`` of the first frame outside this package, for a ``warnings.warn`` in the caller:
    the user's call (``SIPOConfig().training(...)``, ``train_population(...)``, their ``__main__``), where
    Python shows a DeprecationWarning, however deep in the package the old name was read."""
    frame, level = sys._getframe(2), 2  # the caller of renamed_settings: stacklevel 2 of its warnings.warn
    while frame is not None and frame.f_code.co_filename.startswith(_PACKAGE_DIR):
        frame, level = frame.f_back, level + 1
    return level


def renamed_settings(values: Mapping[str, Any], *, where: str = "SIPOConfig", warn: bool = True) -> Dict[str, Any]:
    """``values`` with every old setting name (:data:`DEPRECATED_SETTING_NAMES`) replaced by its new one.

    Each old name warns with a ``DeprecationWarning`` naming both names (``warn=False``: for what the
    package recorded itself). Giving an old name and its new one together is refused with
    :class:`SIPOSettingsError`: which value was meant is not known. The order of the keys is kept, other
    keys pass unchanged, ``values`` is not changed. ``where`` names the source in the messages; the
    warning points at the first caller outside the package.
    """
    renamed: Dict[str, Any] = {}
    for name, value in values.items():
        new = DEPRECATED_SETTING_NAMES.get(name) if isinstance(name, str) else None
        if new is None:
            renamed[name] = value
            continue
        if new in values:
            raise SIPOSettingsError(
                f"{where}: {name}={value!r} is invalid: it is the old name of {new}, which is given too "
                f"({new}={values[new]!r}), and a setting takes one value. Fix: drop {name} and keep {new}."
            )
        if warn:
            warnings.warn(
                f"{where}: the setting {name!r} {DEPRECATION_NOTE}: it is called {new!r} now. "
                f"Fix: write {new}={value!r}.",
                DeprecationWarning,
                stacklevel=_outside_the_package(),
            )
        renamed[new] = value
    return renamed
