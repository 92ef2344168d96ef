"""The package's structure: its import graph (function-level imports included) has no cycle, and no
module of ``ghho_jax/`` or ``eval/`` uses another module's underscore name."""
from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKG = ROOT / "ghho_jax"


def _module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _sources() -> dict[str, pathlib.Path]:
    files = sorted(PKG.rglob("*.py")) + sorted((ROOT / "eval").glob("*.py"))
    return {_module_name(p): p for p in files}


def _resolve(mod: str, level: int, name: str | None, package: str) -> str:
    if level == 0:
        return name or ""
    base = package.split(".")
    base = base[: len(base) - level + 1]
    return ".".join(base + ([name] if name else []))


def _imports(mod: str, path: pathlib.Path, modules: set[str]):
    """(imported module, underscore names taken from it) pairs, and module aliases."""
    tree = ast.parse(path.read_text(), str(path))
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    edges: set[str] = set()
    foreign: list[str] = []
    aliases: dict[str, str] = {}

    def known(m: str) -> str | None:
        while m and m not in modules:
            m = m.rpartition(".")[0]
        return m or None

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                k = known(a.name)
                if k:
                    edges.add(k)
                    if a.asname:
                        aliases[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            src = _resolve(mod, node.level, node.module, package)
            for a in node.names:
                full = f"{src}.{a.name}" if src else a.name
                if full in modules:                       # a submodule
                    edges.add(full)
                    aliases[a.asname or a.name] = full
                    continue
                k = known(src)
                if k:
                    edges.add(k)
                    if a.name.startswith("_") and not a.name.startswith("__") and k != mod:
                        foreign.append(f"{mod} imports {k}.{a.name}")
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and node.attr.startswith("_")
                and not node.attr.startswith("__")):
            foreign.append(f"{mod} uses {aliases[node.value.id]}.{node.attr}")
    edges.discard(mod)
    return edges, foreign


def _graph():
    src = _sources()
    modules = set(src)
    graph, foreign = {}, []
    for m, p in src.items():
        graph[m], f = _imports(m, p, modules)
        foreign += f
    return graph, foreign


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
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
    return out


def _without_package_inits(graph):
    """A package's ``__init__`` re-exporting its modules is not a cycle with them: drop the edges
    from a submodule up to its own package ``__init__``."""
    return {m: {w for w in e if not m.startswith(w + ".")} for m, e in graph.items()}


def test_the_import_graph_has_no_cycle():
    graph, _ = _graph()
    cycles = _cycles(_without_package_inits(graph))
    assert cycles == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_no_module_uses_another_modules_underscore_name():
    _, foreign = _graph()
    assert foreign == [], "\n".join(foreign)


def test_the_checker_sees_a_cycle_and_a_foreign_name(tmp_path):
    """The checks above can fail: a two-module cycle and a foreign underscore import are found."""
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
    p = tmp_path / "m.py"
    p.write_text("from ghho_jax.x import _hidden\nimport ghho_jax.y as y\ny._z()\n")
    _, foreign = _imports("ghho_jax.m", p, {"ghho_jax.x", "ghho_jax.y", "ghho_jax.m", "ghho_jax"})
    assert foreign == ["ghho_jax.m imports ghho_jax.x._hidden", "ghho_jax.m uses ghho_jax.y._z"]
