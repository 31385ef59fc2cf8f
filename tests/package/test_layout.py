"""The package's layering: imports flow one way, there is no cycle, and the math needs no Ray.

Layers, bottom to top: baselines <- diversity <- archives <- algorithm <- population <- evaluation <- cli <- command
(the console script's entry module).
``envs`` stands beside them (any layer may import it; it imports no layer). Every import counts,
also those inside functions: a function-level import is still a dependency.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[2] / "rllib_sipo"
LAYERS = ["baselines", "diversity", "archives", "algorithm", "population", "evaluation", "cli", "command", "__main__"]
ASIDE = {"envs"}
#: Glue any layer may call: naming the algorithm for Ray Tune, the one home of Ray's private API, and the
#: old names of renamed settings (read at every entry, the baselines' methods included).
GLUE = {"registration", "ray_compat", "setting_names"}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_modules():
    return {module_name(p): p for p in PACKAGE_DIR.rglob("*.py")}


def imported_modules(path: Path, modules) -> set:
    """Every ``rllib_sipo`` module ``path`` imports (module level or inside functions)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # `from pkg import sub` imports the submodule when `pkg.sub` is one.
            names = [
                f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module for a in node.names
            ]
        else:
            continue
        found.update(n for n in names if n.startswith("rllib_sipo"))
    return found


def layer_of(module: str):
    parts = module.split(".")
    if len(parts) == 1:
        return None  # the package __init__: the lazy public names, allowed to name every layer
    return parts[1]


def import_graph():
    modules = package_modules()
    return {name: imported_modules(path, modules) for name, path in modules.items()}


def test_imports_flow_down_the_layers():
    wrong = []
    for module, imports in import_graph().items():
        source = layer_of(module)
        if source is None or source in GLUE:
            continue
        for target in imports:
            target_layer = layer_of(target)
            if target_layer is None:
                wrong.append(f"{module} imports the package root")
            elif target_layer in GLUE:
                continue
            elif source in ASIDE and target_layer not in ASIDE:
                wrong.append(f"{module} ({source}) imports {target} ({target_layer}): envs import no layer")
            elif (
                source not in ASIDE and target_layer not in ASIDE and LAYERS.index(target_layer) > LAYERS.index(source)
            ):
                wrong.append(f"{module} ({source}) imports {target} ({target_layer}), a layer above it")
    assert not wrong, "\n".join(wrong)


def find_cycle(graph):
    """One import cycle of ``graph`` as a list of modules, or None (iterative DFS)."""
    state, parent = {}, {}
    for start in graph:
        if state.get(start):
            continue
        stack = [(start, iter(graph[start]))]
        state[start] = 1
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                state[node] = 2
                stack.pop()
                continue
            if child not in graph:
                continue
            if state.get(child) == 1:
                cycle = [child]
                for frame, _ in reversed(stack):
                    cycle.append(frame)
                    if frame == child:
                        break
                return cycle[::-1]
            if not state.get(child):
                state[child] = 1
                parent[child] = node
                stack.append((child, iter(graph[child])))
    return None


def test_find_cycle_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) is not None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycle():
    graph = import_graph()
    # A subpackage's modules importing their own package __init__ (Python runs it first anyway) is
    # not a cycle of ours; only edges between modules count.
    edges = {m: {t for t in targets if not m.startswith(t + ".")} for m, targets in graph.items()}
    assert find_cycle(edges) is None, f"import cycle: {' -> '.join(find_cycle(edges))}"


@pytest.mark.parametrize(
    "module",
    [
        "rllib_sipo",
        "rllib_sipo.diversity",
        "rllib_sipo.diversity.lagrange",
        "rllib_sipo.diversity.rbf",
        "rllib_sipo.diversity.wasserstein",
        "rllib_sipo.diversity.features",
        "rllib_sipo.archives.format",
        "rllib_sipo.algorithm.settings",
        "rllib_sipo.evaluation.metrics",
        "rllib_sipo.envs",
        "rllib_sipo.baselines",
    ],
)
def test_module_loads_no_ray(module):
    """``python -X importtime -c "import <module>"`` lists no ``ray`` module."""
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", f"import {module}"], capture_output=True, text=True, check=True
    )
    ray_modules = [line for line in out.stderr.splitlines() if line.rsplit("|", 1)[-1].strip().split(".")[0] == "ray"]
    assert not ray_modules, f"{module} imports Ray: {ray_modules[:3]}"


def test_importing_the_package_and_its_math_changes_neither_the_import_system_nor_rays_hooks():
    """No global import hook and no hook in Ray's private post-``ray.init`` list (registration is explicit)."""
    code = textwrap.dedent("""
        import sys
        import ray.rllib
        import ray._private.worker as worker
        from ray.tune import registry
        before = (list(sys.meta_path), list(worker._post_init_hooks))
        import rllib_sipo
        import rllib_sipo.diversity
        from rllib_sipo.diversity import calibration, episode_diversity, rbf, wasserstein
        from rllib_sipo import SIPOConfig
        after = (list(sys.meta_path), list(worker._post_init_hooks))
        print(before == after)
    """)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.split() == ["True"]
