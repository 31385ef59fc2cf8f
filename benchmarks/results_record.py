"""Benchmark results recorded for the manual: one data file per table, its provenance, and the page's Markdown.

A benchmark run with ``--record NAME`` keeps what it measured in the repository, so a results page is
generated from the numbers a benchmark wrote and cannot drift from them:

- ``docs/results/data/NAME.json``: ``{"provenance": ..., "rows": [...]}``, the rows as the benchmark
  produced them and where they came from (:func:`provenance`: the command, the commit, when, the machine
  and its load, the versions of Python, Ray and torch);
- ``docs/results/_generated_NAME.md``: a "do not edit" comment, the provenance as one sentence and the
  benchmark's own rendering of the rows (:data:`RENDERERS`), which the results page ``{include}``\\ s.

``python benchmarks/results_record.py`` regenerates every ``_generated_NAME.md`` from its data file (after
a change of a renderer); ``tests/test_results_record.py`` checks that each committed one equals that
rendering, so an edited number fails the suite.
"""

from __future__ import annotations

import importlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

REPO = Path(__file__).resolve().parents[1]
DATA_DIR = REPO / "docs" / "results" / "data"
PAGES_DIR = REPO / "docs" / "results"

#: Recorded table name -> ``module:function`` rendering its rows as Markdown (imported only when used, so
#: this module loads no benchmark and no Ray).
RENDERERS: Dict[str, str] = {
    "compare_cooperative": "benchmarks.compare:render_tables",
    "compare_navigation": "benchmarks.compare:render_tables",
    "compare_navigation_smerl_dvd": "benchmarks.compare:render_tables",
    "gridworld": "benchmarks.gridworld_measures:render",
    "landmarks_nl4": "benchmarks.landmarks:render_tables",
    "landmarks_nl5": "benchmarks.landmarks:render_tables",
}


def _git(*args: str) -> str:
    try:
        done = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return ""
    return done.stdout.strip() if done.returncode == 0 else ""


def _version(module: str) -> Optional[str]:
    try:
        return importlib.import_module(module).__version__
    except Exception:  # not installed, or no version: the record says so
        return None


def provenance(script: str, argv: Optional[Sequence[str]], started: float) -> Dict[str, Any]:
    """Where a benchmark's numbers came from: ``python SCRIPT ARGS``, commit (``+dirty`` with local changes),
    start and end (UTC), CPU cores and load average at the end, and the versions that ran it."""
    args = list(sys.argv[1:] if argv is None else argv)
    commit = _git("rev-parse", "--short", "HEAD") or "unknown"
    if _git("status", "--porcelain", "--untracked-files=no", "--", "rllib_sipo", "benchmarks", "tuned_examples"):
        commit += "+dirty"
    return {
        "command": " ".join(["python", script, *args]),
        "commit": commit,
        "started_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime(started)),
        "finished_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
        "cpu_cores": os.cpu_count(),
        "load_average_at_end": [round(x, 1) for x in os.getloadavg()],
        "machine": f"{platform.system()} {platform.machine()}",
        "python": platform.python_version(),
        "ray": _version("ray"),
        "torch": _version("torch"),
    }


def provenance_sentence(record: Dict[str, Any]) -> str:
    """The provenance as the sentence above a generated table."""
    load = " ".join(f"{x:.1f}" for x in record.get("load_average_at_end") or [])
    versions = ", ".join(f"{name} {record[name]}" for name in ("python", "ray", "torch") if record.get(name))
    sentence = (
        f"`{record['command']}` at commit `{record['commit']}`, {record['started_utc']} to "
        f"{record['finished_utc'][-5:]} UTC, on {record['cpu_cores']} cores of a {record['machine']} machine "
        f"(load average at the end {load}; {versions})."
    )
    earlier = record.get("populations_trained_by_earlier_calls")
    if earlier:
        sentence += (
            f" {earlier} of the populations were trained by earlier calls of this benchmark into the same run "
            "directories (the driver resumed them) and only scored by this one (their rows' `policies_trained_here` "
            "is 0 or absent)."
        )
    return sentence


