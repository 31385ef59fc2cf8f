"""Dual ascent on the Lagrange multipliers (paper Eq. 6, Alg. 1 line 23).

The Lagrangian of iteration i is ``-J(pi_i) - sum_j lambda_j (D_j - delta)``; its gradient in
``lambda_j`` is ``delta - D_j``, so a violated constraint (``D_j < delta``) raises ``lambda_j`` and
a satisfied one lowers it. Clipping to ``[0, lambda_max]`` is what Thm. 5.1 needs for convergence.
"""

from __future__ import annotations

import numpy as np


def dual_ascent_step(
    lambdas: np.ndarray,
    diversities: np.ndarray,
    *,
    delta: float,
    lr: float,
    lambda_max: float,
    decrease_scale: float = 1.0,
) -> np.ndarray:
    """``clip(lambda_j + lr * (delta - D_j), 0, lambda_max)`` for every archive j.

    A ``D_j`` that is NaN (no complete episode measured it this iteration) leaves ``lambda_j`` as is.
    ``decrease_scale`` multiplies the step of a met constraint (``D_j > delta``, a step down): 1 is Eq. 6.
    """
    lambdas = np.asarray(lambdas, dtype=np.float64)
    diversities = np.asarray(diversities, dtype=np.float64)
    if lambdas.shape != diversities.shape:
        raise ValueError(
            f"dual_ascent_step: {lambdas.shape[0] if lambdas.ndim else lambdas} multipliers but "
            f"{diversities.shape} diversity values; pass one D_j per archive."
        )
    gradient = delta - diversities
    gradient = np.where(gradient < 0, decrease_scale * gradient, gradient)
    stepped = np.clip(lambdas + lr * gradient, 0.0, lambda_max)
    return np.where(np.isnan(diversities), lambdas, stepped)
