"""Reproduces Table 2 of the paper: diversity measures on the grid-world example (Sec. 4.2, App. B.5).

Usage, with the package installed (``pip install -e .``)::

    python benchmarks/gridworld_measures.py [--size 5]

Prints a markdown table with one row per pair of reference policies (``D(pi_1, pi_2)``,
``D(pi_1, pi_3)``), the paper's values for comparison, Table 2's conclusion as two checks, and notes on
where and why the values differ. The measures are :mod:`rllib_sipo.evaluation.gridworld_measures`.
"""

from __future__ import annotations

import argparse

from rllib_sipo.envs.gridworld import DEFAULT_SIZE
from rllib_sipo.evaluation import gridworld_measures as G


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=DEFAULT_SIZE, help="grid side N_G (the paper uses 5)")
    args = parser.parse_args(argv)
    measures = G.gridworld_measures(args.size)
    print(G.markdown_table(measures, args.size))
    print()
    print("JSD_1 in nats, JSD_0 in bits; every other column is unitless or in grid cells.")
    for claim, holds in G.verdicts(measures).items():
        print(f"{claim}: {holds}")
    if args.size == DEFAULT_SIZE:
        print()
        print("\n".join(f"- {note}" for note in G.NOTES_N_G_5))


if __name__ == "__main__":
    main()
