"""Argument checks shared by the diversity math: each error names the value, the rule and the fix."""

from __future__ import annotations

import math


def check_positive(value: float, name: str, fix: str) -> None:
    """Raise ``ValueError`` unless ``value`` is a finite number > 0 (bools are refused)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool) or not (math.isfinite(number) and number > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}; {fix}")
