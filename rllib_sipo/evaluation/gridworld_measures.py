"""Table 2 of the paper: action- and state-based diversity measures on the grid world (Sec. 4.2, App. B.5).

The reference policies are :func:`rllib_sipo.envs.gridworld.reference_policies` (Fig. 3, rebuilt from the
trajectories in the authors' released grid-world script). How each column is computed:

- KL, JSD_0/EMD: Eq. 10 with the state proposal ``q`` = the joint visitation of both policies, i.e. the
  non-terminal states of both trajectories (``2 * 2(N_G - 1)`` rows, 16 for ``N_G = 5``).
- JSD_1 (nats) and JSD_0 (bits): :func:`~rllib_sipo.evaluation.metrics.action_jsd` on the two
  trajectories, with the probability of every taken action under both policies. In bits a
  disagreement costs 1, so JSD_0 is the fraction of disagreeing steps, the unit App. B.5.1 uses
  ("8/16 = 1/2"); JSD_1 is reported in nats as in Table 2 ("log 2").
- action L2 (App. B.5.2): embeddings right = [1, 0], down = [0, -1] on every cell of the grid (the
  uniform state distribution), concatenated.
- state L2 (App. B.5.3): the two full trajectories, concatenated and time-aligned.
- state EMD (App. B.5.3): the 7 states of each trajectory other than the initial and final ones, unit
  mass each, Euclidean cost (the authors' script solves the same transport problem).

``benchmarks/gridworld_measures.py`` prints :func:`markdown_table`; ``notebooks/diversity_measures.ipynb``
shows it with plots; ``tests/envs/test_gridworld.py`` checks every value against its exact form.
Like the measures it computes, it loads no Ray.
"""

from __future__ import annotations

import math

import numpy as np

from rllib_sipo.envs.gridworld import ACTION_EMBEDDINGS, DEFAULT_SIZE, ReferencePolicy, grid_cells, reference_policies
from rllib_sipo.evaluation.metrics import action_emd, action_jsd, action_kl, action_l2, state_emd, state_l2

NEAR = ("pi_1", "pi_2")
"""The pair that looks alike (two zigzags along the diagonal)."""
FAR = ("pi_1", "pi_3")
"""The pair that looks different (a zigzag and the boundary)."""
PAIRS = (NEAR, FAR)

KL = "KL"
JSD_1 = "JSD_1"
JSD_0 = "JSD_0"
EMD = "EMD"
ACTION_L2 = "action L2"
STATE_L2 = "state L2"
STATE_EMD = "state EMD"
COLUMNS = (KL, JSD_1, JSD_0, EMD, ACTION_L2, STATE_L2, STATE_EMD)
STATE_BASED = (STATE_L2, STATE_EMD)
ACTION_BASED = (KL, JSD_1, JSD_0, EMD, ACTION_L2)

SQRT2 = math.sqrt(2.0)
EXACT_N_G_5 = {
    NEAR: {
        KL: math.inf,
        JSD_1: math.log(2.0),
        JSD_0: 9 / 16,
        EMD: 9 / 16,
        ACTION_L2: SQRT2 * math.sqrt(5.0),
        STATE_L2: 2 * SQRT2,
        STATE_EMD: 4 * SQRT2,
    },
    FAR: {
        KL: math.inf,
        JSD_1: math.log(2.0),
        JSD_0: 1 / 8,
        EMD: 1 / 8,
        ACTION_L2: SQRT2 * 1.0,
        STATE_L2: 2 * math.sqrt(6.0),
        STATE_EMD: 8 * SQRT2,
    },
}
"""The exact values for ``N_G = 5`` (closed forms of what :func:`gridworld_measures` computes)."""

PAPER_TABLE_2 = {
    NEAR: ("+inf", "log 2", "1/2", "1/2", "sqrt(7)", "2 sqrt(2)", "5.7"),
    FAR: ("+inf", "log 2", "1/8", "1/8", "1", "unreadable ('200' in the OCR)", "11.3"),
}
"""Table 2 as far as the OCR of the paper can be read (its JSD_0/EMD column is one column)."""

REPRODUCED = {
    NEAR: (KL, JSD_1, STATE_L2, STATE_EMD),
    FAR: (KL, JSD_1, JSD_0, EMD, ACTION_L2, STATE_L2, STATE_EMD),
}
"""The cells of Table 2 these policies reproduce (action L2 in the paper's unit of one per differing
cell; the far state L2 is unreadable in the paper, and 2 sqrt(6) is what the authors' script prints)."""

