"""The layout reads like the architecture: imports between the role folders go one way."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "src" / "twinbench"
LAYERS = {
    "core": 0,
    "system": 1,
    "data": 1,
    "detectors": 2,
    "estimators": 3,
    "engines": 3,
    "analysis": 4,
    "output": 5,
    "studies": 6,
    "experiments": 7,
}
"""Rank of each role folder: a module may import (at run time) only roles of lower or equal rank."""
ALLOWED_UP = {("estimators/approaches.py", "engines")}
"""The documented exception (docs/architecture.md): the approach registry names the lock-step codes."""


def _runtime_imports(path: Path) -> set[str]:
    """Role folders imported by ``path`` outside ``if TYPE_CHECKING:`` blocks."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    hidden: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            hidden.update(id(n) for n in ast.walk(node))
    roles: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in hidden:
            continue
        names = [node.module] if isinstance(node, ast.ImportFrom) and node.module else []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "twinbench" and len(parts) > 1 and parts[1] in LAYERS:
                roles.add(parts[1])
    return roles


def test_every_module_sits_in_a_role_folder() -> None:
    top = sorted(p.name for p in ROOT.glob("*.py"))
    assert top == ["__init__.py", "__main__.py", "api.py", "cli.py"]  # api.py, like cli.py, on top of every role
    assert sorted(p.name for p in ROOT.iterdir() if p.is_dir() and p.name != "__pycache__") == sorted(LAYERS)


def test_imports_go_one_way() -> None:
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if len(rel.parts) < 2:
            continue
        role = rel.parts[0]
        for other in _runtime_imports(path):
            if LAYERS[other] > LAYERS[role] and (str(rel), other) not in ALLOWED_UP:
                bad.append(f"{rel} imports {other}")
    assert not bad, bad
