"""Where twinbench keeps files outside the installed package: compiled kernels and recordings.

Nothing is ever written into the installed package (a ``pip install .`` followed by
``pip install -e .`` in the same environment must leave no stray files behind).

* **Compiled-kernel cache** (numba): ``$TWINBENCH_CACHE_DIR`` if set, else the per-user cache
  directory (``$XDG_CACHE_HOME/twinbench``, default ``~/.cache/twinbench``; ``~/Library/Caches``
  on macOS, ``%LOCALAPPDATA%`` on Windows), subfolder ``numba``. An explicit ``NUMBA_CACHE_DIR``
  wins over both. If that folder cannot be written, a per-user folder under the system's
  temporary directory is used instead.
  Kernels of twinbench's own modules are keyed by a hash of the package's sources
  (:func:`source_key`), not by numba's default (the source file's path and mtime): a reinstall, a
  second virtual environment or a read-only install of the same sources finds the kernels compiled
  before, and any change of any twinbench source compiles afresh (numba's default misses a change
  in an inlined callee's file) (:func:`install_cache_locator`).
* **Recordings** of the real incubator, looked for in this order (:func:`data_search_dirs`):
  ``$TWINBENCH_DATA``; the ``../shared/data/incubator`` beside the source checkout the package runs
  from; the same beside the checkout holding the working folder (whatever the install); the per-user
  data directory (``$XDG_DATA_HOME/twinbench/incubator``, default
  ``~/.local/share/twinbench/incubator``), which is where ``twinbench data fetch`` writes by default.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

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
    install_cache_locator()
    return folder


_SOURCE_KEY: list[str] = []


def source_key() -> str:
    """SHA-256 of every ``.py`` file of twinbench and twinbench.baselines (relative path and
    bytes, in sorted order): the key of the compiled-kernel cache. Computed once per process."""
    if _SOURCE_KEY:
        return _SOURCE_KEY[0]
    roots = [Path(__file__).resolve().parents[1]]
    spec = importlib.util.find_spec("twinbench.baselines")
    if spec is not None and spec.submodule_search_locations:
        roots += [Path(p).resolve() for p in spec.submodule_search_locations]
    h = hashlib.sha256()
    for i, root in enumerate(dict.fromkeys(roots)):
        for f in sorted(root.rglob("*.py")):
            h.update(f"{i}/{f.relative_to(root).as_posix()}\0".encode())
            h.update(f.read_bytes())
    _SOURCE_KEY.append(h.hexdigest())
    return _SOURCE_KEY[0]


def install_cache_locator() -> bool:
    """Put :class:`SourceKeyedLocator` first in numba's cache locators (True if installed).

    numba picks a function's locator when the function is decorated, so this runs when
    :mod:`twinbench` is imported, before any kernel module. It uses numba internals
    (``numba.core.caching``); if they are not as expected numba's own locators stay in charge.
    """
    try:
        from numba.core import caching, config
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    base = getattr(caching, "_CacheLocator", None)
    impl = getattr(caching, "CacheImpl", getattr(caching, "_CacheImpl", None))
    if base is None or impl is None or not isinstance(getattr(impl, "_locator_classes", None), list):
        return False
    if any(getattr(c, "__name__", "") == "SourceKeyedLocator" for c in impl._locator_classes):
        return True

    class SourceKeyedLocator(base):  # type: ignore[misc, valid-type]
        """twinbench's kernels under ``CACHE_DIR/twinbench-<key>/<module>``, stamped by the key."""

        def __init__(self, py_func: object, py_file: str, key: str) -> None:
            self._lineno = py_func.__code__.co_firstlineno  # type: ignore[attr-defined]
            self._py_file = py_file  # numba's "cannot cache" warning names the function by it
            module = str(py_func.__module__)
            self._key = key
            self._cache_path = os.path.join(str(getattr(config, "CACHE_DIR", "")), f"twinbench-{key[:20]}", module)

        def get_cache_path(self) -> str:
            return self._cache_path

        def get_source_stamp(self) -> str:
            return self._key

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func: object, py_file: str) -> object:
            module = str(getattr(py_func, "__module__", ""))
            if not getattr(config, "CACHE_DIR", "") or not (module == "twinbench" or module.startswith("twinbench.")):
                return None
            try:
                self = cls(py_func, py_file, source_key())
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    impl._locator_classes.insert(0, SourceKeyedLocator)
    return True


def source_checkout_data_dir() -> Path | None:
    """``../shared/data/incubator`` beside the repository root, when running from a source checkout
    (an editable install or ``src`` on the path); None for an installed copy of the package."""
    package = next(d for d in Path(__file__).resolve().parents if d.name == "twinbench")
    root = package.parents[1]
    if package.parent.name != "src" or not (root / "pyproject.toml").is_file():
        return None
    return root.parent / "shared" / "data" / "incubator"


def _is_twinbench_project(pyproject: Path) -> bool:
    """True if ``pyproject`` is a readable TOML file whose ``[project] name`` is ``twinbench``."""
    import tomllib

    try:
        with pyproject.open("rb") as fh:
            data = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return False
    project = data["project"] if isinstance(data, dict) and "project" in data else None
    return isinstance(project, dict) and "name" in project and project["name"] == "twinbench"


def working_checkout_data_dir(cwd: Path | None = None) -> Path | None:
    """``../shared/data/incubator`` beside the twinbench checkout that holds the working folder
    ``cwd`` (default: the current one) — the folder itself or its nearest parent with a
    ``pyproject.toml`` of the project ``twinbench`` — whatever the install (a plain ``pip install .``
    from the checkout included); None outside a checkout."""
    try:
        start = (Path.cwd() if cwd is None else cwd).resolve()
    except OSError:  # the working folder was removed
        return None
    for folder in (start, *start.parents):
        if _is_twinbench_project(folder / "pyproject.toml"):
            return folder.parent / "shared" / "data" / "incubator"
    return None


def data_search_dirs(cwd: Path | None = None) -> tuple[tuple[str, Path], ...]:
    """Where recordings are looked for, first match wins: (what, folder) pairs in order —
    ``$TWINBENCH_DATA``, the checkout the package runs from (an editable install), the checkout
    holding the working folder ``cwd`` (:func:`working_checkout_data_dir`; default the current
    folder), the per-user data folder."""
    found: list[tuple[str, Path]] = []
    env = _env_path(DATA_ENV)
    if env is not None:
        found.append((f"${DATA_ENV}", env))
    checkout = source_checkout_data_dir()
    if checkout is not None:
        found.append(("source checkout", checkout))
    working = working_checkout_data_dir(cwd)
    if working is not None and all(working != folder for _, folder in found):
        found.append(("working checkout", working))
    found.append(("user data dir", user_data_dir()))
    return tuple(found)


def default_fetch_dir() -> Path:
    """Where ``data fetch`` writes without ``--dest``: ``$TWINBENCH_DATA`` if set, else the user data dir."""
    env = _env_path(DATA_ENV)
    return env if env is not None else user_data_dir()
