"""``twinbench data fetch`` against a loopback HTTP server (never the internet)."""

from __future__ import annotations

import functools
import hashlib
import http.server
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from twinbench import cli
from twinbench.core.errors import TwinbenchError
from twinbench.data import fetch
from twinbench.data.recordings import RECORDINGS, KnownRecording

DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "incubator"


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:
        pass


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """(base URL, served folder): a ThreadingHTTPServer on 127.0.0.1 serving a temp folder."""
    root = tmp_path / "served"
    root.mkdir()
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_QuietHandler, directory=str(root)))
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}", root
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)


def _table(payload: bytes) -> dict[str, KnownRecording]:
    rec = KnownRecording("toy", "toy_folder", "toy.csv", hashlib.sha256(payload).hexdigest(), len(payload), None, "toy")
    return {"toy": rec}


def _serve(root: Path, folder: str, file: str, payload: bytes) -> None:
    (root / folder).mkdir(parents=True, exist_ok=True)
    (root / folder / file).write_bytes(payload)


def test_fetch_success_then_kept(server: tuple[str, Path], tmp_path: Path) -> None:
    url, root = server
    payload = b"time,event\n1,Lid Opened\n"
    _serve(root, "toy_folder", "toy.csv", payload)
    dest = tmp_path / "dest"
    got = fetch.fetch("toy", dest, url, recordings=_table(payload))
    assert got.downloaded and got.path == dest / "toy_folder" / "toy.csv"
    assert got.path.read_bytes() == payload
    # already there with the right hash: no download (the server no longer has it)
    (root / "toy_folder" / "toy.csv").unlink()
    again = fetch.fetch("toy", dest, url, recordings=_table(payload))
    assert not again.downloaded and again.path.read_bytes() == payload


def test_hash_mismatch_is_refused_and_leaves_nothing(server: tuple[str, Path], tmp_path: Path) -> None:
    url, root = server
    _serve(root, "toy_folder", "toy.csv", b"tampered\n")
    dest = tmp_path / "dest"
    with pytest.raises(TwinbenchError) as exc:
        fetch.fetch("toy", dest, url, recordings=_table(b"original\n"))
    msg = str(exc.value)
    assert "\n" not in msg and "SHA-256 mismatch" in msg and "nothing written" in msg
    folder = dest / "toy_folder"
    assert not folder.exists() or list(folder.iterdir()) == []


def test_unknown_name_and_http_error(server: tuple[str, Path], tmp_path: Path) -> None:
    url, _ = server
    with pytest.raises(TwinbenchError, match="unknown recording 'nope'.*known: lid-2021"):
        fetch.fetch("nope", tmp_path, url)
    with pytest.raises(TwinbenchError, match="HTTP 404"):
        fetch.fetch("toy", tmp_path / "d", url, recordings=_table(b"x"))
    assert not (tmp_path / "d").exists()  # a failed download leaves no (empty) destination folder behind
    kept = tmp_path / "kept"
    kept.mkdir()
    with pytest.raises(TwinbenchError, match="HTTP 404"):
        fetch.fetch("toy", kept, url, recordings=_table(b"x"))
    assert kept.is_dir() and list(kept.iterdir()) == []  # a folder that was there stays


def test_pinned_hashes_match_the_shared_copies() -> None:
    if not DATA_DIR.is_dir():
        pytest.skip(f"recordings not found at {DATA_DIR}")
    for r in RECORDINGS.values():
        path = DATA_DIR / r.folder / r.file
        assert path.is_file() != r.upstream_only, r.name  # every copied file is present, no other
        if r.upstream_only:
            continue
        assert fetch.sha256_file(path) == r.sha256
        assert path.stat().st_size == r.size_bytes
    assert fetch.url_for(RECORDINGS["lid-2021-events"]) == (
        "https://raw.githubusercontent.com/INTO-CPS-Association/example_digital-twin_incubator/"
        "2f08c4f6916258582715e6fc705b4c315d55baaa/software/incubator/datasets/20210122_lid_opening_kalman/events.csv"
    )


def test_cli_fetch_real_name_from_loopback(
    server: tuple[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if not DATA_DIR.is_dir():
        pytest.skip(f"recordings not found at {DATA_DIR}")
    url, root = server
    r = RECORDINGS["lid-2021-events"]
    _serve(root, r.folder, r.file, (DATA_DIR / r.folder / r.file).read_bytes())
    dest = tmp_path / "dest"
    assert cli.main(["data", "fetch", "lid-2021-events", "--dest", str(dest), "--base-url", url]) == 0
    assert "downloaded" in capsys.readouterr().out
    assert fetch.sha256_file(dest / r.folder / r.file) == r.sha256
    # a mismatching mirror: exit 2, one line, the file already there is left as it was
    (root / r.folder / r.file).write_bytes(b"bad")
    (dest / r.folder / r.file).write_bytes(b"stale")
    assert cli.main(["data", "fetch", "lid-2021-events", "--dest", str(dest), "--base-url", url]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "mismatch" in err
    assert (dest / r.folder / r.file).read_bytes() == b"stale"
    assert cli.main(["data", "fetch", "nope"]) == 2
    assert cli.main(["data", "list"]) == 0
    assert "lid-2021" in capsys.readouterr().out


def test_cli_fetch_writes_to_twinbench_data_by_default(
    server: tuple[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Without --dest, `data fetch` writes where `data list` looks first ($TWINBENCH_DATA here)."""
    url, root = server
    rec = RECORDINGS["lid-2021-events"]
    if not (DATA_DIR / rec.folder / rec.file).is_file():
        pytest.skip(f"recordings not found at {DATA_DIR}")
    _serve(root, rec.folder, rec.file, (DATA_DIR / rec.folder / rec.file).read_bytes())
    monkeypatch.setenv("TWINBENCH_DATA", str(tmp_path / "mine"))
    monkeypatch.chdir(tmp_path)
    assert cli.main(["data", "fetch", "lid-2021-events", "--base-url", url]) == 0
    assert (tmp_path / "mine" / rec.folder / rec.file).is_file()
    capsys.readouterr()
    assert cli.main(["data", "list"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.strip().startswith("lid-2021-events"))
    assert "present ($TWINBENCH_DATA)]" in line
