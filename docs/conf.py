"""Sphinx configuration of the rllib-sipo manual (``sphinx-build -W --keep-going -b html docs docs/_build/html``).

MyST Markdown pages, the furo theme, the committed notebooks rendered with their stored outputs (myst-nb,
never executed here), the API reference from the docstrings of the top-level names (autodoc, Google-style
``Args:`` blocks through napoleon) and the configuration reference from the settings schema
(``_ext/sipo_settings_ref.py``). docs/README.md says how to build it and why these tools.
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))
sys.path.insert(0, str(DOCS.parent))

import rllib_sipo  # noqa: E402  (after the path set-up: the docs build from a checkout)

project = "rllib-sipo"
author = "the rllib-sipo authors"
copyright = "the rllib-sipo authors"
release = version = rllib_sipo.__version__

extensions = [
    "myst_nb",  # MyST Markdown pages and .ipynb notebooks (includes myst_parser)
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sipo_settings_ref",
    "sipo_api_ref",
]

source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "README.md", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints", "**/_generated_*.md"]

# MyST: `{ref}` targets from headings, $...$ left alone (the pages write formulas as code).
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3

# Notebooks: render the committed outputs, never execute (tests/test_notebooks.py executes them).
nb_execution_mode = "off"

# API reference: what a user imports from ``rllib_sipo``.
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
napoleon_google_docstring = True
napoleon_numpy_docstring = False

# Unresolved references fail the build (-W), except to names of libraries whose inventories the build
# does not download (it runs offline, in CI too).
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(ray|torch|numpy|np|pandas|pd|pyarrow|gymnasium|pettingzoo|tune|ot)(\..*)?"),
    (r"py:.*", r"(Algorithm|AlgorithmConfig|PPO|PPOConfig|ResultGrid|Tensor|ndarray|DataFrame|ArrayLike)"),
    (r"py:.*", r"(Any|Optional|Union|Callable|Sequence|Mapping|Iterable|Dict|List|Tuple|Path|PathLike)"),
    (r"py:.*", r"(os\.PathLike|pathlib\.Path|typing\..*|collections\.abc\..*)"),
    (r"py:.*", r"(int|float|str|bool|dict|list|tuple|None|object|bytes|type)"),
    (r"py:mod", r"(?!rllib_sipo\b).*"),  # the standard library's and other packages' modules
]

html_theme = "furo"
html_title = f"rllib-sipo {release}"
html_static_path: list = []
html_theme_options = {"source_repository": "", "navigation_with_keys": True}
