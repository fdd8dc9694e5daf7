"""What a new user meets in the first hour: where caches and recordings live, progress in a log,
resuming an interrupted run without ``--out``, and nothing left behind by a killed write."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from twinbench import cli
from twinbench.core import paths
from twinbench.data import recordings as data
from twinbench.output import results

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "src" / "twinbench"
SMALL = 'name = "tiny"\nruns = 2\nseed = 0\nduration_s = 30.0\napproaches = ["PT", "MDTS"]\n'


def _python(code: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    full = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", paths.CACHE_ENV)}
    full.update(env)
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env=full,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )


# --- the compiled-kernel cache -----------------------------------------------------------------


def test_numba_cache_goes_to_the_user_cache_dir_never_the_package(tmp_path: Path) -> None:
    import twinbench

    package = Path(twinbench.__file__).resolve().parent
    before = set(package.rglob("*.nbi")) | set(package.rglob("*.nbc"))
    proc = _python(
        """
        import numba, twinbench
        from twinbench.detectors import base as detectors
        import numpy as np
        print(numba.config.CACHE_DIR)
        detectors.consistency_degree(1.0, 0.1, 1.05, 0.1, 2.0)
        """,
        {paths.CACHE_ENV: str(tmp_path / "cache")},
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[0] == str(tmp_path / "cache" / "numba")
    assert list((tmp_path / "cache" / "numba").rglob("*.nbi")), "the kernel was not cached there"
    after = set(package.rglob("*.nbi")) | set(package.rglob("*.nbc"))
    assert after == before, "numba wrote cache files into the package"


def test_an_explicit_numba_cache_dir_wins(tmp_path: Path) -> None:
    proc = _python(
        "import numba, twinbench; print(numba.config.CACHE_DIR)",
        {"NUMBA_CACHE_DIR": str(tmp_path / "mine"), paths.CACHE_ENV: str(tmp_path / "cache")},
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str(tmp_path / "mine")


def test_a_kernel_numba_cannot_cache_warns_not_crashes(tmp_path: Path) -> None:
    """numba's "cannot cache" warning reads the locator's ``_py_file``: twinbench's own locator has
    it, so a twinbench kernel that uses a dynamic global (a ctypes pointer) warns and still runs."""
    proc = _python(
        """
        import warnings
        import twinbench
        from numba import cfunc, njit
        from numba.core.errors import NumbaWarning

        add_one = cfunc("float64(float64)")(lambda v: v + 1.0)
        fn = add_one.ctypes

        def probe(v):
            return fn(v)

        probe.__module__ = "twinbench.core.paths"  # what twinbench's locator takes over
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            print(njit(cache=True)(probe)(1.0))
        print(any(issubclass(w.category, NumbaWarning) and "Cannot cache" in str(w.message) for w in seen))
        """,
        {paths.CACHE_ENV: str(tmp_path / "cache")},
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["2.0", "True"]


def test_default_cache_dir_follows_xdg(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(paths.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    if sys.platform.startswith("linux"):
        assert paths.user_cache_dir() == tmp_path / "xdg" / "twinbench"
    monkeypatch.setenv(paths.CACHE_ENV, str(tmp_path / "over"))
    assert paths.user_cache_dir() == tmp_path / "over"


# --- where recordings are found ---------------------------------------------------------------


def test_data_search_order(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(paths.DATA_ENV, str(tmp_path / "env"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    order = paths.data_search_dirs()
    assert order[0] == ("$TWINBENCH_DATA", tmp_path / "env")
    assert order[-1][1] == tmp_path / "xdg" / "twinbench" / "incubator"
    # this suite runs from a source checkout: its ../shared/data/incubator is in between
    assert ("source checkout", PACKAGE_DIR.parents[2] / "shared" / "data" / "incubator") in order
    assert paths.default_fetch_dir() == tmp_path / "env"
    monkeypatch.delenv(paths.DATA_ENV)
    assert paths.default_fetch_dir() == tmp_path / "xdg" / "twinbench" / "incubator"


def test_known_path_takes_the_first_folder_that_holds_the_file(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    r = data.RECORDINGS["lid-2021-events"]
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    user = tmp_path / "xdg" / "twinbench" / "incubator" / r.folder
    user.mkdir(parents=True)
    (user / r.file).write_text("x", encoding="utf-8")
    monkeypatch.setenv(paths.DATA_ENV, str(tmp_path / "empty"))
    found = data.known_path("lid-2021-events")
    checkout = PACKAGE_DIR.parents[2] / "shared" / "data" / "incubator" / r.folder / r.file
    assert found == (checkout if checkout.is_file() else user / r.file)
    monkeypatch.setenv(paths.DATA_ENV, str(tmp_path / "env"))
    (tmp_path / "env" / r.folder).mkdir(parents=True)
    (tmp_path / "env" / r.folder / r.file).write_text("y", encoding="utf-8")
    assert data.known_path("lid-2021-events") == tmp_path / "env" / r.folder / r.file


def test_data_list_shows_the_search_order_and_where_each_copy_is(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    r = data.RECORDINGS["lid-2021-events"]
    monkeypatch.setenv(paths.DATA_ENV, str(tmp_path / "env"))
    (tmp_path / "env" / r.folder).mkdir(parents=True)
    (tmp_path / "env" / r.folder / r.file).write_text("not the real bytes", encoding="utf-8")
    assert cli.main(["data", "list"]) == 0
    out = capsys.readouterr().out
    assert f"$TWINBENCH_DATA  {tmp_path / 'env'}" in out
    assert "user data dir" in out
    line = next(x for x in out.splitlines() if x.strip().startswith("lid-2021-events"))
    assert "present ($TWINBENCH_DATA), HASH DIFFERS" in line


# --- progress when stderr is a log file -------------------------------------------------------


def test_progress_in_a_log_is_throttled_lines(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = iter([0.0, 0.0, 1.0, 2.0, 6.0, 7.0, 7.5])
    monkeypatch.setattr(cli.time, "perf_counter", lambda: next(clock))
    p = cli._progress(False)
    assert p is not None and not p.tty  # pytest's captured stderr is not a terminal
    for msg in ("a", "b", "c", "d", "e"):
        p(msg)
    p.done()
    err = capsys.readouterr().err.splitlines()
    # t=0 "a" printed; "b" (1 s), "c" (2 s) held back; "d" at 6 s printed; "e" pending, printed at done
    assert [line.split("] ")[1] for line in err] == ["a", "d", "e"]
    assert err[1].startswith("[    6.0 s]")
    assert cli._progress(True) is None


# --- interrupted runs ------------------------------------------------------------------------


def test_rerun_without_out_resumes_the_interrupted_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(SMALL + '[sweep]\n"mdts.reliability_limit_c" = [0.2, 0.3]\n', encoding="utf-8")
    real = results.write_text

    def interrupted(folder: Path, name: str, text: str) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(results, "write_text", interrupted)
    assert cli.main(["run", "tiny.toml", "--quiet"]) == 130
    stores = list((tmp_path / "results").glob(".tiny-*.tasks"))
    assert len(stores) == 1 and len(list(stores[0].glob("p*.pkl"))) == 2  # both points were done
    assert [p.name for p in (tmp_path / "results").iterdir()] == [stores[0].name]

    monkeypatch.setattr(results, "write_text", real)
    capsys.readouterr()
    assert cli.main(["run", "tiny.toml"]) == 0
    captured = capsys.readouterr()
    target = stores[0].name[1 : -len(".tasks")]
    assert "resuming" in captured.err and target in captured.err
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == [target]  # store gone, no second folder
    assert (tmp_path / "results" / target / "runs.csv").is_file()


def test_leftovers_of_a_killed_write_are_removed_by_the_next_run(tmp_path: Path) -> None:
    from twinbench.core import writes

    dead = tmp_path / ".old.twinbench-scratch-999999999-0123456789ab"  # no such process
    dead.mkdir()
    (dead / writes.SCRATCH_MARKER).write_text("", encoding="utf-8")
    (dead / "switch_errors.csv").write_text("half", encoding="utf-8")
    alive = tmp_path / f".other.twinbench-scratch-{os.getppid()}-0123456789ab"  # a running process: in progress
    alive.mkdir()
    (alive / writes.SCRATCH_MARKER).write_text("", encoding="utf-8")
    users = tmp_path / ".thesis.partial-999999999"  # named like the scratch of earlier versions: the user's
    users.write_text("precious", encoding="utf-8")
    with results.atomic_dir(tmp_path / "new") as scratch:
        results.write_text(scratch, "a.txt", "ok")
    assert not dead.exists()
    assert alive.exists() and users.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([alive.name, users.name, "new"])
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == ["a.txt"]  # the marker is gone


def test_output_checks_create_nothing(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "out"
    assert results.output_dir(target, "x") == target
    assert list(tmp_path.iterdir()) == []


def test_a_recording_with_a_byte_order_mark_loads(tmp_path: Path) -> None:
    head = "time,t1,time_t1,t2,time_t2,t3,time_t3,average_temperature,heater_on,fan_on,execution_interval,elapsed"
    rows = [
        f"{1611326938720290000 + 3_000_000_000 * k},21.3,0,{25 + 0.1 * k:.2f},0,{25.1 + 0.1 * k:.2f},0,25,"
        f"{'True' if k % 4 < 2 else 'False'},False,3,0.1"
        for k in range(12)
    ]
    text = "\n".join([head, *rows]) + "\n"
    plain, bom = tmp_path / "plain.csv", tmp_path / "bom.csv"
    plain.write_text(text, encoding="utf-8")
    bom.write_text("\ufeff" + text, encoding="utf-8")
    a, b = data.load(plain), data.load(bom)
    assert (a.box_c == b.box_c).all() and (a.time_s == b.time_s).all()


def test_events_outside_the_recording_are_warned_not_lost(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    head = "time,t1,time_t1,t2,time_t2,t3,time_t3,average_temperature,heater_on,fan_on,execution_interval,elapsed"
    t0 = 1611326938720290000
    rows = [f"{t0 + 3_000_000_000 * k},21.3,0,25,0,25.1,0,25,False,False,3,0.1" for k in range(12)]
    (tmp_path / "rec.csv").write_text("\n".join([head, *rows]) + "\n", encoding="utf-8")
    rec = data.load(tmp_path / "rec.csv")
    # seconds instead of ns: every event lands in 1970, before the recording
    (tmp_path / "ev.csv").write_text(
        f'time,event\n{t0 // 10**9 + 3},"Lid Opened"\n{t0 // 10**9 + 9},"Lid Closed"\n', encoding="utf-8"
    )
    events = data.load_events(tmp_path / "ev.csv", rec)
    assert len(events.kind) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: ") and "2 of 2 events lie outside" in err[0]
    (tmp_path / "ok.csv").write_text(f'time,event\n{t0 + 3 * 10**9},"Lid Opened"\n', encoding="utf-8")
    data.load_events(tmp_path / "ok.csv", rec)
    assert capsys.readouterr().err == ""


def test_compare_warns_when_folders_are_different_experiments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "a.toml").write_text(SMALL, encoding="utf-8")
    (tmp_path / "b.toml").write_text(SMALL.replace("duration_s = 30.0", "duration_s = 33.0"), encoding="utf-8")
    for n in ("a", "b"):
        assert cli.main(["run", str(tmp_path / f"{n}.toml"), "--out", str(tmp_path / n), "--quiet"]) == 0
    capsys.readouterr()
    assert cli.main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--json", str(tmp_path / "c.json")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different experiments" in err[0]
    assert (tmp_path / "c.json").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_single_file_writes_leave_no_scratch_and_clean_old_ones(tmp_path: Path) -> None:
    from twinbench.core import writes

    stale = tmp_path / ".p.toml.twinbench-scratch-999999999-abcdef012345"
    stale.write_text("half a preset", encoding="utf-8")
    writes.write_new_file(tmp_path / "p.toml", "x = 1\n", "--out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml"]
    with pytest.raises(Exception, match="already exists"):
        writes.write_new_file(tmp_path / "p.toml", "x = 2\n", "--out")
    assert (tmp_path / "p.toml").read_text(encoding="utf-8") == "x = 1\n"


def test_a_failing_disk_is_one_line_not_a_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "tiny.toml").write_text(SMALL, encoding="utf-8")

    def full(folder: Path, name: str, text: str) -> None:
        raise OSError(28, "No space left on device", str(Path(folder) / name))

    monkeypatch.setattr(results, "write_text", full)
    code = cli.main(["run", str(tmp_path / "tiny.toml"), "--out", str(tmp_path / "res"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "No space left on device" in err[0]
    assert not (tmp_path / "res").exists()
    assert not [p for p in tmp_path.iterdir() if ".twinbench-scratch-" in p.name]
