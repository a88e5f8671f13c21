"""The package's import graph: no cycle at any level, and the library never imports the lab.

Every import counts, wherever it is: at module level, inside a function, in a ``try`` or an ``if``, and
``importlib.import_module("sb3_uduc....")`` with a literal name, and the lazy table of ``sb3_uduc/__init__.py``
(``_LAZY``) too. Only ``if TYPE_CHECKING:`` blocks are left out (they never run). The late-bound
``"module:Class"`` strings of the learner registry (:data:`sb3_uduc.registry.LEARNERS`) are data, not imports.

The rules (docs/ARCHITECTURE.md, "Library and lab"):

1. No cycle between modules, and none between packages at any depth: with every module replaced by its
   package at depth d (``sb3_uduc.evaluation.cells`` -> ``sb3_uduc.evaluation`` for d = 2), the graph has no
   cycle either. A package's ``__init__`` importing its submodules is an edge like any other, so no module
   imports its own package's ``__init__`` (nor ``sb3_uduc`` itself): it imports the module that defines the
   name.
2. No library module imports a lab module (:data:`LAB`), directly or inside a function.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "sb3_uduc"
PACKAGE = "sb3_uduc"

#: The lab: the study tooling, which imports the library and is never imported by it. A module is lab when
#: its name is one of these or starts with one of these and a dot; every other module of the package is library.
LAB: tuple[str, ...] = (
    "sb3_uduc.__main__",
    "sb3_uduc.control",
    "sb3_uduc.evaluation",
    "sb3_uduc.experiments",
    "sb3_uduc.model_check",
    "sb3_uduc.train",
    "sb3_uduc.video",
    "sb3_uduc.zoo",
)


def is_lab(module: str, lab: Iterable[str] = LAB) -> bool:
    """:return: whether ``module`` belongs to the lab"""
    return any(module == prefix or module.startswith(prefix + ".") for prefix in lab)


def module_name(path: Path, root: Path = ROOT) -> str:
    """``sb3_uduc/evaluation/cells.py`` -> ``sb3_uduc.evaluation.cells`` (``__init__.py``: the package)."""
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    skipped: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for stmt in node.body:  # the else branch runs
                skipped.update(id(sub) for sub in ast.walk(stmt))
    return skipped


def imported_names(
    source: str, name: str, is_package: bool, modules: frozenset[str] = frozenset()
) -> set[str]:
    """Every dotted name a module's source imports, at any level.

    ``from a import b`` imports ``a.b`` when that is one of ``modules``, else ``a`` (the names ``a``
    defines); with no ``modules`` known, both.

    :param source: the module's source
    :param name: its dotted name (resolves relative imports)
    :param is_package: whether it is a package's ``__init__``
    :param modules: the package's modules
    :return: the imported dotted names (inside the package or not)
    """
    tree = ast.parse(source)
    skipped = _type_checking_nodes(tree)
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                if sub in modules:
                    out.add(sub)
                else:
                    out.add(module)
                    if not modules:
                        out.add(sub)
        elif (
            isinstance(node, ast.Call)
            and ast.unparse(node.func).split(".")[-1] == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            out.add(node.args[0].value)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)) and "_LAZY" in ast.unparse(
            node.targets[0] if isinstance(node, ast.Assign) else node.target
        ):  # the lazy attribute table of a package: name -> module
            value = node.value
            if isinstance(value, ast.Dict):
                out.update(v.value for v in value.values if isinstance(v, ast.Constant))
    return out


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """The package's modules and, for each, the package modules it imports (at any level).

    :param root: the package folder
    :return: module -> imported modules of the same package
    """
    files = {module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        names = imported_names(path.read_text(), name, path.name == "__init__.py", frozenset(files))
        graph[name] = {n for n in names if n in files and n != name}
    return graph


def collapse(graph: Mapping[str, set[str]], depth: int) -> dict[str, set[str]]:
    """The graph of the packages at ``depth`` (``sb3_uduc.a.b.c`` -> ``sb3_uduc.a`` for depth 2).

    :param graph: module graph
    :param depth: number of name parts kept
    :return: package graph (no self-edges)
    """
    out: dict[str, set[str]] = {}
    for node, deps in graph.items():
        head = ".".join(node.split(".")[:depth])
        out.setdefault(head, set()).update(
            d for d in (".".join(dep.split(".")[:depth]) for dep in deps) if d != head
        )
    for deps in list(out.values()):
        for dep in deps:
            out.setdefault(dep, set())
    return out


def find_cycle(graph: Mapping[str, set[str]]) -> list[str] | None:
    """One cycle of a directed graph (``[a, b, a]``), or ``None``.

    :param graph: node -> nodes it points to
    :return: the cycle's nodes, the first repeated at the end
    """
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return [*stack[stack.index(dep) :], dep]
            if dep not in state and (found := visit(dep)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def cycles_at_every_depth(graph: Mapping[str, set[str]]) -> dict[int, list[str]]:
    """:return: depth -> a cycle of the package graph at that depth (the deepest depth is the module graph)"""
    deepest = max(len(n.split(".")) for n in graph)
    found = {d: find_cycle(collapse(graph, d)) for d in range(2, deepest + 1)}
    return {d: c for d, c in found.items() if c}


def library_to_lab(graph: Mapping[str, set[str]], lab: Iterable[str] = LAB) -> list[tuple[str, str]]:
    """:return: every ``(library module, lab module)`` edge"""
    lab = tuple(lab)
    return sorted((a, b) for a, deps in graph.items() if not is_lab(a, lab) for b in deps if is_lab(b, lab))


# ------------------------------------------------------------------------------------------------ the rules


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph()


def test_the_graph_holds_function_level_imports(graph):
    assert "sb3_uduc.config" in graph and "sb3_uduc.learners.sac" in graph
    # imported inside functions only
    assert "sb3_uduc.devices" in graph["sb3_uduc.model_based.core"]
    assert "sb3_uduc.evaluation.saved_models" in graph["sb3_uduc.video.recording"]
    assert "sb3_uduc.metrics" in graph["sb3_uduc"]  # the lazy table


def test_no_import_cycle_at_any_level(graph):
    assert cycles_at_every_depth(graph) == {}, {
        d: " -> ".join(c) for d, c in cycles_at_every_depth(graph).items()
    }


def test_no_module_imports_the_top_level_package(graph):
    assert [a for a, deps in graph.items() if PACKAGE in deps] == []


def test_the_library_never_imports_the_lab(graph):
    assert library_to_lab(graph) == []
    assert all(any(is_lab(m, [prefix]) for m in graph) for prefix in LAB)  # every lab prefix names modules


# ----------------------------------------------------------------------------- the checker can fail


def _write(root: Path, files: Mapping[str, str]) -> Path:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "pkg"


def test_the_cycle_check_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_checker_finds_planted_violations(tmp_path):
    root = _write(
        tmp_path,
        {
            "pkg/__init__.py": "_LAZY = {'thing': 'pkg.core.thing'}\n",
            "pkg/core/__init__.py": "from pkg.core.thing import X\n",
            "pkg/core/thing.py": (
                "from typing import TYPE_CHECKING\n"
                "if TYPE_CHECKING:\n    from pkg.lab.tool import Y\n"  # skipped
                "X = 1\n"
                "def f():\n    from pkg.lab import tool\n"  # library -> lab, inside a function
            ),
            "pkg/core/other.py": "def g():\n    import importlib\n    importlib.import_module('pkg.core')\n",
            "pkg/lab/__init__.py": "",
            "pkg/lab/tool.py": "from ..core.thing import X\n",
        },
    )
    graph = import_graph(root)
    assert graph["pkg"] == {"pkg.core.thing"}
    assert graph["pkg.core.thing"] == {"pkg.lab.tool"}
    assert graph["pkg.core.other"] == {"pkg.core"}
    assert graph["pkg.lab.tool"] == {"pkg.core.thing"}
    assert library_to_lab(graph, ["pkg.lab"]) == [("pkg.core.thing", "pkg.lab.tool")]
    cycles = cycles_at_every_depth(graph)
    assert cycles[2] == ["pkg.core", "pkg.lab", "pkg.core"]  # the packages
    assert cycles[3] == ["pkg.core.thing", "pkg.lab.tool", "pkg.core.thing"]  # the modules
    # a submodule importing its package's __init__ is a cycle when the __init__ imports the submodule
    (root / "core" / "thing.py").write_text("import pkg.core\nX = 1\n")
    assert set(find_cycle(import_graph(root)) or ()) == {"pkg.core", "pkg.core.thing"}
