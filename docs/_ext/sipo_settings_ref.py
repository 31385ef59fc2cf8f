"""The configuration reference, generated from SIPO's settings schema: ``sipo-settings`` directive.

Every SIPO setting is rendered as a ``confval`` entry (link one with ``{confval}`delta```) with

- its **type** and **default**, read from the fields of the settings dataclass;
- its **description**, read from the ``Args:`` block of the docstring users see where they set it;
- what its validation rule says about it: the allowed names of a choice, whether it takes ``"auto"``,
  which setting it needs (a value the rule refuses unless another setting has a given value);
- what ``delta: auto`` fills in for it when the config leaves it out.

The build fails (an error, with or without ``-W``) when a setting has no description, or a description
names a setting the schema does not have: the reference cannot drift from the code.

Where the schema lives is said in one place, :data:`SOURCE`; when the schema moves, repoint those
import paths (or replace :func:`load_settings`, which returns plain :class:`Setting` records).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re
from typing import Any, Callable, Dict, List, Optional, Tuple

from docutils import nodes
from docutils.statemachine import StringList
from sipo_api_ref import without_issue_numbers
from sphinx.application import Sphinx
from sphinx.errors import ExtensionError
from sphinx.util.docutils import SphinxDirective

#: Where each part of the schema is read from ("module:attribute.attribute").
SOURCE = {
    # The dataclass whose fields are the settings (name, type annotation, default).
    "fields": "rllib_sipo.algorithm.settings:SIPOSettings",
    # One validation rule per setting (name -> callable).
    "rules": "rllib_sipo.algorithm.settings:SETTING_RULES",
    # The docstring whose Google-style ``Args:`` block describes every setting.
    "descriptions": "rllib_sipo.algorithm.sipo:SIPOConfig.training",
    # What ``delta: auto`` fills in for the settings a config leaves out (name -> value, or -> {measure: value}
    # where it depends on the diversity measure); a callable is called.
    "auto_defaults": "rllib_sipo.population.calibration:auto_default_values",
}


#: Marks "no value" in a :class:`Setting` (``dataclasses.MISSING`` cannot be a field default).
NOT_SET = type("NotSet", (), {"__repr__": lambda self: "NOT_SET"})()


@dataclasses.dataclass
class Setting:
    """One setting as the reference shows it."""

    name: str
    type: str
    default: Any
    description: str
    choices: Optional[Tuple[str, ...]] = None
    accepts_auto: bool = False
    only_with: Optional[Tuple[str, Any]] = None  # (setting, value) the rule needs for a non-default value
    auto_default: Any = NOT_SET  # what ``delta: auto`` fills in when left out


def _resolve(path: str) -> Any:
    module, _, attributes = path.partition(":")
    value: Any = importlib.import_module(module)
    for attribute in attributes.split("."):
        value = getattr(value, attribute)
    return value


def parse_args_block(docstring: str) -> Dict[str, str]:
    """``name -> description`` of a Google-style ``Args:`` block (continuation lines joined)."""
    lines = inspect.cleandoc(docstring).splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Args:")
    except StopIteration:
        raise ExtensionError(f"no 'Args:' block in the docstring of {SOURCE['descriptions']}") from None
    entries: Dict[str, List[str]] = {}
    indent = None
    current = None
    for line in lines[start + 1 :]:
        if not line.strip():
            continue
        width = len(line) - len(line.lstrip())
        if indent is None:
            indent = width
        if width < indent:  # the next section (Returns:, Raises:, ...)
            break
        match = re.match(r"(\*{0,2}\w+)\s*(?:\([^)]*\))?:\s*(.*)", line.strip())
        if width == indent and match:
            current = match.group(1)
            entries[current] = [match.group(2)]
        elif current is not None:
            entries[current].append(line.strip())
    return {name: " ".join(words).strip() for name, words in entries.items()}


def _type_name(annotation: Any) -> str:
    """A field's annotation as written (the settings module uses ``from __future__ import annotations``)."""
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", repr(annotation))
    return re.sub(r"\btyping\.", "", text)


