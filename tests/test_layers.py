"""The package's layers import only downward, engines do not import each other, no import cycles.

DESIGN.md, "Packages and layers": 1 bottom (errors, paths, FMI facts, transport), 2 engines
(fmus, cosim, monitor, agents; each usable alone), 3 tasks (any scenario + spec as an
environment) and integrations (the method's wrappers for other libraries), 4 the
car-following case study, 5 the application. The import graph is read from the source with
``ast`` (every ``import``, also those inside functions, except under ``if TYPE_CHECKING:``), so a
lazy upward import fails here as surely as a top-level one. ``python tests/test_layers.py``
prints the graph between components.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

import pomsrl

COMPONENTS: dict[str, int] = {
    "pomsrl": 1,  # the root package itself: version and PomsrlError
    "pomsrl.errors": 1,
    "pomsrl.paths": 1,
    "pomsrl.fmi": 1,
    "pomsrl.transport": 1,
    "pomsrl.fmus": 2,
    "pomsrl.cosim": 2,
    "pomsrl.monitor": 2,
    "pomsrl.agents": 2,
    "pomsrl.tasks": 3,
    "pomsrl.integrations": 3,
    "pomsrl.carfollowing": 4,
    "pomsrl.app": 5,
    "pomsrl.__main__": 5,
}
"""Each component of the package and its layer."""


def component(module: str) -> str:
    """The longest entry of COMPONENTS that ``module`` is or lies in."""
    parts = module.split(".")
    for end in range(len(parts), 0, -1):
        name = ".".join(parts[:end])
        if name in COMPONENTS:
            return name
    raise KeyError(module)


def package_modules() -> dict[str, Path]:
    """Every module of the installed pomsrl by dotted name (the subpackages live in other folders)."""
    import importlib

    modules: dict[str, Path] = {}
    for name in COMPONENTS:
        try:
            root = importlib.util.find_spec(name)
        except ModuleNotFoundError:
            continue
        if root is None or root.origin is None:
            continue
        origin = Path(root.origin)
        if origin.name != "__init__.py" or name == "pomsrl":
            modules[name] = origin
            continue
        for path in origin.parent.rglob("*.py"):
            relative = path.relative_to(origin.parent).with_suffix("")
            parts = [p for p in relative.parts if p != "__init__"]
            modules[".".join([name, *parts])] = path
    return modules


def _type_checking_lines(tree: ast.AST) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                lines.update(range(child.lineno, (child.end_lineno or child.lineno) + 1))
    return lines


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """pomsrl modules that ``module`` imports (resolved to modules where the name is one)."""
    tree = ast.parse(path.read_text(), str(path))
    skip = _type_checking_lines(tree)
    found: set[str] = set()
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in skip:
            continue
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name.startswith("pomsrl"))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pomsrl"):
            for alias in node.names:
                candidate = f"{node.module}.{alias.name}"
                found.add(candidate if candidate in modules else node.module)
    return {name for name in found if name != module}


def import_graph() -> dict[str, set[str]]:
    modules = package_modules()
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def test_every_module_belongs_to_a_component() -> None:
    modules = package_modules()
    assert len(modules) > 100
    for name in modules:
        component(name)


def test_imports_go_only_downward_and_engines_stay_apart() -> None:
    wrong = []
    for module, imported in import_graph().items():
        here = component(module)
        for target in imported:
            there = component(target)
            if there == here:
                continue
            upward = COMPONENTS[there] > COMPONENTS[here]
            between_engines = COMPONENTS[there] == COMPONENTS[here] == 2
            if upward or between_engines:
                wrong.append(f"{module} (layer {COMPONENTS[here]}) imports {target} (layer {COMPONENTS[there]})")
    assert not wrong, "\n".join(sorted(wrong))


def test_no_import_cycles() -> None:
    graph = import_graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(node: str) -> None:  # Tarjan's strongly connected components
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in graph.get(node, ()):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            members = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                members.append(member)
                if member == node:
                    break
            if len(members) > 1:
                cycles.append(sorted(members))

    sys.setrecursionlimit(10_000)
    for node in graph:
        if node not in index:
            visit(node)
    assert not cycles, cycles


@pytest.mark.parametrize("layer", [1, 2, 3, 4])
def test_each_layer_imports_without_the_layers_above(layer: int) -> None:
    """A fresh interpreter that refuses every module above ``layer`` imports all of the layer."""
    below = sorted(
        name for name in package_modules() if COMPONENTS[component(name)] <= layer and not name.endswith("__main__")
    )
    above = sorted(name for name, level in COMPONENTS.items() if level > layer)
    program = f"""
import importlib, importlib.abc, sys
FORBIDDEN = {above!r}
class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if any(name == f or name.startswith(f + ".") for f in FORBIDDEN):
            raise ImportError(f"layer {layer} imported {{name}}")
        return None
sys.meta_path.insert(0, Refuse())
for name in {below!r}:
    importlib.import_module(name)
print(len({below!r}))
"""
    result = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout) == len(below)


def test_generic_top_level_names_are_not_installed(tmp_path: Path) -> None:
    """``import agents`` / ``monitor`` / ``cosim`` find nothing of pomsrl outside the checkout."""
    program = "import importlib.util as u; print([n for n in ('agents', 'monitor', 'cosim', 'fmus') if u.find_spec(n)])"
    result = subprocess.run([sys.executable, "-I", "-c", program], capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
    assert Path(pomsrl.__file__).parent.name == "pomsrl"


def component_graph() -> dict[str, set[str]]:
    """The import graph between components (for the docs and the closing note)."""
    edges: dict[str, set[str]] = defaultdict(set)
    for module, imported in import_graph().items():
        for target in imported:
            if component(target) != component(module):
                edges[component(module)].add(component(target))
    return edges


if __name__ == "__main__":
    for source, targets in sorted(component_graph().items(), key=lambda item: (-COMPONENTS[item[0]], item[0])):
        print(f"[{COMPONENTS[source]}] {source} -> " + ", ".join(sorted(targets, key=lambda t: (-COMPONENTS[t], t))))
