"""The manual builds with warnings as errors, and its generated references cannot drift from the code.

- :func:`test_the_manual_builds_with_warnings_as_errors` runs docs/README.md's build command
  (``sphinx-build -E -W --keep-going -b html``): an unresolved reference, a broken internal link, a page in
  no table of contents, a public name without a docstring or a setting without a description fails it.
- The configuration reference's extension (``docs/_ext/sipo_settings_ref.py``) is tested on its own: it
  lists every setting of the schema with its default and stops on a setting without a description.
- The built pages hold no issue numbers (the manual is for users, not the project's history).

Skipped, with the reason, only where Sphinx and the docs extensions are not installed (the ``test``
extra installs them, so CI builds the manual).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
REQUIRED = ("sphinx", "myst_parser", "myst_nb", "furo")
MISSING = [name for name in REQUIRED if importlib.util.find_spec(name) is None]
pytestmark = pytest.mark.skipif(
    bool(MISSING), reason=f"the docs extra is not installed ({', '.join(MISSING)}): pip install -e '.[docs]'"
)


def _extension(name: str):
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(DOCS / "_ext"))


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("docs_html")
    command = [sys.executable, "-m", "sphinx", "-E", "-W", "--keep-going", "-b", "html", str(DOCS), str(out)]
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, f"sphinx-build -W failed:\n{result.stdout[-3000:]}\n{result.stderr[-6000:]}"
    return out


def test_the_manual_builds_with_warnings_as_errors(built):
    for page in ("index", "getting-started", "reference/configuration", "reference/api", "results/index"):
        assert (built / f"{page}.html").is_file(), page
    assert (built / "notebooks" / "quickstart.html").is_file()  # the committed notebooks are rendered


def test_the_configuration_reference_lists_every_setting(built):
    from rllib_sipo.algorithm.settings import SIPO_SETTING_NAMES, SIPOSettings

    html = (built / "reference" / "configuration.html").read_text()
    for name in SIPO_SETTING_NAMES:
        assert f'id="confval-{name}"' in html, name
    # One default, as declared: the page says what the code does.
    assert SIPOSettings().state_stack == 4 and re.search(r"confval-state_stack.*?4", html, re.S)


def test_the_api_reference_documents_every_public_name(built):
    import rllib_sipo

    html = (built / "reference" / "api.html").read_text()
    for name in set(rllib_sipo.__all__) - {"__version__"}:
        assert f'id="rllib_sipo.{name}"' in html, name


def test_the_built_manual_names_no_issue_numbers(built):
    hits = []
    for page in sorted(built.rglob("*.html")):
        text = re.sub(r"<[^>]+>", " ", page.read_text())
        hits += [f"{page.relative_to(built)}: {m}" for m in re.findall(r"\bissues? \d+\b", text)]
    assert not hits, "issue numbers in the manual:\n" + "\n".join(hits[:20])


def test_settings_extension_reads_names_types_defaults_and_rules():
    ext = _extension("sipo_settings_ref")
    settings = {s.name: s for s in ext.load_settings()}
    from rllib_sipo.algorithm.settings import SIPO_SETTING_NAMES

    assert list(settings) == list(SIPO_SETTING_NAMES)
    assert settings["state_stack"].default == 4 and settings["state_stack"].type == "int"
    assert settings["archives"].default == []
    assert settings["delta"].accepts_auto and settings["alpha"].accepts_auto
    assert settings["filter_intrinsic"].only_with == ("constraint_mode", "filter")
    assert set(settings["rbf_reward_form"].choices) == {"paper", "log"}  # a _choice rule
    from rllib_sipo.algorithm.settings import DIVERSITY_MEASURES

    assert settings["diversity_measure"].choices == DIVERSITY_MEASURES  # a hand-written rule's constant
    assert all(s.description for s in settings.values())


def test_settings_extension_stops_on_a_setting_without_description(monkeypatch):
    from sphinx.errors import ExtensionError

    ext = _extension("sipo_settings_ref")

    @dataclasses.dataclass
    class Schema:
        documented: int = 1
        undocumented: str = "x"

    def training():
        """Sets things.

        Args:
            documented: A documented setting.
        """

    module = type(sys)("fake_schema")
    module.Schema, module.training = Schema, training
    module.RULES = {"documented": lambda *a: None, "undocumented": lambda *a: None}
    module.AUTO = {}
    monkeypatch.setitem(sys.modules, "fake_schema", module)
    monkeypatch.setattr(
        ext,
        "SOURCE",
        {
            "fields": "fake_schema:Schema",
            "rules": "fake_schema:RULES",
            "descriptions": "fake_schema:training",
            "auto_defaults": "fake_schema:AUTO",
        },
    )
    with pytest.raises(ExtensionError, match="without a description.*undocumented"):
        ext.load_settings()

    def training_with_a_stale_name():
        """Sets things.

        Args:
            documented: A documented setting.
            undocumented: Documented now.
            removed: A setting the schema no longer declares.
        """

    module.training = training_with_a_stale_name
    with pytest.raises(ExtensionError, match="removed"):
        ext.load_settings()
    module.training = training
    training.__doc__ = training_with_a_stale_name.__doc__.replace("removed", "*args")  # not a setting: ignored
    assert [s.name for s in ext.load_settings()] == ["documented", "undocumented"]
