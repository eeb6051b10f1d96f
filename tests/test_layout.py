"""The package's layering: the planar core never imports pydrake or the robot layer, and no
module imports itself through others (import statements inside functions included)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "rearrange_drake"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PKG.rglob("*.py")}


def _runtime_nodes(tree: ast.AST):
    """Every node of ``tree`` except those under ``if TYPE_CHECKING:`` (annotations only)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, ast.If) and getattr(node.test, "id", getattr(node.test, "attr", "")) == "TYPE_CHECKING":
            todo.extend(node.orelse)  # the body never runs; an else branch would
            continue
        todo.extend(ast.iter_child_nodes(node))
        yield node


def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports at run time (anywhere in the file, inside
    functions too; ``if TYPE_CHECKING:`` blocks are annotations only)."""
    modules = _modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[:len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
            for t in targets:
                while t and t not in modules:
                    t = t.rsplit(".", 1)[0] if "." in t else ""
                if t and t != name:
                    graph[name].add(t)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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

    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            visit(v)
    return out


def _is_package_init_edge(a: str, b: str, modules: dict[str, Path]) -> bool:
    """A package's ``__init__`` importing its own submodules (and them importing siblings
    through it) is the ordinary re-export pattern, not a design circle."""
    return b.startswith(a + ".") and modules[a].name == "__init__.py"


def test_no_import_cycles():
    modules = _modules()
    graph = {a: {b for b in bs if not _is_package_init_edge(a, b, modules)} for a, bs in import_graph().items()}
    assert _cycles(graph) == []


def test_core_imports_neither_robot_nor_pydrake():
    modules = _modules()
    for name, path in modules.items():
        if not name.startswith("rearrange_drake.core"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mods = [node.module or ""] if not node.level else []
            else:
                continue
            for m in mods:
                assert not m.startswith(("pydrake", "drake")), f"{name} imports {m}"
    for name, deps in import_graph().items():
        if name.startswith("rearrange_drake.core"):
            bad = [d for d in deps if not d.startswith("rearrange_drake.core")]
            assert bad == [], f"{name} imports {bad}"


def test_core_loads_without_pydrake_in_a_fresh_interpreter():
    core = sorted(m for m in _modules() if m.startswith("rearrange_drake.core"))
    code = ("import importlib, sys\n"
            f"for m in {core!r}:\n"
            "    if m.endswith('box2d_engine'):\n"
            "        continue\n"
            "    importlib.import_module(m)\n"
            "print(sorted(k for k in sys.modules if k.split('.')[0] in ('pydrake', 'drake')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
