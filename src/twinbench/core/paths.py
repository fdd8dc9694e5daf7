"""Where twinbench keeps files outside the installed package: compiled kernels and recordings.

Nothing is ever written into the installed package (a ``pip install .`` followed by
``pip install -e .`` in the same environment must leave no stray files behind).

* **Compiled-kernel cache** (numba): ``$TWINBENCH_CACHE_DIR`` if set, else the per-user cache
  directory (``$XDG_CACHE_HOME/twinbench``, default ``~/.cache/twinbench``; ``~/Library/Caches``
  on macOS, ``%LOCALAPPDATA%`` on Windows), subfolder ``numba``. An explicit ``NUMBA_CACHE_DIR``
  wins over both. If that folder cannot be written, a per-user folder under the system's
  temporary directory is used instead.
* **Recordings** of the real incubator, looked for in this order (:func:`data_search_dirs`):
  ``$TWINBENCH_DATA``; the ``../shared/data/incubator`` beside a source checkout; the per-user
  data directory (``$XDG_DATA_HOME/twinbench/incubator``, default
  ``~/.local/share/twinbench/incubator``), which is where ``twinbench data fetch`` writes by default.
"""

from __future__ import annotations

import os
import sys
import tempfile
from typing import Any
from pathlib import Path

CACHE_ENV = "TWINBENCH_CACHE_DIR"
"""Environment variable: the folder for twinbench's compiled-kernel cache."""
DATA_ENV = "TWINBENCH_DATA"
"""Environment variable: a folder holding copies of the incubator recordings (searched first)."""
NUMBA_ENV = "NUMBA_CACHE_DIR"


def _env_path(name: str) -> Path | None:
    value = os.environ[name] if name in os.environ else ""
    return Path(value).expanduser() if value.strip() else None


def _home_subdir(xdg: str, posix_default: str, darwin: str) -> Path:
    """A per-user base folder: ``$XDG`` if set, else the platform's convention."""
    explicit = _env_path(xdg)
    if explicit is not None:
        return explicit
    if sys.platform == "win32":
        local = _env_path("LOCALAPPDATA")
        return local if local is not None else Path.home() / "AppData" / "Local"
    if sys.platform == "darwin":
        return Path.home() / darwin
    return Path.home() / posix_default


def user_cache_dir() -> Path:
    """twinbench's per-user cache folder (``$TWINBENCH_CACHE_DIR`` overrides it)."""
    explicit = _env_path(CACHE_ENV)
    if explicit is not None:
        return explicit
    return _home_subdir("XDG_CACHE_HOME", ".cache", "Library/Caches") / "twinbench"


def user_data_dir() -> Path:
    """The per-user folder ``twinbench data fetch`` writes recordings to by default."""
    return _home_subdir("XDG_DATA_HOME", ".local/share", "Library/Application Support") / "twinbench" / "incubator"


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError:
        return False
    return True


def numba_cache_dir() -> Path:
    """The folder numba's ``cache=True`` kernels are stored in (see the module docstring)."""
    explicit = _env_path(NUMBA_ENV)
    if explicit is not None:
        return explicit
    preferred = user_cache_dir() / "numba"
    if _writable(preferred):
        return preferred
    user = os.getuid() if hasattr(os, "getuid") else "user"
    return Path(tempfile.gettempdir()) / f"twinbench-{user}" / "numba"


def configure_numba_cache() -> Path:
    """Point numba's kernel cache at :func:`numba_cache_dir` (never the installed package).

    Called once when :mod:`twinbench` is imported, before any kernel module imports numba. numba
    reads ``NUMBA_CACHE_DIR`` from the environment (and re-reads it when the environment changes),
    so the variable is set for this process unless the user set it; if numba was already imported,
    its configuration is updated as well.
    """
    folder = numba_cache_dir()
    if _env_path(NUMBA_ENV) is None:
        os.environ[NUMBA_ENV] = str(folder)
        config: Any = sys.modules["numba.core.config"] if "numba.core.config" in sys.modules else None
        if config is not None:
            config.CACHE_DIR = str(folder)
    return folder


def source_checkout_data_dir() -> Path | None:
    """``../shared/data/incubator`` beside the repository root, when running from a source checkout
    (an editable install or ``src`` on the path); None for an installed copy of the package."""
    package = next(d for d in Path(__file__).resolve().parents if d.name == "twinbench")
    root = package.parents[1]
    if package.parent.name != "src" or not (root / "pyproject.toml").is_file():
        return None
    return root.parent / "shared" / "data" / "incubator"


def data_search_dirs() -> tuple[tuple[str, Path], ...]:
    """Where recordings are looked for, first match wins: (what, folder) pairs in order."""
    found: list[tuple[str, Path]] = []
    env = _env_path(DATA_ENV)
    if env is not None:
        found.append((f"${DATA_ENV}", env))
    checkout = source_checkout_data_dir()
    if checkout is not None:
        found.append(("source checkout", checkout))
    found.append(("user data dir", user_data_dir()))
    return tuple(found)


def default_fetch_dir() -> Path:
    """Where ``data fetch`` writes without ``--dest``: ``$TWINBENCH_DATA`` if set, else the user data dir."""
    env = _env_path(DATA_ENV)
    return env if env is not None else user_data_dir()
