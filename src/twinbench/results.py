"""Results folders: tidy CSVs, ``summary.json`` and ``manifest.json``, written atomically.

A results folder is assembled in a hidden sibling ``.NAME.partial-PID`` and renamed into place
only when every file is written, so an interrupted run never leaves a folder that looks complete.

Columns (contracts other tools read; extend, never rename):

* ``switch_errors.csv``: ``approach,run,switch,time_s,perceived,actual,error``
* ``uncertainty.csv``: ``approach,run,time_s,sigma_reading,sigma_model,sigma_fused``
  (blank where an approach has no such σ)
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, is_dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from twinbench.errors import TwinbenchError
from twinbench.harness import Trace
from twinbench.metrics import switch_errors

SWITCH_COLUMNS = ("approach", "run", "switch", "time_s", "perceived", "actual", "error")
TRACE_COLUMNS = ("approach", "detector", "time_s", "true_t", "perceived_t", "perceived_sigma", "command", "reading")
UNCERTAINTY_COLUMNS = ("approach", "run", "time_s", "sigma_reading", "sigma_model", "sigma_fused")
DEPENDENCIES = ("numpy", "scipy", "filterpy", "control", "numba", "matplotlib")


def format_numbers(a: np.ndarray) -> np.ndarray:
    """Numbers as text that reads back to the same float (shortest repr); NaN as an empty field."""
    flat = np.asarray(a, dtype=float).ravel()
    out = np.array([repr(v) if v == v and abs(v) != float("inf") else "" for v in flat.tolist()], dtype=object)
    return out.reshape(np.shape(a))


def switch_errors_csv(traces: list[Trace]) -> str:
    """The text of ``switch_errors.csv`` for the given traces."""
    buf = io.StringIO()
    buf.write(",".join(SWITCH_COLUMNS) + "\n")
    for tr in traces:
        se = switch_errors(tr)
        cols = [format_numbers(se.time_s), format_numbers(se.perceived), format_numbers(se.actual), format_numbers(se.error)]
        for i in range(len(se.run)):
            buf.write(f"{tr.approach},{se.run[i]},{se.switch[i]},{cols[0][i]},{cols[1][i]},{cols[2][i]},{cols[3][i]}\n")
    return buf.getvalue()


def uncertainty_csv(traces: list[Trace]) -> str:
    """The text of ``uncertainty.csv``: one row per approach, run and tick."""
    buf = io.StringIO()
    buf.write(",".join(UNCERTAINTY_COLUMNS) + "\n")
    for tr in traces:
        t = format_numbers(tr.time_s)
        sr, sm, sf = format_numbers(tr.sigma_reading), format_numbers(tr.sigma_model), format_numbers(tr.sigma_fused)
        for r in range(tr.n_runs):
            lines = [f"{tr.approach},{r},{t[k]},{sr[r, k]},{sm[r, k]},{sf[r, k]}" for k in range(len(t))]
            buf.write("\n".join(lines) + "\n")
    return buf.getvalue()


def trace_run_csv(traces: list[Trace], run: int = 0, header: bool = True) -> str:
    """Every tick of one run of each trace (``trace_run0.csv``), for flow-pipe figures."""
    buf = io.StringIO()
    if header:
        buf.write(",".join(TRACE_COLUMNS) + "\n")
    for tr in traces:
        cols = [format_numbers(tr.time_s), format_numbers(tr.true_t[run]), format_numbers(tr.perceived_t[run]), format_numbers(tr.perceived_sigma[run]),
                format_numbers(tr.reading[run])]
        for k in range(len(tr.time_s)):
            buf.write(f"{tr.approach},{tr.detector},{cols[0][k]},{cols[1][k]},{cols[2][k]},{cols[3][k]},"
                      f"{int(tr.command[run, k])},{cols[4][k]}\n")
    return buf.getvalue()


def git_sha() -> str | None:
    """The commit of the source tree the package runs from, if it is a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    sha = out.stdout.strip()
    return sha if out.returncode == 0 and len(sha) == 40 else None


