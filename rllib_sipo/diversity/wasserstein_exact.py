"""The exact Kantorovich potential of SIPO-WD (``wd_estimator="exact"``): Eq. 8 without a trained critic.

Eq. 8 rewards a state by ``f(s) - mean_{x in X_j} f(x)``, where ``f`` is the dual potential of the
1-Wasserstein distance between the policy's states and archive ``j`` (Kantorovich-Rubinstein). The
paper estimates ``f`` with a weight-clipped critic (:mod:`rllib_sipo.diversity.wasserstein`). Here it
is solved exactly, by optimal transport (POT's network simplex, :func:`ot.emd`) between the states a
batch scores and the archive, with the Euclidean cost of the diversity features.

Why offer it: a critic only learns ``f`` where the two samples differ. Once a new policy sits on an
archived strategy, its states and the archive overlap, the critic's gap collapses towards 0 everywhere
(its scores elsewhere are whatever the clipped network extrapolates), and the constraint loses the
direction away from the archive at the very moment it is active (measured on the navigation task:
archive 3's critic rated the unvisited landmark 0.12 above the archived one, the batch's own
exploring states gave it nothing to fit). The exact potential is the c-transform of the archive's
dual variables, ``f(s) = min_k (||s - y_k|| - v_k)``: 1-Lipschitz everywhere, and for an archive on
one spot it is the distance to that spot, so any exploring state the policy reaches is paid by how
far it is from the archive, whether or not the rest of the batch overlaps.

Both forms of :func:`~rllib_sipo.diversity.wasserstein.wd_intrinsic_reward` use it unchanged: the
paper form's batch mean is the exact ``W_1`` (LP duality), the TD form telescopes as before.

Cost: one ``N x M`` transport problem per archive and batch (``N`` scored states, ``M`` archive
states). Episode-end scoring (a few hundred states against 20-odd) takes milliseconds; an archive
larger than :data:`EXACT_MAX_ARCHIVE_STATES` is thinned to that many states (evenly spaced rows, so
the same archive always gives the same subset).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

WD_ESTIMATORS = ("critic", "exact")
"""``critic``: Eq. 8's weight-clipped critic (Sec. 5.2, the paper). ``exact``: the optimal-transport potential."""
EXACT_MAX_ARCHIVE_STATES = 2048
"""Archive states one exact problem uses at most (memory ``N x M`` float64; 4000 x 2048 is 66 MB)."""
_EMD_MAX_ITERATIONS = 10_000_000
"""Network-simplex iterations; POT's default (1e5) stops short of the optimum on a few thousand states."""


def _thin(states: np.ndarray, limit: int) -> np.ndarray:
    if len(states) <= limit:
        return states
    return states[np.linspace(0, len(states) - 1, limit).round().astype(np.int64)]


class KantorovichPotential:
    """The exact ``W_1`` dual potential between ``states`` (the policy's) and ``archive``, fit once.

    ``potential(x)`` scores any states ``(n, d)``: ``min_k (||x - y_k|| - v_k)`` over the archive states
    ``y_k`` and their optimal dual variables ``v_k``. ``archive_mean`` is ``mean_k f(y_k) = -mean_k v_k``.
    Then ``mean(potential(states)) - archive_mean`` is the exact ``W_1(states, archive)`` (uniform weights),
    and ``potential(s) - archive_mean`` is the paper form's reward of ``s``.
    """

    def __init__(self, states: Tensor | np.ndarray, archive: Tensor | np.ndarray):
        import ot  # POT loads its backends on import: only where the exact estimator is used

        current = np.asarray(torch.as_tensor(states).detach().cpu(), dtype=np.float64)
        reference = _thin(
            np.asarray(torch.as_tensor(archive).detach().cpu(), dtype=np.float64), EXACT_MAX_ARCHIVE_STATES
        )
        if current.ndim != 2 or reference.ndim != 2 or current.shape[1] != reference.shape[1]:
            raise ValueError(
                f"states {current.shape} and archive {reference.shape} must be (N, d) and (M, d) with the same d; "
                "pass the scored states and the archive in the same feature space."
            )
        if not len(current) or not len(reference):
            raise ValueError(
                f"the exact potential needs states on both sides (got {len(current)} states, {len(reference)} archive "
                "states); score at least one state against a non-empty archive."
            )
        cost = ot.dist(current, reference, metric="euclidean")
        _, log = ot.emd(
            np.full(len(current), 1.0 / len(current)),
            np.full(len(reference), 1.0 / len(reference)),
            cost,
            numItermax=_EMD_MAX_ITERATIONS,
            log=True,
        )
        self._archive = torch.from_numpy(reference)
        self._duals = torch.from_numpy(np.asarray(log["v"], dtype=np.float64))
        self.archive_mean = float(-self._duals.mean())

    def __call__(self, states: Tensor) -> Tensor:
        """``f(states)``, shape ``(n,)``, on the device and in the dtype of ``states``."""
        x = torch.as_tensor(states)
        distances = torch.cdist(x.detach().to("cpu", torch.float64), self._archive)
        return (
            (distances - self._duals)
            .min(dim=1)
            .values.to(x.device, x.dtype if x.is_floating_point() else torch.float64)
        )
