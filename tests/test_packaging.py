"""Packaging: ``twinbench.baselines`` (from the top-level ``baselines/`` folder) ships and imports.

The wheel test builds from a copy of the source tree (so no ``build/`` or egg-info lands in the
checkout, and no stale ``build/lib`` can leak into the wheel), installs the wheel into a private
folder and imports it from a directory where the source tree is not importable.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
JUNK = shutil.ignore_patterns(
    ".git",
    "build",
    "dist",
    "*.egg-info",
    "__pycache__",
    "*.pyc",
    "*.nbi",
    "*.nbc",
    ".pytest_cache",
    ".hypothesis",
    "results",
    ".venv",
)


def test_baselines_importable_from_current_install():
    import twinbench
    import twinbench.baselines

    assert twinbench.baselines.__name__ == "twinbench.baselines"
    assert twinbench.baselines.__file__ is not None  # a real package, not a namespace
    assert Path(twinbench.baselines.__file__).name == "__init__.py"
    assert twinbench.baselines.__doc__


def _wheel_build_unavailable() -> str | None:
    if importlib.util.find_spec("setuptools") is None:
        return "setuptools is not importable, so the wheel cannot be built without build isolation"
    has_bdist_wheel = importlib.util.find_spec("wheel") is not None
    if not has_bdist_wheel:
        try:
            has_bdist_wheel = importlib.util.find_spec("setuptools.command.bdist_wheel") is not None
        except ModuleNotFoundError:
            has_bdist_wheel = False
    if not has_bdist_wheel:
        return "neither the 'wheel' package nor setuptools>=70.1 (built-in bdist_wheel) is importable"
    return None


@pytest.mark.slow
def test_built_wheel_ships_baselines(tmp_path):
    reason = _wheel_build_unavailable()
    if reason is not None:
        pytest.skip(reason)
    src = tmp_path / "src-copy"
    shutil.copytree(REPO, src, ignore=JUNK)
    dist = tmp_path / "dist"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w", str(dist), str(src)],
        capture_output=True,
        text=True,
        timeout=600,
        stdin=subprocess.DEVNULL,
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    wheels = list(dist.glob("twinbench-*.whl"))
    assert len(wheels) == 1, wheels
    with zipfile.ZipFile(wheels[0]) as zf:
        names = set(zf.namelist())
        entry_points = next((zf.read(n).decode() for n in names if n.endswith(".dist-info/entry_points.txt")), "")
    assert "twinbench/__init__.py" in names
    assert "twinbench/baselines/__init__.py" in names
    assert "twinbench/cli.py" in names and "twinbench/engines/lockstep.py" in names
    for role in (
        "core",
        "system",
        "estimators",
        "detectors",
        "engines",
        "experiments",
        "analysis",
        "studies",
        "data",
        "output",
    ):
        assert f"twinbench/{role}/__init__.py" in names, role
    assert "twinbench/py.typed" in names  # PEP 561: the package's type hints are usable
    assert {"twinbench/output/schemas/summary.schema.json", "twinbench/output/schemas/manifest.schema.json"} <= names
    assert not any(n.startswith(("baselines/", "src/", "tests/")) for n in names), sorted(names)
    assert "twinbench = twinbench.cli:main" in entry_points

    site = tmp_path / "site"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "--target", str(site), str(wheels[0])],
        capture_output=True,
        text=True,
        timeout=600,
        stdin=subprocess.DEVNULL,
    )
    assert install.returncode == 0, install.stdout[-3000:] + install.stderr[-3000:]

    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(site)
    code = (
        "import twinbench, twinbench.baselines, twinbench.cli\n"
        "print(twinbench.__file__)\n"
        "print(twinbench.baselines.__file__)\n"
        "print(twinbench.cli.__file__)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, proc.stderr
    paths = [Path(line).resolve() for line in proc.stdout.split()]
    assert len(paths) == 3
    for p in paths:
        assert p.is_relative_to(site.resolve()), (p, site)
    assert paths[1] == (site / "twinbench" / "baselines" / "__init__.py").resolve()
