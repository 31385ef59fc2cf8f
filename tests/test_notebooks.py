"""The notebooks run end to end (nbclient, the ``python3`` kernel) on a tiny budget, in a temp dir.

``quickstart.ipynb`` reads its budget from ``SIPO_NOTEBOOK_STEPS`` (env steps per policy); the test
sets :data:`TINY_STEPS`, so the population barely trains but every cell runs: training, the
evaluation report, its plots. ``diversity_measures.ipynb`` needs no budget (a 5 x 5 grid world).
The notebooks are committed without outputs and import only ``rllib_sipo`` (plus the standard
library and numpy, to build the measures' input arrays).
"""

import ast
import json
import os

import nbformat
import pytest
from nbclient import NotebookClient

from rllib_sipo.evaluation import report as R

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOKS = os.path.join(REPO, "notebooks")
NAMES = ("quickstart.ipynb", "diversity_measures.ipynb")
TINY_STEPS = 400
CELL_TIMEOUT_S = 300
ALLOWED_IMPORTS = {"rllib_sipo", "os", "math", "numpy"}


def load(name):
    return nbformat.read(os.path.join(NOTEBOOKS, name), as_version=4)


def execute(name, tmp_path, monkeypatch):
    notebook = load(name)
    monkeypatch.setenv("SIPO_NOTEBOOK_STEPS", str(TINY_STEPS))
    monkeypatch.delenv("SIPO_NOTEBOOK_DIR", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.setenv("RAY_DEDUP_LOGS", "0")
    client = NotebookClient(
        notebook, timeout=CELL_TIMEOUT_S, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # raises CellExecutionError, with the cell and its traceback, if a cell fails
    errors = [o for c in notebook.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors, errors
    return notebook


def outputs(notebook, kind):
    """Every stdout text, or every rich output's data of mime type ``kind``."""
    found = []
    for cell in notebook.cells:
        for output in cell.get("outputs", []):
            if kind == "stdout" and output.output_type == "stream" and output.name == "stdout":
                found.append(output.text)
            elif "data" in output and kind in output.data:
                found.append(output.data[kind])
    return found


@pytest.mark.parametrize("name", NAMES)
def test_notebooks_are_committed_without_outputs_and_import_only_rllib_sipo(name):
    notebook = load(name)
    nbformat.validate(notebook)
    code = [c for c in notebook.cells if c.cell_type == "code"]
    assert code
    for cell in code:
        assert cell.outputs == [] and cell.execution_count is None, "strip the outputs before committing"
        for node in ast.walk(ast.parse(cell.source)):
            modules = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else ([node.module] if isinstance(node, ast.ImportFrom) else [])
            )
            for module in modules:
                assert module.split(".")[0] in ALLOWED_IMPORTS, f"{name} imports {module}"
            assert not isinstance(node, ast.ClassDef), f"{name} defines a class: put algorithm code in rllib_sipo"


def test_quickstart_trains_evaluates_and_shows_the_plots(tmp_path, monkeypatch):
    notebook = execute("quickstart.ipynb", tmp_path, monkeypatch)
    run_dir = tmp_path / f"sipo_quickstart_{TINY_STEPS}"
    with open(run_dir / R.REPORT_DIR / R.REPORT_JSON) as handle:
        report = json.load(handle)
    assert [p[R.POLICY] for p in report[R.POLICIES]] == [1, 2, 3]
    assert all(p[R.EPISODES] == 10 and sum(p[R.LANDMARK_COUNTS].values()) == 10 for p in report[R.POLICIES])
    for name in R.PLOT_FILES:
        assert os.path.getsize(run_dir / R.REPORT_DIR / name) > 15_000, name
    assert os.path.getsize(run_dir / "report_explore" / R.TRAJECTORIES_PNG) > 15_000
    # The notebook showed the report (summary + embedded plots) and the explored trajectories.
    html = "".join(outputs(notebook, "text/html"))
    assert "SIPO evaluation report" in html and html.count("data:image/png;base64,") == len(R.PLOT_FILES)
    assert len(outputs(notebook, "image/png")) == 1
    stdout = "".join(outputs(notebook, "stdout"))
    assert "SIPO population:" in stdout and "det(K):" in stdout


def test_diversity_measures_reproduces_table_2(tmp_path, monkeypatch):
    notebook = execute("diversity_measures.ipynb", tmp_path, monkeypatch)
    stdout = "".join(outputs(notebook, "stdout"))
    # The same numbers as benchmarks/gridworld_measures.py (tests/envs/test_gridworld.py checks them by hand).
    assert "| D(pi_1, pi_2) | +inf | 0.6931 | 0.6875 | 0.6875 | 3.7417 | 2.8284 | 5.6569 |" in stdout
    assert "| D(pi_1, pi_3) | +inf | 0.6931 | 0.1250 | 0.1250 | 1.4142 | 5.6569 | 14.1421 |" in stdout
    assert "state-based measures rate pi_3 farther from pi_1 than pi_2 is: True" in stdout
    assert "action-based measures rate pi_2 at least as far from pi_1 as pi_3 is: True" in stdout
    assert "det(K) of ['pi_1', 'pi_1'] = 0.0000" in stdout
    assert len(outputs(notebook, "image/png")) == 2
