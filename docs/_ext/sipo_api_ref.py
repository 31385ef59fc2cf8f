"""The API reference's guarantees: every public name documented, and every module of the package listed.

- At ``builder-inited`` the build fails when a name of ``rllib_sipo.__all__`` has no docstring, or is not
  documented with an ``auto...`` directive on the API page (:data:`API_PAGE`).
- The ``sipo-modules`` directive lists every module of the package with its docstring (``automodule``
  without members), so the docstrings' references to modules resolve and a reader sees the layout.
- ``autodoc-process-docstring`` (:func:`process_docstring`): absolute values written ``|x|`` stay text,
  and module docstrings' references to their (undocumented) members become code literals.
"""

from __future__ import annotations

import importlib
import pkgutil
import re
from pathlib import Path
from typing import Any, Dict, List

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.errors import ExtensionError
from sphinx.util.docutils import SphinxDirective

PACKAGE = "rllib_sipo"
#: The page (relative to the docs folder) that must document every public name.
API_PAGE = "reference/api.md"
#: Public names that are data, not documented objects.
NOT_DOCUMENTED = {"__version__"}


def check_public_names(app: Sphinx) -> None:
    package = importlib.import_module(PACKAGE)
    page = (Path(app.srcdir) / API_PAGE).read_text()
    documented = set(re.findall(rf"\.\. auto\w+:: {PACKAGE}\.(\w+)", page))
    problems = []
    for name in sorted(set(package.__all__) - NOT_DOCUMENTED):
        value = getattr(package, name)
        if not (getattr(value, "__doc__", None) or "").strip():
            problems.append(f"{PACKAGE}.{name} has no docstring")
        if name not in documented:
            problems.append(f"{PACKAGE}.{name} is public but not documented in docs/{API_PAGE}")
    if problems:
        raise ExtensionError("API reference: " + "; ".join(problems))


def package_modules() -> List[str]:
    """Every module of the package, sorted (``__main__`` left out: importing it runs the command)."""
    package = importlib.import_module(PACKAGE)
    names = [PACKAGE]
    for info in pkgutil.walk_packages(package.__path__, prefix=f"{PACKAGE}."):
        if not info.name.endswith("__main__"):
            names.append(info.name)
    return sorted(names)


class SIPOModulesDirective(SphinxDirective):
    """``sipo-modules``: an ``automodule`` (docstring only) per module of the package."""

    has_content = False

    def run(self) -> List[nodes.Node]:
        text: List[str] = []
        for name in package_modules():
            text += [f".. automodule:: {name}", "   :no-members:", ""]
        container = nodes.container()
        self.state.nested_parse(StringList(text, source="sipo-modules"), self.content_offset, container)
        return container.children


_LITERAL = re.compile(r"(``[^`]+``)")