def _jsonable(obj: object) -> object:
    if is_dataclass(obj) and not isinstance(obj, type):
        return {k: _jsonable(v) for k, v in asdict(obj).items()}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def manifest(resolved: object, entropy: int, command: list[str]) -> dict[str, object]:
    """Provenance of a results folder: what ran, with which code, seed and platform."""
    versions = {}
    for name in DEPENDENCIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    try:
        own = metadata.version("twinbench")
    except metadata.PackageNotFoundError:
        own = None
    return {
        "package": "twinbench",
        "version": own,
        "git_sha": git_sha(),
        "seed_entropy": int(entropy),
        "command": command,
        "resolved": _jsonable(resolved),
        "dependencies": versions,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def dumps(obj: object) -> str:
    """JSON text of ``obj`` (dataclasses and arrays converted; NaN -> null)."""
    return json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n"


NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
"""A name that becomes a folder name (experiment ``name``, default results folders): letters,
digits and ``. _ + -``, not starting with a dot (no hidden folders, no ``..``, no separators)."""
NAME_MAX = 100
"""Longest such name: leaves room for the hidden ``.NAME.partial-PID`` / ``.NAME.tasks`` siblings
and a time stamp within the usual 255-byte limit of a file name."""
PARTIAL = re.compile(r"\.(?P<name>.+)\.partial-(?P<pid>\d+)")
"""The hidden scratch folder :func:`atomic_dir` assembles a results folder in."""


def check_name(name: str, where: str) -> str:
    """``name`` if it is usable as a folder name (:data:`NAME_PATTERN`, at most :data:`NAME_MAX`
    characters); else a one-line error naming ``where``."""
    if not NAME_PATTERN.fullmatch(name) or ".." in name:
        raise TwinbenchError(
            f"{where}: {name!r} is not usable as a folder name (letters, digits and . _ + -, "
            "not starting with a dot, no '..')"
        )
    if len(name) > NAME_MAX:
        raise TwinbenchError(f"{where}: name is {len(name)} characters long, at most {NAME_MAX} allowed")
    return name


def default_out_dir(kind: str) -> Path:
    """A fresh folder name under ``results/``: results/KIND-YYYYmmdd-HHMMSS[-N]."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("results") / f"{kind}-{stamp}"
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def require_free(target: Path) -> Path:
    """``target``, if it does not exist or is an empty folder; else a one-line error."""
    if target.exists() and not target.is_dir():
        raise TwinbenchError(f"output {target} is a file, not a folder")
    if target.is_dir() and any(target.iterdir()):
        raise TwinbenchError(f"output folder {target} already exists and is not empty")
    return target


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def clean_leftovers(parent: Path) -> list[Path]:
    """Remove the scratch folders (``.NAME.partial-PID``) of killed writes in ``parent``: those whose
    process no longer runs. Returns what was removed."""
    removed: list[Path] = []
    if not parent.is_dir():
        return removed
    for entry in parent.iterdir():
        m = PARTIAL.fullmatch(entry.name)
        if m and entry.is_dir() and int(m.group("pid")) != os.getpid() and not _pid_alive(int(m.group("pid"))):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def _existing_ancestor(path: Path) -> Path:
    """The nearest ancestor of ``path`` (or ``path`` itself) that exists."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def check_writable(target: Path, what: str = "output") -> Path:
    """Check up front that ``target`` (a file or folder to be created) can be written: every existing
    ancestor is a folder, and the nearest one accepts a new entry (tried, then removed). One-line
    error otherwise; nothing is left behind."""
    target = Path(target)
    if len(target.name.encode("utf-8")) > 200:
        raise TwinbenchError(f"{what} {target}: name too long ({len(target.name)} characters)")
    anchor = _existing_ancestor(target.parent)
    if not anchor.is_dir():
        raise TwinbenchError(f"{what} {target}: {anchor} is a file, not a folder")
    try:
        probe = Path(tempfile.mkdtemp(prefix=".twinbench-probe-", dir=anchor))
        probe.rmdir()
    except OSError as exc:
        raise TwinbenchError(f"{what} {target}: cannot write in {anchor} ({exc.strerror or exc})") from None
    return target


def output_dir(out: Path | None, kind: str) -> Path:
    """The results folder of a command: ``--out`` if given, else a fresh one (:func:`default_out_dir`),
    checked up front — free (:func:`require_free`) and writable (:func:`check_writable`) — so a run
    never starts towards a folder it cannot write; leftovers of killed writes beside it are removed."""
    target = require_free(Path(out) if out is not None else default_out_dir(kind))
    check_writable(target)
    clean_leftovers(_existing_ancestor(target.parent))
    return target


def new_file(path: Path, what: str) -> Path:
    """``path`` for a file the user asked for (``--json``, a preset): it must not exist yet (twinbench
    never replaces a file) and its folder must be writable; checked before any work is done."""
    path = Path(path)
    if path.exists() or path.is_symlink():
        raise TwinbenchError(f"{what} {path} already exists; twinbench does not overwrite files")
    return check_writable(path, what)


def write_new_file(path: Path, text: str, what: str) -> None:
    """Write ``text`` to the new file ``path`` atomically (a hidden temporary, then a rename that
    refuses to replace anything created meanwhile)."""
    path = new_file(path, what)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.link(tmp, path)  # fails if path appeared meanwhile: never replaces a file
    except FileExistsError:
        raise TwinbenchError(f"{what} {path} already exists; twinbench does not overwrite files") from None
    except OSError as exc:
        raise TwinbenchError(f"{what} {path}: cannot write ({exc.strerror or exc})") from None
    finally:
        os.unlink(tmp)


@contextmanager
def atomic_dir(target: Path) -> Iterator[Path]:
    """Yield a scratch folder; on success it becomes ``target``; on error it is removed.

    ``target`` must not exist, or be an empty folder. Scratch folders of killed earlier writes in
    the same parent are removed first (:func:`clean_leftovers`).
    """
    target = require_free(Path(target))
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TwinbenchError(f"output {target}: cannot create {target.parent} ({exc.strerror or exc})") from None
    clean_leftovers(target.parent)
    scratch = target.parent / f".{target.name}.partial-{os.getpid()}"
    if scratch.exists():
        shutil.rmtree(scratch)
    scratch.mkdir()
    try:
        yield scratch
        if target.exists():
            target.rmdir()
        os.rename(scratch, target)
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise


def write_text(folder: Path, name: str, text: str) -> None:
    """Write one file of a results folder (inside :func:`atomic_dir`)."""
    (Path(folder) / name).write_text(text, encoding="utf-8")
