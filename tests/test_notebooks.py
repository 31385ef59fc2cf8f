"""The notebooks: committed with the outputs of a run where the policies learn, and still run end to end.

The committed notebooks carry their outputs (GitHub shows the plots), made by
``OMP_NUM_THREADS=1 jupyter execute --inplace notebooks/quickstart.ipynb notebooks/diversity_measures.ipynb``
at the default budget (``quickstart.ipynb``: 40000 env steps per policy, as the tuned example). The
tests check those outputs (executed top to bottom in one run, no errors, the quickstart's policies
reached three different landmarks) and then execute a copy of each (nbclient, the ``python3``
kernel) in a temp dir: ``quickstart.ipynb`` reads its budget from ``SIPO_NOTEBOOK_STEPS``, which the
test sets to :data:`TINY_STEPS`, so the population barely trains but every cell runs: training, the
evaluation report, its plots. ``diversity_measures.ipynb`` needs no budget (a 5 x 5 grid world).
The notebooks import only ``rllib_sipo`` (plus the standard library and numpy).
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
COMMITTED_STEPS = 40000
"""The quickstart's default budget, at which its committed outputs were made."""
CELL_TIMEOUT_S = 300
ALLOWED_IMPORTS = {"rllib_sipo", "os", "math", "numpy"}
TABLE_2_ROWS = (
    "| D(pi_1, pi_2) | ours, N_G=5 | +inf | 0.6931 | 0.5625 | 0.5625 | 3.1623 | 2.8284 | 5.6569 |",
    "| D(pi_1, pi_3) | ours, N_G=5 | +inf | 0.6931 | 0.1250 | 0.1250 | 1.4142 | 4.8990 | 11.3137 |",
)
"""Table 2 as ``rllib_sipo.evaluation.gridworld_measures`` prints it (tests/envs/test_gridworld.py
checks the values against their exact forms)."""


def load(name):
    return nbformat.read(os.path.join(NOTEBOOKS, name), as_version=4)


def code_cells(notebook):
    return [c for c in notebook.cells if c.cell_type == "code"]


def execute(name, tmp_path, monkeypatch):
    notebook = load(name)
    for cell in code_cells(notebook):  # run from a clean copy, not on top of the committed outputs
        cell.outputs, cell.execution_count = [], None
    monkeypatch.setenv("SIPO_NOTEBOOK_STEPS", str(TINY_STEPS))
    monkeypatch.delenv("SIPO_NOTEBOOK_DIR", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.setenv("RAY_DEDUP_LOGS", "0")
    client = NotebookClient(
        notebook, timeout=CELL_TIMEOUT_S, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # raises CellExecutionError, with the cell and its traceback, if a cell fails
    assert not errors(notebook), errors(notebook)
    return notebook


def errors(notebook):
    return [o for c in code_cells(notebook) for o in c.outputs if o.output_type == "error"]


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
def test_notebooks_import_only_rllib_sipo(name):
    notebook = load(name)
    nbformat.validate(notebook)
    code = code_cells(notebook)
    assert code
    for cell in code:
        for node in ast.walk(ast.parse(cell.source)):
            modules = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else ([node.module] if isinstance(node, ast.ImportFrom) else [])
            )
            for module in modules:
                assert module.split(".")[0] in ALLOWED_IMPORTS, f"{name} imports {module}"
            assert not isinstance(node, ast.ClassDef), f"{name} defines a class: put algorithm code in rllib_sipo"


@pytest.mark.parametrize("name", NAMES)
def test_notebooks_are_committed_with_the_outputs_of_one_clean_run(name):
    code = code_cells(load(name))
    assert [c.execution_count for c in code] == list(range(1, len(code) + 1)), "execute top to bottom, once"
    assert code[-1].outputs, "the last cell shows its result"
    assert not errors(load(name))


def test_committed_quickstart_shows_a_population_that_learned():
    notebook = load("quickstart.ipynb")
    stdout = "".join(outputs(notebook, "stdout"))
    assert f"3 policies x {COMMITTED_STEPS} env steps" in stdout
    assert "distinct landmarks mainly reached: 3" in stdout, stdout
    html = "".join(outputs(notebook, "text/html"))
    assert "SIPO evaluation report" in html and html.count("data:image/png;base64,") == len(R.PLOT_FILES)
    assert len(outputs(notebook, "image/png")) == 1


def test_committed_diversity_measures_show_table_2():
    stdout = "".join(outputs(load("diversity_measures.ipynb"), "stdout"))
    for row in TABLE_2_ROWS:
        assert row in stdout


@pytest.mark.slow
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
    assert f"3 policies x {TINY_STEPS} env steps" in stdout  # the test's budget, not the committed one


def test_diversity_measures_reproduces_table_2(tmp_path, monkeypatch):
    notebook = execute("diversity_measures.ipynb", tmp_path, monkeypatch)
    stdout = "".join(outputs(notebook, "stdout"))
    for row in TABLE_2_ROWS:
        assert row in stdout
    assert "state-based measures rate pi_3 farther from pi_1 than pi_2 is: True" in stdout
    assert "action-based measures rate pi_2 at least as far from pi_1 as pi_3 is: True" in stdout
    assert "det(K) of ['pi_1', 'pi_1'] = 0.0000" in stdout
    assert len(outputs(notebook, "image/png")) == 2
