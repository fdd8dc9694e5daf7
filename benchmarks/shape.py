"""The shape of the code: the longest functions, the longest parameter lists, import cycles.

Run:  python benchmarks/shape.py [--top 10]

Reads every ``.py`` file of ``src/twinbench`` and ``baselines`` (as text: nothing is imported) and
prints the functions over 100 lines and with over 12 parameters (the engine-room issue's limits),
the ten longest of each, and every cycle of the module import graph (an import anywhere in a
module, at the top or inside a function, is an edge; ``TYPE_CHECKING`` imports are not, since they
never run).
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 100
MAX_PARAMS = 12


def modules() -> dict[str, Path]:
    out = {}
    for base, pkg in ((ROOT / "src" / "twinbench", "twinbench"), (ROOT / "baselines", "twinbench.baselines")):
        for f in sorted(base.rglob("*.py")):
            parts = [pkg, *f.relative_to(base).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def imports(tree: ast.Module, name: str, known: set[str]) -> set[str]:
    """The twinbench modules ``name`` imports (``from twinbench.x import y`` counts x.y when it is a module)."""
    out: set[str] = set()
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and _type_checking(node):
            skip |= {id(n) for b in node.body for n in ast.walk(b)}
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name in known}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module in known:
                out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in known}
    out.discard(name)
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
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
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=10)
    args = parser.parse_args()
    mods = modules()
    known = set(mods)
    graph: dict[str, set[str]] = {}
    funcs: list[tuple[int, int, str]] = []
    for name, f in mods.items():
        tree = ast.parse(f.read_text(encoding="utf-8"))
        graph[name] = imports(tree, name, known)
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                a = node.args
                n_params = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + bool(a.vararg) + bool(a.kwarg)
                if a.args and a.args[0].arg in ("self", "cls"):
                    n_params -= 1
                length = (node.end_lineno or node.lineno) - node.lineno + 1
                where = f"{f.relative_to(ROOT)}:{node.lineno} {node.name}"
                funcs.append((length, n_params, where))
    long_ = sorted(funcs, reverse=True)
    wide = sorted(funcs, key=lambda t: (t[1], t[0]), reverse=True)
    print(f"{len(mods)} modules, {len(funcs)} functions")
    print(f"functions over {MAX_LINES} lines: {sum(t[0] > MAX_LINES for t in funcs)}; longest:")
    for length, _, where in long_[: args.top]:
        print(f"  {length:5d} lines  {where}")
    print(f"functions with over {MAX_PARAMS} parameters: {sum(t[1] > MAX_PARAMS for t in funcs)}; most:")
    for _, n, where in wide[: args.top]:
        print(f"  {n:5d} params {where}")
    found = cycles(graph)
    print(f"import cycles: {len(found)}")
    for comp in found:
        print("  " + " <-> ".join(comp))


if __name__ == "__main__":
    main()
