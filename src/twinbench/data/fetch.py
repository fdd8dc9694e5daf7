"""``twinbench data fetch``: download a known recording from the upstream repository, hash-pinned.

Upstream: INTO-CPS-Association/example_digital-twin_incubator at commit :data:`COMMIT`, files
under ``software/incubator/datasets/<folder>/<file>`` (raw URL pattern :data:`BASE_URL`). Each of the
17 names of :data:`twinbench.data.recordings.RECORDINGS` pins the SHA-256 and size that
``../shared/data/incubator/UPSTREAM.sha256`` lists for that commit (:func:`read_manifest` reads it);
the 4 "upstream only" files have no copy there and can only be downloaded: offline, their fetch is
refused with one line saying so. The download goes to a temporary file next
to the destination and is moved into place with ``os.replace`` only if its SHA-256 matches; on a
mismatch the temporary file is deleted and nothing is written. urllib only.
"""

from __future__ import annotations

import hashlib
import os
import urllib.error
import urllib.request
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from twinbench.core.errors import TwinbenchError
from twinbench.core.writes import clean_leftovers, partial_name
from twinbench.data.recordings import RECORDINGS, KnownRecording

COMMIT = "2f08c4f6916258582715e6fc705b4c315d55baaa"
BASE_URL = (
    "https://raw.githubusercontent.com/INTO-CPS-Association/example_digital-twin_incubator/"
    f"{COMMIT}/software/incubator/datasets"
)
"""Files are at ``BASE_URL/<folder>/<file>``."""
CHUNK = 1 << 16
MAX_BYTES = 64 << 20
"""Refuse responses larger than this (the largest recording, tempeh-2023, is 3.7 MB)."""


@dataclass(frozen=True)
class Fetched:
    """Result of a fetch: where the file is, and whether it was downloaded now."""

    name: str
    path: Path
    sha256: str
    size_bytes: int
    downloaded: bool


def recording(name: str, recordings: Mapping[str, KnownRecording] = RECORDINGS) -> KnownRecording:
    """The known recording ``name``, or a one-line error listing the known ones."""
    try:
        return recordings[name]
    except KeyError:
        raise TwinbenchError(f"unknown recording {name!r} (known: {', '.join(recordings)})") from None


def sha256_file(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(CHUNK), b""):
            h.update(block)
    return h.hexdigest()


def url_for(rec: KnownRecording, base_url: str = BASE_URL) -> str:
    """``base_url/<folder>/<file>``."""
    return f"{base_url.rstrip('/')}/{rec.folder}/{rec.file}"


def fetch(
    name: str,
    dest: str | Path,
    base_url: str = BASE_URL,
    timeout_s: float = 30.0,
    recordings: Mapping[str, KnownRecording] = RECORDINGS,
) -> Fetched:
    """Download recording ``name`` to ``dest/<folder>/<file>`` and check its pinned SHA-256.

    A file already there with the right hash is kept (no download). Errors (unknown name, network,
    hash mismatch) are one-line :class:`TwinbenchError`; a mismatching download leaves no file.
    ``recordings``: the table of names (default :data:`twinbench.data.recordings.RECORDINGS`).
    """
    rec = recording(name, recordings)
    target = Path(dest) / rec.folder / rec.file
    if target.is_file() and sha256_file(target) == rec.sha256:
        return Fetched(name, target, rec.sha256, target.stat().st_size, False)
    url = url_for(rec, base_url)
    created = [d for d in (target.parent, *target.parent.parents) if not d.exists()]
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        clean_leftovers(target.parent)  # a killed earlier download
        tmp = partial_name(target)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except OSError as exc:
        raise TwinbenchError(f"{dest}: cannot write there ({exc.strerror or exc})") from None
    try:
        h = hashlib.sha256()
        size = 0
        try:
            with os.fdopen(fd, "wb") as out, urllib.request.urlopen(url, timeout=timeout_s) as resp:
                while True:
                    block = resp.read(CHUNK)
                    if not block:
                        break
                    size += len(block)
                    if size > MAX_BYTES:
                        raise TwinbenchError(f"{url}: response larger than {MAX_BYTES} bytes; nothing written")
                    h.update(block)
                    out.write(block)
        except urllib.error.HTTPError as exc:
            raise TwinbenchError(f"{url}: HTTP {exc.code} {exc.reason}") from None
        except (urllib.error.URLError, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            hint = (
                (
                    f"; {name} is upstream only (no copy ships with the shared data), so it needs the network: "
                    f"fetch it where {url.split('/')[2] if '//' in url else url} is reachable, or put the file "
                    f"(sha256 {rec.sha256}, {rec.size_bytes} bytes) at {target}"
                )
                if rec.upstream_only
                else ""
            )
            raise TwinbenchError(f"{url}: download failed ({reason}){hint}") from None
        got = h.hexdigest()
        if got != rec.sha256 or size != rec.size_bytes:
            raise TwinbenchError(
                f"{url}: SHA-256 mismatch for {name} (got {got}, {size} bytes; expected {rec.sha256}, "
                f"{rec.size_bytes} bytes); nothing written"
            )
        os.replace(tmp, target)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        for folder in created:  # innermost first: leave no empty folders behind a failed download
            try:
                folder.rmdir()
            except OSError:
                break
        raise
    finally:
        if tmp.exists():
            tmp.unlink()
    return Fetched(name, target, got, size, True)


@dataclass(frozen=True)
class ManifestEntry:
    """One line of ``UPSTREAM.sha256``: sha256, size and path under the upstream datasets folder."""

    sha256: str
    size_bytes: int
    path: str
    upstream_only: bool


def read_manifest(path: str | Path) -> tuple[ManifestEntry, ...]:
    """Parse ``UPSTREAM.sha256`` (``sha256  bytes  folder/file  [(upstream only)]`` per line, '#'
    comments); one-line errors naming file and line."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise TwinbenchError(f"{path}: cannot read ({exc.strerror or exc})") from None
    out = []
    for i, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = line.split()
        ok = len(parts) >= 3 and len(parts[0]) == 64 and parts[1].isdigit()
        if not ok:
            raise TwinbenchError(f"{path}: line {i}: expected 'sha256 bytes path', got {line.strip()!r}")
        out.append(ManifestEntry(parts[0].lower(), int(parts[1]), parts[2], "(upstream only)" in line))
    return tuple(out)
