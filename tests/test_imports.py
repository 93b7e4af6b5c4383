"""Dependencies point one way: the module graph read from the source, not from imports run.

Every ``import`` of the project's own modules counts, function-local ones included (a
lazy import hides a cycle from Python, not from a reader); imports under
``if TYPE_CHECKING:`` do not (they never run).  ``from pkg import name`` is an edge to
``pkg.name`` when that is a module, else to ``pkg``; a package's ``__init__`` is a node
of its own, and importing ``a.b`` is not counted as importing ``a`` (every submodule
would otherwise depend on its package's ``__init__``).  Names built at run time
(``importlib.import_module``, entry points, ``"module:attr"`` targets) are not seen.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: import name -> source folder (the package-dir map of pyproject.toml)
PACKAGES = {"polaris_cli": "polaris_cli", "polaris_plugins": "plugins",
            "polaris_robots": "robots"}


def project_modules() -> dict[str, Path]:
    """Dotted module name -> file, for every .py of the three packages."""
    out: dict[str, Path] = {}
    for pkg, folder in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join((pkg, *parts))] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement, at any depth, except the bodies of ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        stack.extend(ast.iter_child_nodes(node))


def _resolve(name: str, modules: dict[str, Path] | set[str]) -> str | None:
    """The longest project module that ``name`` names or lies in; None if not ours."""
    parts = name.split(".")
    while parts:
        if ".".join(parts) in modules:
            return ".".join(parts)
        parts.pop()
    return None


def module_imports(mod: str, source: str, is_package: bool,
                   modules: dict[str, Path] | set[str]) -> set[str]:
    """The project modules that module ``mod`` (its ``source``) imports, itself left out."""
    found: set[str | None] = set()
    for node in _imports(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {_resolve(a.name, modules) for a in node.names}
            continue
        base = node.module or ""
        if node.level:  # relative: from the package of ``mod`` (``mod`` itself if one)
            parts = mod.split(".")
            anchor = parts[: len(parts) - node.level + is_package]
            base = ".".join([*anchor, *([base] if base else [])])
        for a in node.names:
            sub = f"{base}.{a.name}"
            found.add(sub if sub in modules else _resolve(base, modules))
    return {t for t in found if t is not None and t != mod}


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports."""
    modules = project_modules()
    return {mod: module_imports(mod, path.read_text(), path.name == "__init__.py", modules)
            for mod, path in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def one_cycle(graph: dict[str, set[str]], comp: list[str]) -> list[str]:
    """A shortest path from the component's first module back to itself, for the message."""
    start, members = comp[0], set(comp)
    prev: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & members):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    return [*reversed(path), start]
                if w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    return comp


def describe(graph: dict[str, set[str]]) -> str:
    return "\n".join(f"{' <-> '.join(c)}\n    e.g. {' -> '.join(one_cycle(graph, c))}"
                     for c in cycles(graph))


def test_the_walker_sees_what_a_grep_at_the_top_would_miss() -> None:
    """Guards the tests below: local, submodule and relative imports count, and
    TYPE_CHECKING-only ones do not."""
    modules = {"pkg", "pkg.a", "pkg.b", "pkg.c", "pkg.d", "pkg.e", "pkg.sub", "pkg.sub.f"}
    source = """
from typing import TYPE_CHECKING
import numpy
import pkg.a
from pkg import b, not_a_module
if TYPE_CHECKING:
    from pkg import c
else:
    from pkg.sub import f
def later():
    from pkg.d import thing
class K:
    def m(self):
        import pkg.e.attr_path
"""
    assert module_imports("pkg.sub.x", source, False, modules) == {
        "pkg.a", "pkg.b", "pkg", "pkg.sub.f", "pkg.d", "pkg.e"}
    rel = "from . import f\nfrom .. import a\nfrom ..b import name\n"
    assert module_imports("pkg.sub", rel, True, modules) == {"pkg.sub.f", "pkg.a", "pkg.b"}
    assert module_imports("pkg.sub.f", rel, False, modules) == {"pkg.a", "pkg.b"}
    g = import_graph()  # every file of the three packages is a node
    assert {"polaris_cli", "polaris_cli.cli", "polaris_plugins.cmp", "polaris_robots"} <= set(g)
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_core_never_imports_the_builtin_plugins() -> None:
    """polaris_cli must work with any set of plugins: a plugin adds a command through the
    ``polaris_register_commands`` hook, and code both need lives in the core."""
    g = import_graph()
    bad = sorted(f"{m} -> {t}" for m, ts in g.items() if m.split(".")[0] == "polaris_cli"
                 for t in ts if t.split(".")[0] != "polaris_cli")
    assert not bad, "the core imports plugins or robots:\n" + "\n".join(bad)


def test_no_import_cycle() -> None:
    g = import_graph()
    assert not cycles(g), "import cycles (move the shared code where it belongs):\n" + \
        describe(g)


if __name__ == "__main__":  # python tests/test_imports.py: list the cycles
    print(describe(import_graph()) or "no cycle")
