"""Writing files and folders safely: paths checked before any work, scratch names, atomic renames.

Every write of twinbench goes through here: a results folder is assembled in a hidden sibling
``.NAME.twinbench-scratch-PID-TOKEN`` and renamed into place when complete; a single file
(``compare --json``, a calibrated preset, a download) is written to such a sibling and linked or
renamed into place; scratch names of killed processes are removed by the next write into the same
folder; and no file the user did not ask to replace is ever replaced.

A scratch name is unmistakably twinbench's: it carries the fixed tag ``twinbench-scratch``, the
writer's process id and a random 12-digit hexadecimal token (:data:`SCRATCH`), and a scratch
*folder* also holds the marker file :data:`SCRATCH_MARKER` until it is renamed into place. The
cleanup (:func:`clean_leftovers`) removes only entries of that form whose process no longer runs
(and a folder only if it holds the marker): a user's ``.thesis.partial-999999`` is never touched.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import re
import secrets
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
"""Longest such name: leaves room for the hidden scratch (:data:`SCRATCH`) and ``.NAME.tasks`` siblings
and a time stamp within the usual 255-byte limit of a file name."""
SCRATCH = re.compile(r"\.(?P<name>.+)\.twinbench-scratch-(?P<pid>\d+)-(?P<token>[0-9a-f]{12})")
"""A hidden scratch sibling twinbench writes a file or folder under (:func:`partial_name`)."""
SCRATCH_MARKER = ".twinbench-scratch"
"""The marker file inside a scratch folder (removed just before the folder is renamed into place)."""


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


def is_scratch(entry: Path) -> bool:
    """True if ``entry`` is a scratch file or folder of twinbench (:data:`SCRATCH`; a folder holds
    :data:`SCRATCH_MARKER`), whatever its process."""
    if not SCRATCH.fullmatch(entry.name) or entry.is_symlink():
        return False
    if entry.is_dir():
        return (entry / SCRATCH_MARKER).is_file()
    return entry.is_file()


def clean_leftovers(parent: Path) -> list[Path]:
    """Remove the scratch files and folders of killed twinbench writes in ``parent`` (:func:`is_scratch`,
    process no longer running); nothing else is touched. Returns what was removed."""
    removed: list[Path] = []
    if not parent.is_dir():
        return removed
    try:
        entries = list(parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = SCRATCH.fullmatch(entry.name)
        if m is None or int(m.group("pid")) == os.getpid() or _pid_alive(int(m.group("pid"))):
            continue
        if not is_scratch(entry):
            continue
        if entry.is_dir():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)
        removed.append(entry)
    return removed


def partial_name(path: Path) -> Path:
    """A fresh hidden scratch sibling ``.NAME.twinbench-scratch-PID-TOKEN`` (:data:`SCRATCH`) a
    file or folder is written under before its rename into place (removed by
    :func:`clean_leftovers` if the process is killed). ``NAME`` is cut to keep the whole name
    within 255 bytes."""
    name = path.name
    while len(name.encode("utf-8")) > 200:
        name = name[:-1]
    return path.parent / f".{name}.twinbench-scratch-{os.getpid()}-{secrets.token_hex(6)}"


def scratch_dir(path: Path) -> Path:
    """Create and return a fresh scratch folder for ``path`` (:func:`partial_name`, with the
    marker :data:`SCRATCH_MARKER` inside)."""
    scratch = partial_name(path)
    scratch.mkdir()
    (scratch / SCRATCH_MARKER).write_text("twinbench scratch folder: removed when its process has ended\n")
    return scratch


def commit_dir(scratch: Path, target: Path) -> None:
    """Rename the scratch folder ``scratch`` (:func:`scratch_dir`) to ``target``, marker removed."""
    (scratch / SCRATCH_MARKER).unlink(missing_ok=True)
    os.rename(scratch, target)


NAME_BYTES_MAX = 255
"""Longest file-name component the usual file systems accept (bytes)."""
PATH_BYTES_MAX = 4096
"""Longest path Linux accepts (``PATH_MAX``, bytes); a results folder needs room below it."""
PATH_ROOM = 160
"""Bytes kept free below :data:`PATH_BYTES_MAX` for the scratch suffix and the files inside a
results folder (``trace_run0.csv``, ``figures/...``)."""


def resolve_output(out: Path | str, what: str = "--out") -> Path:
    """The absolute, resolved path of an output folder or file, checked before any work (one-line
    errors): not empty, ``.`` or ``..`` (it must name a new entry); not a symbolic link (dangling,
    a loop, or to anything: twinbench creates the entry itself); every folder above it that exists
    a folder; every name component at most :data:`NAME_BYTES_MAX` bytes and the whole path below
    :data:`PATH_BYTES_MAX` − :data:`PATH_ROOM`."""
    text = str(out)
    if not text.strip():
        raise TwinbenchError(f"{what}: an empty path; give the folder to write")
    path = Path(text).expanduser()
    if path.name in ("", ".", "..") or text.rstrip("/\\").endswith(("/.", "/..")) or text in (".", ".."):
        raise TwinbenchError(f"{what} {text!r}: names an existing folder itself; give a new folder's name")
    for part in path.parts:  # pure checks first: the file system refuses such names with OSError
        size = len(part.encode("utf-8", "surrogateescape"))
        if size > NAME_BYTES_MAX:
            raise TwinbenchError(
                f"{what} {text[:60]}...: a name component is {size} bytes long, at most {NAME_BYTES_MAX} allowed"
            )
    size = len(os.fsencode(os.path.abspath(path)))
    if size > PATH_BYTES_MAX - PATH_ROOM:
        raise TwinbenchError(
            f"{what} {text[:60]}...: the path is {size} bytes long, at most {PATH_BYTES_MAX - PATH_ROOM} allowed"
        )
    try:
        link = path.is_symlink()
    except OSError as exc:
        raise TwinbenchError(f"{what} {text[:60]}: cannot be used ({exc.strerror or exc})") from None
    if link:
        try:
            dest = os.readlink(path)
        except OSError:
            dest = "?"
        state = "a dangling symbolic link" if not path.exists() else "a symbolic link"
        raise TwinbenchError(f"{what} {text}: is {state} (to {dest}); give a plain path")
    try:
        parent = path.parent.resolve(strict=False)
    except (RuntimeError, OSError) as exc:  # a symbolic-link loop (RuntimeError before Python 3.13)
        raise TwinbenchError(f"{what} {text}: cannot resolve the folders above it ({exc})") from None
    resolved = parent / path.name
    size = len(os.fsencode(resolved))
    if size > PATH_BYTES_MAX - PATH_ROOM:
        raise TwinbenchError(
            f"{what} {text[:60]}...: the resolved path is {size} bytes long, at most {PATH_BYTES_MAX - PATH_ROOM} allowed"
        )
    for anc in (parent, *parent.parents):
        if anc.is_symlink() and not anc.exists():
            raise TwinbenchError(f"{what} {text}: {anc} is a dangling symbolic link")
        if anc.exists():
            if not anc.is_dir():
                raise TwinbenchError(f"{what} {text}: {anc} is a file, not a folder")
            break
    return resolved


_LOCKS: dict[Path, int] = {}
"""Output locks this process holds: lock file -> open descriptor (:func:`lock_output`)."""


def lock_name(target: Path) -> Path:
    """The lock file of the output ``target`` (:func:`lock_output`): in twinbench's per-user cache
    folder (``locks/``, :func:`twinbench.core.paths.user_cache_dir`; a per-user folder under the
    system's temporary directory if that cannot be written), named by a hash of the resolved path,
    so it exists whether or not ``target``'s folder does, and nothing is added beside ``target``."""
    from twinbench.core import paths

    key = hashlib.sha256(os.fsencode(str(Path(target).absolute()))).hexdigest()[:32]
    for base in (paths.user_cache_dir(), Path(tempfile.gettempdir()) / f"twinbench-{_uid()}"):
        folder = base / "locks"
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(folder, os.W_OK):
            return folder / f"{key}.lock"
    raise TwinbenchError(f"output {target}: no writable folder for the output lock ({paths.user_cache_dir()})")


def _uid() -> str:
    return str(os.getuid()) if hasattr(os, "getuid") else "user"


def lock_output(target: Path, what: str = "output") -> Path | None:
    """Take the lock on the output ``target`` (an exclusive ``flock`` on :func:`lock_name`, held
    until :func:`release_locks` or the process ends), so that a second run writing the same folder
    refuses at once rather than at the end. Returns the lock file (None where ``flock`` does not
    exist: there the rename into place, which never replaces anything, is the only guard). One-line
    error if another process holds it."""
    lock = lock_name(target)
    if lock in _LOCKS:
        return lock
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: the rename into place is the only guard
        return None
    for _ in range(5):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise TwinbenchError(f"{what} {target}: cannot write in {target.parent} ({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise TwinbenchError(
                f"{what} {target}: another twinbench run is writing it now (lock {lock}); "
                "wait for it or choose another --out"
            ) from None
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino  # not unlinked by its last holder meanwhile
        except FileNotFoundError:
            same = False
        if same:
            os.write(fd, f"{os.getpid()}\n".encode())
            _LOCKS[lock] = fd
            return lock
        os.close(fd)
    raise TwinbenchError(f"{what} {target}: could not take the lock {lock.name}")  # pragma: no cover


def release_locks() -> None:
    """Release every output lock of this process and remove its lock files."""
    for lock, fd in list(_LOCKS.items()):
        try:
            lock.unlink(missing_ok=True)
        except OSError:
            pass
        os.close(fd)
        del _LOCKS[lock]


atexit.register(release_locks)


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
    try:
        taken = path.name not in ("", ".", "..") and (path.exists() or path.is_symlink())
    except OSError:  # a name too long, say: resolve_output says so in one line
        taken = False
    if taken:
        raise TwinbenchError(f"{what} {path} already exists; twinbench does not overwrite files")
    resolve_output(path, what)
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
    scratch = scratch_dir(target)
    try:
        yield scratch
        if target.exists():
            target.rmdir()
        commit_dir(scratch, target)
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
