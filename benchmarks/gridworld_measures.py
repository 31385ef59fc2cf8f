"""Reproduces Table 2 of the paper: diversity measures on the grid-world example (Sec. 4.2, App. B.5).

Usage, with the package installed (``pip install -e .``)::

    python benchmarks/gridworld_measures.py [--size 5]

Prints a markdown table with one row per pair of reference policies (``D(pi_1, pi_2)``,
``D(pi_1, pi_3)``), the paper's values for comparison, Table 2's conclusion as two checks, and notes on
where and why the values differ; ``--record gridworld`` keeps them for the manual's results page. The measures are :mod:`rllib_sipo.evaluation.gridworld_measures`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rllib_sipo.envs.gridworld import DEFAULT_SIZE
from rllib_sipo.evaluation import gridworld_measures as G

if __package__ in (None, ""):  # run as a script: make the repository's `benchmarks` package importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.results_record import add_record_argument, record_run, refuse_unknown_record  # noqa: E402 (after the path fix)


def measure_rows(size: int) -> list[dict]:
    """One row per pair of reference policies: its label, the grid side and every measure (for ``--record``)."""
    return [{"pair": list(pair), "size": size, **values} for pair, values in G.gridworld_measures(size).items()]


def render(rows: list[dict]) -> str:
    """The benchmark's output from :func:`measure_rows`: the table beside the paper's, Table 2's conclusion as
    two checks, and (for the paper's N_G = 5) where and why the values differ."""
    size = rows[0]["size"]
    measures = {tuple(r["pair"]): {k: v for k, v in r.items() if k not in ("pair", "size")} for r in rows}
    lines = [
        G.markdown_table(measures, size),
        "",
        "JSD_1 in nats, JSD_0 in bits; every other column is unitless or in grid cells.",
        "",
    ]
    lines += [f"- {claim}: {holds}" for claim, holds in G.verdicts(measures).items()]
    if size == DEFAULT_SIZE:
        lines += ["", *(f"- {note}" for note in G.NOTES_N_G_5)]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=DEFAULT_SIZE, help="grid side N_G (the paper uses 5)")
    add_record_argument(parser, "gridworld")
    args = parser.parse_args(argv)
    refuse_unknown_record(parser, args.record)
    started = time.time()
    rows = measure_rows(args.size)
    print(render(rows))
    if args.record:
        print(f"recorded in {record_run(args.record, rows, 'benchmarks/gridworld_measures.py', argv, started)}")


if __name__ == "__main__":
    main()