def _rule_facts(name: str, rule: Callable) -> Dict[str, Any]:
    """What a rule built by the settings module's rule factories says: choices, ``auto``, a needed setting.

    Read from the closures the factories return (``_choice(allowed)``, ``_auto_or(rule)``,
    ``_only_with(rule, setting, needed)``), recursively, and from the constant of allowed names a
    hand-written rule reads (``DIVERSITY_MEASURES`` for ``diversity_measure``).
    """
    facts: Dict[str, Any] = {}
    seen = set()

    def visit(function: Callable) -> None:
        if not callable(function) or id(function) in seen:
            return
        seen.add(id(function))
        qualname = getattr(function, "__qualname__", "")
        try:
            variables = inspect.getclosurevars(function)
        except TypeError:
            return
        closure = variables.nonlocals
        # A hand-written rule that checks a choice names the allowed values' constant, e.g.
        # DIVERSITY_MEASURES for diversity_measure.
        for constant, value in variables.globals.items():
            if constant == f"{name.upper()}S" and isinstance(value, tuple) and all(isinstance(v, str) for v in value):
                facts.setdefault("choices", value)
        if qualname.startswith("_auto_or."):
            facts["accepts_auto"] = True
        if qualname.startswith("_only_with.") and "setting" in closure:
            facts["only_with"] = (closure["setting"], closure["needed"])
        if qualname.startswith("_choice.") and "allowed" in closure:
            facts["choices"] = tuple(closure["allowed"])
        for value in closure.values():
            if callable(value):
                visit(value)

    visit(rule)
    return facts


def load_settings() -> List[Setting]:
    """Every setting of the schema, in declaration order; raises when one has no description."""
    fields_cls = _resolve(SOURCE["fields"])
    rules = _resolve(SOURCE["rules"])
    descriptions = parse_args_block(_resolve(SOURCE["descriptions"]).__doc__ or "")
    auto_defaults = _resolve(SOURCE["auto_defaults"])
    auto_defaults = auto_defaults() if callable(auto_defaults) else auto_defaults
    names = [field.name for field in dataclasses.fields(fields_cls)]

    missing = [name for name in names if not descriptions.get(name)]
    if missing:
        raise ExtensionError(
            f"SIPO settings without a description in the 'Args:' block of {SOURCE['descriptions']}: {missing}. "
            "Describe each one there (what it does, its paper source)."
        )
    unknown = [name for name in descriptions if name not in names and not name.startswith("*")]
    if unknown:
        raise ExtensionError(
            f"the 'Args:' block of {SOURCE['descriptions']} describes {unknown}, which {SOURCE['fields']} does "
            "not declare: declare the setting (name, type, default) or drop its description."
        )
    no_rule = [name for name in names if name not in rules]
    if no_rule:
        raise ExtensionError(f"SIPO settings without a validation rule in {SOURCE['rules']}: {no_rule}")

    settings = []
    for field in dataclasses.fields(fields_cls):
        if field.default is not dataclasses.MISSING:
            default = field.default
        elif field.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = field.default_factory()  # type: ignore[misc]
        else:
            default = NOT_SET
        facts = _rule_facts(field.name, rules[field.name])
        settings.append(
            Setting(
                name=field.name,
                type=_type_name(field.type),
                default=default,
                description=descriptions[field.name],
                choices=facts.get("choices"),
                accepts_auto=facts.get("accepts_auto", False),
                only_with=facts.get("only_with"),
                auto_default=auto_defaults.get(field.name, NOT_SET),
            )
        )
    return settings


# --- rendering ----------------------------------------------------------------------------------------

_LITERAL = re.compile(r"(``[^`]+``)")
_RST_SPECIAL = re.compile(r"([\\*`|_\[\]<>])")