_MEMBER_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|attr|data|exc|obj|const):`~?([^`]+)`")


_ISSUE = re.compile(r"\bissues? \d+(?:, items? \d+)?(?:[:;,]\s*|\s*(?=\)))")


def without_issue_numbers(text: str) -> str:
    """``text`` without the project's issue numbers, which docstrings cite for their history: the manual
    is for users. ``(issue 15)`` goes, ``(issue 26: with 1, ...)`` keeps ``(with 1, ...)``."""
    if not _ISSUE.search(text):
        return text
    text = _ISSUE.sub("", text)
    text = re.sub(r"\(\s*\)", "", text).replace(",)", ")").replace(" )", ")").replace("( ", "(")
    return re.sub(r"(?<=\S)  +(?=\S)", " ", text)


_TABLE_ROW = re.compile(r"^\s*\|.*\|\s*$")


def process_docstring(app, what, name, obj, options, lines: List[str]) -> None:
    """Docstrings are written for ``help()`` as much as for the manual: issue numbers are left out
    (:func:`without_issue_numbers`), absolute values ``|x|`` stay text,
    Markdown tables are shown as they are written (a text block), and in a module's docstring (the
    modules page documents no members) references to the module's members become code literals.
    References to modules and to documented objects stay links, checked by the nitpicky build."""
    out: List[str] = []
    index = 0
    while index < len(lines):
        if _TABLE_ROW.match(lines[index]):
            end = index
            while end < len(lines) and _TABLE_ROW.match(lines[end]):
                end += 1
            indent = len(lines[index]) - len(lines[index].lstrip())
            out += ["", " " * indent + ".. code-block:: text", ""]
            out += ["   " + line for line in lines[index:end]] + [""]
            index = end
            continue
        parts = _LITERAL.split(without_issue_numbers(lines[index]))
        line = "".join(p if _LITERAL.fullmatch(p) else re.sub(r"(?<!\\)\|", r"\\|", p) for p in parts)
        if what == "module":
            line = _MEMBER_ROLE.sub(r"``\1``", line)
        out.append(line)
        index += 1
    lines[:] = out


def _exists(target: str) -> bool:
    """Whether ``target`` names an object of the package: ``rllib_sipo.x.y.name`` or a bare name defined
    in one of its modules."""
    if target.startswith(PACKAGE + "."):
        parts = target.split(".")
        for split in range(len(parts), 0, -1):
            try:
                found: Any = importlib.import_module(".".join(parts[:split]))
            except ImportError:
                continue
            for attribute in parts[split:]:
                found = getattr(found, attribute, _NOTHING)
            return found is not _NOTHING
        return False
    first = target.split(".")[0]
    return any(hasattr(importlib.import_module(module), first) for module in package_modules())


_NOTHING = object()


def resolve_reference(app, env, node, contnode):
    """Python references that Sphinx could not resolve literally.

    1. A documented object named by another path links to it: a public name by its defining module's
       path (``rllib_sipo.population.sweep.train_sweep`` -> ``rllib_sipo.train_sweep``), or a name by a
       dotted tail that only one documented object has (``SIPOSettings`` -> its entry on the API page).
    2. A reference to an object that exists in the package but is not documented (an internal helper)
       is shown as code, without a link.
    3. Anything else (a stale or misspelt name) stays unresolved and fails the nitpicky build.
    """
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip("~.")
    domain = env.get_domain("py")
    package = importlib.import_module(PACKAGE)
    public = getattr(package, "_PUBLIC", {})
    parts = target.split(".")
    candidates = []
    for split in range(len(parts) - 1, 0, -1):  # rllib_sipo.<module>.<Public>[.member] -> rllib_sipo.<Public>[...]
        if public.get(parts[split]) == ".".join(parts[:split]):
            candidates.append(".".join([PACKAGE, *parts[split:]]))
    for size in range(len(parts), 0, -1):
        tail = ".".join(parts[-size:])
        matches = [name for name in domain.objects if name == tail or name.endswith("." + tail)]
        if len(matches) == 1:
            candidates.append(matches[0])
            break
    for candidate in candidates:
        if candidate in domain.objects:
            objtype = domain.objects[candidate].objtype
            role = {"function": "func", "method": "meth", "attribute": "attr", "module": "mod"}.get(objtype, objtype)
            found = domain.resolve_xref(env, node["refdoc"], app.builder, role, candidate, node, contnode)
            if found is not None:
                return found
    if _exists(target):
        return contnode
    return None


def short_signature(app, what, name, obj, options, signature, return_annotation):
    """``SIPOConfig.training`` takes every setting as a keyword defaulting to RLlib's ``NotProvided``
    sentinel; its 40-odd keywords are the configuration reference's entries, so the signature says so."""
    if signature and "NotProvided" in signature:
        return "(*, **settings)", return_annotation
    return None


def setup(app: Sphinx) -> Dict[str, Any]:
    app.connect("builder-inited", check_public_names)
    app.connect("autodoc-process-docstring", process_docstring)
    app.connect("missing-reference", resolve_reference)
    app.connect("autodoc-process-signature", short_signature)
    app.add_directive("sipo-modules", SIPOModulesDirective)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
