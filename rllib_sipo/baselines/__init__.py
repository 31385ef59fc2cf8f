"""The methods of the paper's comparison (SIPO, its baselines and ablations) by name."""

from rllib_sipo.baselines.methods import (
    METHOD_KEY,
    METHODS,
    Method,
    MethodError,
    expand_method,
    method_config,
    method_of,
    method_settings,
)

__all__ = [
    "METHOD_KEY",
    "METHODS",
    "Method",
    "MethodError",
    "expand_method",
    "method_config",
    "method_of",
    "method_settings",
]