def data_path(name: str) -> Path:
    return DATA_DIR / f"{name}.json"


def generated_path(name: str) -> Path:
    return PAGES_DIR / f"_generated_{name}.md"


def renderer(name: str) -> Callable[[List[Dict[str, Any]]], str]:
    """The function that renders recorded table ``name``; a clear error for a name without one."""
    if name not in RENDERERS:
        raise ValueError(
            f"--record {name!r}: no results table of that name renders in the manual; choose one of "
            f"{sorted(RENDERERS)}, or add NAME -> 'module:function' to RENDERERS in benchmarks/results_record.py."
        )
    module, function = RENDERERS[name].split(":")
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    return getattr(importlib.import_module(module), function)


def read_record(name: str) -> Tuple[List[Dict[str, Any]], Dict[str, Any]]:
    """The rows and the provenance of recorded table ``name``."""
    data = json.loads(data_path(name).read_text())
    return data["rows"], data["provenance"]


def generated_text(name: str) -> str:
    """The Markdown of ``_generated_NAME.md``: rendered from the data file, nothing else."""
    rows, record = read_record(name)
    script = record["command"].split()[1]
    return (
        f"<!-- Generated by {script} --record {name} (docs/results/data/{name}.json); do not edit. "
        "Regenerate: python benchmarks/results_record.py -->\n\n"
        f"{provenance_sentence(record)}\n\n{renderer(name)(rows).rstrip()}\n"
    )


def record_results(name: str, rows: List[Dict[str, Any]], record: Dict[str, Any]) -> Path:
    """Write the data file of ``name`` (rows and provenance) and its generated Markdown; returns the latter.
    The renderer is checked first, so a bad name loses no data file."""
    renderer(name)
    DATA_DIR.mkdir(parents=True, exist_ok=True)
    path = data_path(name)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"provenance": record, "rows": rows}, indent=1) + "\n")
    os.replace(tmp, path)
    out = generated_path(name)
    out.write_text(generated_text(name))
    return out


def add_record_argument(parser, example: str) -> None:
    """The benchmark's ``--record NAME`` option."""
    parser.add_argument(
        "--record",
        default=None,
        help="also keep the rows for the manual: docs/results/data/NAME.json and docs/results/_generated_NAME.md "
        f"(benchmarks/results_record.py; e.g. {example})",
    )


def refuse_unknown_record(parser, name: Optional[str]) -> None:
    """A ``--record`` name the manual does not render fails at once (argparse's error), not after the run."""
    if name:
        try:
            renderer(name)
        except ValueError as error:
            parser.error(str(error))


def finished_policies(run_dir: Path) -> int:
    """How many policies of a population's run directory are finished (0 where there is none yet). A resumable
    benchmark counts them before and after a population, so its row says whether this call trained it."""
    from rllib_sipo.population import manifest as M

    path = Path(run_dir) / M.MANIFEST_FILE
    if not path.is_file():
        return 0
    policies = json.loads(path.read_text()).get(M.POLICIES, [])
    return sum(record.get(M.STATUS) == M.STATUS_FINISHED for record in policies)


def record_run(
    name: str, rows: List[Dict[str, Any]], script: str, argv: Optional[Sequence[str]], started: float
) -> Path:
    """Record a benchmark run's ``rows`` under ``name``. Rows with ``policies_trained_here`` (the resumable
    population benchmarks) say how many populations an earlier call trained and this one only scored."""
    record = provenance(script, argv, started)
    if rows and "policies_trained_here" in rows[0]:
        record["populations_trained_by_earlier_calls"] = sum(1 for r in rows if not r["policies_trained_here"])
    return record_results(name, rows, record)


def main(argv: Optional[Sequence[str]] = None) -> None:
    """Regenerate every recorded table's Markdown from its data file."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help=f"tables to regenerate (default: every one of {sorted(RENDERERS)})")
    args = parser.parse_args(argv)
    for name in args.names or sorted(RENDERERS):
        if data_path(name).exists():
            generated_path(name).write_text(generated_text(name))
            print(f"wrote {generated_path(name).relative_to(REPO)}")


if __name__ == "__main__":
    main()