def _rst_text(text: str) -> str:
    """Plain docstring prose as reST: ``literals`` kept, every other markup character escaped."""
    parts = _LITERAL.split(text)
    return "".join(part if _LITERAL.fullmatch(part) else _RST_SPECIAL.sub(r"\\\1", part) for part in parts)


def _literal(value: Any) -> str:
    text = repr(value) if not isinstance(value, str) else f'"{value}"'
    text = text.replace("`", "'")
    return f"``{text}``"


#: How the reference names a diversity measure whose ``auto`` default differs.
MEASURE_NAMES = {"rbf": "SIPO-RBF", "wd": "SIPO-WD"}


def _auto_default_text(value: Any) -> str:
    """One value, or per measure (``{"rbf": "sum", "wd": "mean"}``) with every-step scoring; a tuple is
    the values ``auto`` chooses between after policy 1 (``("sum", "mean")``)."""
    if isinstance(value, tuple):
        return " or ".join(_literal(v) for v in value) + " (chosen from policy 1's archive)"
    if not isinstance(value, dict):
        return _literal(value)
    parts = [f"{MEASURE_NAMES.get(measure, measure)} {_literal(v)}" for measure, v in value.items()]
    return ", ".join(parts) + " (every-step scoring)"


def render(setting: Setting) -> List[str]:
    """The reST of one setting (a ``confval`` entry)."""
    default = "(required)" if setting.default is NOT_SET else _literal(setting.default)
    lines = [
        f".. confval:: {setting.name}",
        f"   :type: ``{setting.type}``",
        f"   :default: {default}",
        "",
        f"   {_rst_text(without_issue_numbers(setting.description))}",
        "",
    ]
    facts = []
    if setting.choices:
        facts.append("**Choices:** " + ", ".join(_literal(choice) for choice in setting.choices))
    if setting.accepts_auto:
        facts.append(
            '**Takes** ``"auto"``: chosen by the population driver after policy 1 (see '
            ":doc:`/guide/delta-alpha`); refused together with ``archives``."
        )
    if setting.auto_default is not NOT_SET:
        facts.append(
            f"**With** ``delta: auto``: {_auto_default_text(setting.auto_default)} when the config leaves it "
            "out (a value you write wins)."
        )
    if setting.only_with:
        other, value = setting.only_with
        facts.append(
            f"**Needs** :confval:`{other}` = {_literal(value)}: any other value than the default is refused "
            "otherwise (it would be ignored)."
        )
    for fact in facts:
        lines += [f"   {fact}", ""]
    return lines


def summary_table(settings: List[Setting]) -> List[str]:
    """A table of every setting (linked to its entry) with its type and default, above the entries."""
    lines = [".. list-table::", "   :header-rows: 1", "", "   * - setting", "     - type", "     - default"]
    for setting in settings:
        default = "(required)" if setting.default is NOT_SET else _literal(setting.default)
        lines += [f"   * - :confval:`{setting.name}`", f"     - ``{setting.type}``", f"     - {default}"]
    return [*lines, ""]


class SIPOSettingsDirective(SphinxDirective):
    """``sipo-settings``: every SIPO setting, in declaration order (use it in reST, or in a MyST page
    inside an ``eval-rst`` block: its content is reST)."""

    has_content = False

    def run(self) -> List[nodes.Node]:
        for path in SOURCE.values():
            module = path.partition(":")[0]
            filename = getattr(importlib.import_module(module), "__file__", None)
            if filename:
                self.env.note_dependency(filename)
        self.env.note_dependency(__file__)  # this generator too: an incremental build rereads the page
        settings = load_settings()
        text = summary_table(settings)
        for setting in settings:
            text += render(setting)
        container = nodes.container(classes=["sipo-settings"])
        self.state.nested_parse(StringList(text, source="sipo-settings"), self.content_offset, container)
        return container.children


def setup(app: Sphinx) -> Dict[str, Any]:
    app.add_directive("sipo-settings", SIPOSettingsDirective)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
