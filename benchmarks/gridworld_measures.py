"""Reproduces Table 2 of the paper: diversity measures on the grid-world example (Sec. 4.2, App. B.5).

Usage, with the package installed (``pip install -e .``)::

    python benchmarks/gridworld_measures.py [--size 5]

Prints a markdown table with one row per pair of reference policies (``D(pi_1, pi_2)``,
``D(pi_1, pi_3)``), the paper's values for comparison, and notes on where and why they differ.

How each column is computed (policies from :func:`rllib_sipo.envs.gridworld.reference_policies`):

- KL, JSD_0/EMD: Eq. 10 with the state proposal ``q`` = the joint visitation of both policies, i.e. the
  non-terminal states of both trajectories (``2 * 2(N_G - 1)`` rows, 16 for ``N_G = 5``).
- JSD_1 (nats) and JSD_0 (bits): :func:`rllib_sipo.evaluation.metrics.action_jsd` on the two trajectories, with
  the probability of every taken action under both policies. In bits a disagreement costs 1, so JSD_0
  is the fraction of disagreeing steps, the unit App. B.5.1 uses ("8/16 = 1/2"); JSD_1 is reported in
  nats as in Table 2 ("log 2").
- action L2 (App. B.5.2): embeddings right = [1, 0], down = [0, -1] on every cell of the grid (the
  uniform state distribution), concatenated.
- state L2 (App. B.5.3): the two full trajectories, concatenated and time-aligned.
- state EMD (App. B.5.3): the 7 states of each trajectory other than the initial and final ones, unit
  mass each, Euclidean cost.
"""

from __future__ import annotations

import argparse

import numpy as np

from rllib_sipo.envs.gridworld import ACTION_EMBEDDINGS, ReferencePolicy, grid_cells, reference_policies
from rllib_sipo.evaluation.metrics import action_emd, action_jsd, action_kl, action_l2, state_emd, state_l2

PAIRS = (("pi_1", "pi_2"), ("pi_1", "pi_3"))
COLUMNS = ("KL", "JSD_1", "JSD_0", "EMD", "action L2", "state L2", "state EMD")
STATE_BASED = ("state L2", "state EMD")
ACTION_BASED = ("KL", "JSD_1", "JSD_0", "EMD", "action L2")

PAPER_TABLE_2 = {
    ("pi_1", "pi_2"): ("+inf", "log 2", "1/2", "1/2", "sqrt(7)", "2 sqrt(2)", "5.7"),
    ("pi_1", "pi_3"): ("+inf", "log 2", "1/8", "1/8", "1", "(unreadable)", "11.3 or 11.5 (OCR)"),
}
"""Table 2 as far as the OCR of ``paper/sipo-paper.md`` can be read (the JSD_0/EMD column is one)."""

NOTES_N_G_5 = (
    "Exact values: JSD_1 = log 2, JSD_0 = EMD = 11/16 and 1/8, action L2 = sqrt(14) and sqrt(2), "
    "state L2 = 2 sqrt(2) and 4 sqrt(2), state EMD = 4 sqrt(2) and 10 sqrt(2).",
    "action L2: ||[1, 0] - [0, -1]|| = sqrt(2) per disagreeing cell; on 7 and 1 cells (App. B.5.2) this "
    "gives sqrt(2) times the paper's sqrt(7) and 1 (which count a unit per cell); the ratio sqrt(7) agrees.",
    "JSD_0/EMD: the paper's 1/2 counts 4 + 4 disagreements on the two trajectories; with pi_1 agreeing "
    "with pi_3 off the start (needed for 1/8) and differing from pi_2 on 7 cells, pi_1 disagrees with "
    "pi_2 on 7 of pi_2's 8 states, giving (4 + 7)/16.",
    "state EMD(pi_1, pi_3): f(x, y) = (x + y)/sqrt(2) is 1-Lipschitz, so by Kantorovich-Rubinstein "
    "EMD >= sum f(pi_1) - sum f(pi_3) = (32 - 12)/sqrt(2) = 10 sqrt(2) = 14.14, attained by the "
    "time-aligned matching; no Euclidean reading of App. B.5.3 gives the OCR's 11.3 (= 8 sqrt(2)).",
)
"""Why the measured rows differ from the paper's where they do (printed for ``N_G = 5``)."""


def pair_measures(pi_a: ReferencePolicy, pi_b: ReferencePolicy) -> dict[str, float]:
    """Every Table 2 measure ``D(pi_a, pi_b)``, keyed by :data:`COLUMNS` (see the module docstring)."""
    run_a, run_b = pi_a.trajectory(), pi_b.trajectory()
    states_a, states_b = run_a[:-1], run_b[:-1]
    visited = np.concatenate([states_a, states_b])
    p, q = pi_a.action_probs(visited), pi_b.action_probs(visited)

    def taken_action_probs(states: np.ndarray, policy: ReferencePolicy) -> np.ndarray:
        taken = policy.actions(states)
        rows = np.arange(len(states))
        return np.stack([pi_a.action_probs(states)[rows, taken], pi_b.action_probs(states)[rows, taken]], axis=1)

    on_a, on_b = taken_action_probs(states_a, pi_a), taken_action_probs(states_b, pi_b)
    cells = grid_cells(pi_a.size)
    return {
        "KL": action_kl(p, q),
        "JSD_1": action_jsd(on_a, on_b, gamma=1.0),
        "JSD_0": action_jsd(on_a, on_b, gamma=0.0, base=2.0),
        "EMD": action_emd(p, q),
        "action L2": action_l2(ACTION_EMBEDDINGS[pi_a.actions(cells)], ACTION_EMBEDDINGS[pi_b.actions(cells)]),
        "state L2": state_l2(run_a, run_b),
        "state EMD": state_emd(run_a[1:-1], run_b[1:-1]),
    }


def gridworld_measures(size: int = 5) -> dict[tuple[str, str], dict[str, float]]:
    """:func:`pair_measures` for both rows of Table 2 on a grid of side ``size``."""
    policies = reference_policies(size)
    return {pair: pair_measures(policies[pair[0]], policies[pair[1]]) for pair in PAIRS}


def markdown_table(measures: dict[tuple[str, str], dict[str, float]], size: int) -> str:
    """The measured rows, then the paper's rows, as one markdown table."""
    header = ["", "source", *COLUMNS]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for pair in PAIRS:
        values = [f"{measures[pair][c]:.4f}" if np.isfinite(measures[pair][c]) else "+inf" for c in COLUMNS]
        lines.append(f"| D({pair[0]}, {pair[1]}) | this script, N_G={size} | " + " | ".join(values) + " |")
    if size == 5:
        for pair in PAIRS:
            lines.append(f"| D({pair[0]}, {pair[1]}) | paper Table 2 | " + " | ".join(PAPER_TABLE_2[pair]) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=5, help="grid side N_G (the paper uses 5)")
    args = parser.parse_args(argv)
    measures = gridworld_measures(args.size)
    print(markdown_table(measures, args.size))
    print()
    print("JSD_1 in nats, JSD_0 in bits; every other column is unitless or in grid cells.")
    near, far = measures[PAIRS[0]], measures[PAIRS[1]]
    print(
        "state-based measures rate pi_3 farther from pi_1 than pi_2 is: "
        + str(all(far[c] > near[c] for c in STATE_BASED))
    )
    print(
        "action-based measures rate pi_2 at least as far from pi_1 as pi_3 is: "
        + str(all(near[c] >= far[c] for c in ACTION_BASED))
    )
    if args.size == 5:
        print()
        print("\n".join(f"- {note}" for note in NOTES_N_G_5))


if __name__ == "__main__":
    main()