NOTES_N_G_5 = (
    "Exact values: JSD_1 = log 2, JSD_0 = EMD = 9/16 and 1/8, action L2 = sqrt(2) sqrt(5) and sqrt(2), "
    "state L2 = 2 sqrt(2) and 2 sqrt(6), state EMD = 4 sqrt(2) = 5.66 and 8 sqrt(2) = 11.31.",
    "The trajectories are the three of the authors' grid-world script (pi_1 and pi_2 zigzag across the "
    "diagonal, pi_3 follows the boundary); its Euclidean EMD gives the same 5.66 and 11.31, and its L2 "
    "the same 2 sqrt(2) and 2 sqrt(6).",
    "action L2: ||[1, 0] - [0, -1]|| = sqrt(2) per disagreeing cell, so the paper's unit per cell is ours "
    "/ sqrt(2): 1 for (pi_1, pi_3) as in the paper; 5 cells for (pi_1, pi_2) (the paper counts 7: actions "
    "off the paths are arbitrary, and App. B.5 takes them to be the same).",
    "JSD_0/EMD(pi_1, pi_2): the paper's 1/2 counts 4 + 4 disagreements on the two trajectories; pi_2 and "
    "pi_3 both visit the cell below the start and act differently there, and pi_1 agrees with pi_3 off "
    "the start (needed for JSD_0(pi_1, pi_3) = 1/8), so pi_1 disagrees with pi_2 on 5 of pi_2's 8 states: "
    "(4 + 5)/16. The paper's 1/2 and 1/8 cannot both hold.",
)
"""Why the measured rows differ from the paper's where they do (printed for ``N_G = 5``)."""


def pair_measures(pi_a: ReferencePolicy, pi_b: ReferencePolicy) -> dict[str, float]:
    """Every Table 2 measure ``D(pi_a, pi_b)``, keyed by :data:`COLUMNS` (see the module docstring)."""
    run_a, run_b = pi_a.trajectory(), pi_b.trajectory()
    states_a, states_b = run_a[:-1], run_b[:-1]  # the states where an action is taken
    visited = np.concatenate([states_a, states_b])
    p, q = pi_a.action_probs(visited), pi_b.action_probs(visited)

    def taken_action_probs(states: np.ndarray, policy: ReferencePolicy) -> np.ndarray:
        """Columns: the probability of ``policy``'s action under ``pi_a`` and under ``pi_b``."""
        taken = policy.actions(states)
        rows = np.arange(len(states))
        return np.stack([pi_a.action_probs(states)[rows, taken], pi_b.action_probs(states)[rows, taken]], axis=1)

    on_a, on_b = taken_action_probs(states_a, pi_a), taken_action_probs(states_b, pi_b)
    cells = grid_cells(pi_a.size)
    return {
        KL: action_kl(p, q),
        JSD_1: action_jsd(on_a, on_b, gamma=1.0),
        JSD_0: action_jsd(on_a, on_b, gamma=0.0, base=2.0),
        EMD: action_emd(p, q),
        ACTION_L2: action_l2(ACTION_EMBEDDINGS[pi_a.actions(cells)], ACTION_EMBEDDINGS[pi_b.actions(cells)]),
        STATE_L2: state_l2(run_a, run_b),
        STATE_EMD: state_emd(run_a[1:-1], run_b[1:-1]),
    }


def gridworld_measures(size: int = DEFAULT_SIZE) -> dict[tuple[str, str], dict[str, float]]:
    """:func:`pair_measures` for both rows of Table 2 on a grid of side ``size``."""
    policies = reference_policies(size)
    return {pair: pair_measures(policies[pair[0]], policies[pair[1]]) for pair in PAIRS}


def format_value(value: float) -> str:
    """Four decimals, or ``+inf``."""
    return f"{value:.4f}" if np.isfinite(value) else "+inf"


def pair_label(pair: tuple[str, str]) -> str:
    """``D(pi_1, pi_2)``."""
    return f"D({pair[0]}, {pair[1]})"


def markdown_table(measures: dict[tuple[str, str], dict[str, float]], size: int) -> str:
    """The measured rows, then (for ``N_G = 5``) the paper's rows, as one markdown table."""
    rows = [
        [pair_label(pair), f"ours, N_G={size}", *(format_value(measures[pair][c]) for c in COLUMNS)] for pair in PAIRS
    ]
    if size == DEFAULT_SIZE:
        rows += [[pair_label(pair), "paper Table 2", *PAPER_TABLE_2[pair]] for pair in PAIRS]
    # Formatted here rather than with population.progress.markdown_table, which imports Ray: this
    # module, the benchmark and the notebook need only numpy and scipy.
    lines = ["| " + " | ".join(["", "source", *COLUMNS]) + " |", "|" + "---|" * (len(COLUMNS) + 2)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])


def verdicts(measures: dict[tuple[str, str], dict[str, float]]) -> dict[str, bool]:
    """Table 2's conclusion as two checks: the state-based measures rate the far pair farther, the
    action-based ones rate the near pair at least as far (the intuition they violate)."""
    near, far = measures[NEAR], measures[FAR]
    return {
        "state-based measures rate pi_3 farther from pi_1 than pi_2 is": all(far[c] > near[c] for c in STATE_BASED),
        "action-based measures rate pi_2 at least as far from pi_1 as pi_3 is": all(
            near[c] >= far[c] for c in ACTION_BASED
        ),
    }
