"""Writing files and folders safely: paths checked before any work, scratch names, atomic renames.

Every write of twinbench goes through here: a results folder is assembled in a hidden sibling
``.NAME.partial-PID`` and renamed into place when complete; a single file (``compare --json``, a
calibrated preset, a download) is written to ``.NAME.partial-PID`` and linked or renamed into place;
scratch names of killed processes are removed by the next write into the same folder; and no file
the user did not ask to replace is ever replaced.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from twinbench.core.errors import TwinbenchError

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
    """Remove the scratch files and folders (``.NAME.partial-PID``) of killed writes in ``parent``:
    those whose process no longer runs. Returns what was removed."""
    removed: list[Path] = []
    if not parent.is_dir():
        return removed
    for entry in parent.iterdir():
        m = PARTIAL.fullmatch(entry.name)
        if m and int(m.group("pid")) != os.getpid() and not _pid_alive(int(m.group("pid"))):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def partial_name(path: Path) -> Path:
    """The hidden scratch sibling ``.NAME.partial-PID`` a file or folder is written under before
    its rename into place (removed by :func:`clean_leftovers` if the process is killed)."""
    return path.parent / f".{path.name}.partial-{os.getpid()}"


def existing_ancestor(path: Path) -> Path:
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
    anchor = existing_ancestor(target.parent)
    if not anchor.is_dir():
        raise TwinbenchError(f"{what} {target}: {anchor} is a file, not a folder")
    try:
        probe = Path(tempfile.mkdtemp(prefix=".twinbench-probe-", dir=anchor))
        probe.rmdir()
    except OSError as exc:
        raise TwinbenchError(f"{what} {target}: cannot write in {anchor} ({exc.strerror or exc})") from None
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
    clean_leftovers(path.parent)
    tmp = partial_name(path)
    try:
        tmp.write_text(text, encoding="utf-8")
        os.link(tmp, path)  # fails if path appeared meanwhile: never replaces a file
    except FileExistsError:
        raise TwinbenchError(f"{what} {path} already exists; twinbench does not overwrite files") from None
    except OSError as exc:
        raise TwinbenchError(f"{what} {path}: cannot write ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)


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
    scratch = partial_name(target)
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
