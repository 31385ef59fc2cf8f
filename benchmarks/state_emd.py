"""``state_emd`` before and after POT (issue 14, item 5), timed in one run on the same state sets.

``before``: the former implementation, kept here as the reference: the Hungarian assignment
(:func:`scipy.optimize.linear_sum_assignment`) for equal sizes, else the ``n*m``-variable transport LP
solved by HiGHS (:func:`scipy.optimize.linprog`). ``after``: :func:`rllib_sipo.evaluation.metrics.state_emd`,
POT's exact network simplex. Both are exact, so the table also prints their relative difference.

The state sets are 2-D Gaussian clouds (the navigation env's feature space), the second one shifted.
``before`` is skipped above ``--before-max`` states per side (the LP needs > 4 minutes at 1500 x 1600).

    OMP_NUM_THREADS=1 python benchmarks/state_emd.py
    OMP_NUM_THREADS=1 python benchmarks/state_emd.py --sizes 200x210 800x850 --before-max 900
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import scipy.sparse
from scipy.optimize import linear_sum_assignment, linprog
from scipy.spatial.distance import cdist

from rllib_sipo.evaluation.metrics import state_emd

DEFAULT_SIZES = ("200x200", "200x210", "800x800", "800x850", "1500x1600", "2000x2000", "4000x4100")


def state_emd_before(a: np.ndarray, b: np.ndarray) -> float:
    """The implementation before issue 14: assignment for n = m, else the HiGHS transport LP."""
    cost = cdist(a, b)
    n, m = cost.shape
    if n == m:
        rows, cols = linear_sum_assignment(cost)
        return float(cost[rows, cols].sum())
    mass = float(min(n, m))
    row_sums = scipy.sparse.kron(scipy.sparse.eye(n), np.ones((1, m)))
    col_sums = scipy.sparse.kron(np.ones((1, n)), scipy.sparse.eye(m))
    result = linprog(
        cost.ravel(),
        A_eq=scipy.sparse.vstack([row_sums, col_sums]).tocsr(),
        b_eq=np.concatenate([np.full(n, mass / n), np.full(m, mass / m)]),
        bounds=(0.0, None),
        method="highs",
    )
    if result.status != 0:
        raise RuntimeError(result.message)
    return float(result.fun)


def timed(fn, *args) -> tuple[float, float]:
    start = time.perf_counter()
    value = fn(*args)
    return value, time.perf_counter() - start


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=list(DEFAULT_SIZES), help="NxM state-set sizes")
    parser.add_argument("--before-max", type=int, default=900, help="largest side timed with the former LP")
    parser.add_argument("--dim", type=int, default=2)
    args = parser.parse_args(argv)
    print(
        f"state_emd before/after, {args.dim}-D states, one run; OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, "
        f"1-min load average {os.getloadavg()[0]:.1f} at start"
    )
    print(
        "| n x m | before (assignment / HiGHS LP) s | after (POT network simplex) s | speedup | relative difference |"
    )
    print("|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    state_emd(rng.normal(size=(2, args.dim)), rng.normal(size=(3, args.dim)))  # warm-up: POT's import and first call
    for size in args.sizes:
        n, m = (int(part) for part in size.split("x"))
        a = rng.normal(size=(n, args.dim))
        b = rng.normal(size=(m, args.dim)) + 0.3
        after, after_s = timed(state_emd, a, b)
        if max(n, m) <= args.before_max:
            before, before_s = timed(state_emd_before, a, b)
            cells = f"{before_s:.2f} | {after_s:.2f} | {before_s / after_s:.0f}x | {abs(after - before) / before:.1e}"
        else:
            cells = f"skipped (> --before-max {args.before_max}) | {after_s:.2f} | - | -"
        print(f"| {n} x {m} | {cells} |", flush=True)
    print(f"1-min load average {os.getloadavg()[0]:.1f} at end")


if __name__ == "__main__":
    main()
