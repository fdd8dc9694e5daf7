"""Bad input, round two (issue 29): files that are not twinbench's, plug-in results, plant physics,
the distributed backend, output paths and concurrency, study inputs.

Every case exits 2 with exactly one line ``error: ...`` on stderr naming what is wrong, no
traceback, and leaves the file system as it was (every file, folder and symbolic link under the
case's folder, by content). Most cases run in-process (``cli.main``, as tests/test_bad_input.py);
the ones that need a second process (the output lock, a process exit from a plug-in) or wait on
the network (the dask backend, loopback only, each bounded by ``--scheduler-timeout``) run as
subprocesses, all started at once (as tests/test_cli.py's ``bad_runs``).

Each case is (id, class, argv, expected text in the error, files, setup). ``{tmp}`` in argv is the
case's folder; ``setup(tmp)`` makes what files cannot (symbolic links).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from subprocess import DEVNULL, PIPE

import pytest

from twinbench import cli
from twinbench.core import writes

SRC = Path(__file__).resolve().parents[1] / "src"
sys.path.insert(0, str(Path(__file__).parent))
from test_bad_input import (  # noqa: E402  (the first round's recordings and checks)
    HEADER,
    T0_NS,
    Case,
    assert_refused,
    check_one_line,
    rec_case,
    recording,
    tree,
    write_files,
)

PLUG = textwrap.dedent(
    '''
    """Plug-ins that return or do the wrong thing (tests/test_bad_input_2.py)."""
    import sys
    import numpy as np
    from twinbench.estimators.base import TickEstimate

    class Est:
        name = "bad"
        uncertainty_aware = True

        def __init__(self, field, value, at_tick=0):
            self.field, self.value, self.at_tick = field, value, at_tick

        def init(self, n):
            return 0

        def step(self, k, y, inputs, dt):
            n = y.shape
            f = dict(x=y.copy(), sigma=np.full(n, 0.2), synced=np.zeros(n, bool), prior_x=np.full(n, np.nan),
                     prior_sigma=np.full(n, np.nan), innovation_var=np.full(n, np.nan))
            if k >= self.at_tick:
                if self.field == "exit":
                    sys.exit(0)
                if self.field == "interrupt":
                    raise KeyboardInterrupt
                f[self.field] = self.value(n)
            return k + 1, TickEstimate(**f)

    def _make(field, value, at_tick=0):
        return lambda scenario: Est(field, value, at_tick)

    nan_x = _make("x", lambda n: np.full(n, np.nan))
    inf_x = _make("x", lambda n: np.full(n, np.inf), at_tick=3)
    nan_sigma = _make("sigma", lambda n: np.full(n, np.nan))
    inf_sigma = _make("sigma", lambda n: np.full(n, np.inf))
    neg_sigma = _make("sigma", lambda n: np.full(n, -0.1), at_tick=2)
    neg_prior_sigma = _make("prior_sigma", lambda n: np.full(n, -1.0))
    neg_innov = _make("innovation_var", lambda n: np.full(n, -1.0))
    inf_innov = _make("innovation_var", lambda n: np.full(n, np.inf))
    complex_x = _make("x", lambda n: np.full(n, 1 + 2j))
    text_x = _make("x", lambda n: np.array(["warm"] * n[0]))
    object_sigma = _make("sigma", lambda n: np.array([object()] * n[0]))
    synced_maybe = _make("synced", lambda n: np.array(["maybe"] * n[0]))
    synced_float = _make("synced", lambda n: np.ones(n))
    synced_nan = _make("synced", lambda n: np.full(n, np.nan))
    exit_step = _make("exit", None)
    interrupt_step = _make("interrupt", None, at_tick=1)

    def exit_factory(scenario):
        sys.exit(0)

    def interrupt_factory(scenario):
        raise KeyboardInterrupt

    class Det:
        def __init__(self, value):
            self.value = value

        def init(self, n):
            return None

        def step(self, state, signals):
            if self.value == "exit":
                sys.exit(3)
            return None, self.value(signals.reading.shape)

    def det_yes():
        return Det(lambda n: np.full(n, "yes"))

    def det_nan():
        return Det(lambda n: np.full(n, np.nan))

    def det_int():
        return Det(lambda n: np.ones(n, dtype=int))

    def det_exit():
        return Det("exit")
    '''
)
EXIT_ON_IMPORT = "import sys\nsys.exit(0)\n"


def exp(approaches: str = '["PT"]', extra: str = "", head: str = "duration_s = 30.0\n") -> str:
    """A small experiment file (2 runs)."""
    return f'name = "tiny"\nruns = 2\nseed = 0\n{head}approaches = {approaches}\n{extra}'


def tank(plant: str, table: str = "", head: str = "") -> str:
    """An experiment file on a tank model with ``table`` under [plant]."""
    return f'name = "t"\nruns = 2\nseed = 0\n{head}approaches = ["MDTS"]\n[plant]\nmodel = "{plant}"\n{table}'


def sawtooth(n: int = 60) -> str:
    """A sawtooth box temperature with the heater held off: nothing identifies the heater."""
    lines = [HEADER]
    for k in range(n):
        t = T0_NS + 3_000_000_000 * k
        box = 25.0 + 0.5 * (k % 10)
        lines.append(f"{t},21.3,{t},{box:.3f},{t},{box + 0.1:.3f},{t},{box + 0.05:.3f},False,False,3,0.1")
    return "\n".join(lines) + "\n"


def _symlink(rel: str, dest: str) -> Callable[[Path], None]:
    def make(tmp: Path) -> None:
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        os.symlink(dest, tmp / rel)

    return make


def _loop(tmp: Path) -> None:
    os.symlink("loop_b", tmp / "loop_a")
    os.symlink("loop_a", tmp / "loop_b")


def _empty_dir_link(tmp: Path) -> None:
    (tmp / "real").mkdir()
    os.symlink("real", tmp / "link")


def _deep_path(tmp: Path) -> str:
    """A path of more than 4096 bytes under ``tmp`` (components of 200 bytes, none created)."""
    parts = ["d" * 200] * (4200 // 201 + 1)
    return str(tmp.joinpath(*parts, "out"))


GOOD = ("good",)
"""A case's ``results``: the valid small 'twinbench run' folder ``good/`` (built once per module)."""
RUN = ("run", "exp.toml", "--quiet", "--out", "out")
PLANTS = ("reproduce", "plants", "--runs", "2", "--fault-runs", "2", "--front-runs", "2", "--quiet")
REC, REC2 = "rec.csv", "rec2.csv"


def plug_case(id_: str, expect: str, name: str) -> Case:
    """``twinbench run`` of a small experiment with the plug-in estimator ``plug_bad:NAME`` (:data:`PLUG`)."""
    return Case(id_, "plug-in", RUN, expect, {"plug_bad.py": PLUG, "exp.toml": exp(f'["plug_bad:{name}"]')})


def detector_case(id_: str, expect: str, name: str) -> Case:
    """``twinbench run`` of a small KF experiment with the plug-in detector ``plug_bad:NAME`` (:data:`PLUG`)."""
    files = {"plug_bad.py": PLUG, "exp.toml": exp('["KF"]', f'detectors = ["plug_bad:{name}"]\n')}
    return Case(id_, "plug-in", RUN, expect, files)


def tank_case(id_: str, expect: str, plant: str, table: str = "", head: str = "") -> Case:
    """``twinbench run`` of a tank experiment (:func:`tank`) with wrong physics."""
    return Case(id_, "plant physics", RUN, expect, {"exp.toml": tank(plant, table, head)})


def dask_case(id_: str, address: str, expect: str) -> Case:
    """``twinbench run --scheduler ADDRESS`` of a small experiment: refused before anything runs."""
    return Case(id_, "distributed", (*RUN, "--scheduler", address), expect, {"exp.toml": exp()})


def out_case(
    id_: str, out: str, expect: str, files: dict[str, str] | None = None, setup: Callable[[Path], None] | None = None
) -> Case:
    """``twinbench run exp.toml --quiet --out OUT`` of a small experiment (and other ``files``, ``setup``)."""
    argv = ("run", "exp.toml", "--quiet", "--out", out)
    return Case(id_, "output path", argv, expect, {"exp.toml": exp(), **(files or {})}, setup=setup)


CASES: list[Case] = [
    # --- files that are not twinbench's: report, scratch look-alikes ------------------------------
    Case(
        "report-user-report-md",
        "not ours",
        ("report", "good"),
        "not written by twinbench report",
        {"good/report.md": "# my notes\n\nprecious\n"},
        results=GOOD,
    ),
    Case(
        "report-user-figures",
        "not ours",
        ("report", "good"),
        "not drawn by twinbench report",
        {"good/figures/mine.png": "not a png\n"},
        results=GOOD,
    ),
    Case(
        "report-md-symlink",
        "not ours",
        ("report", "good"),
        "report.md",
        {"notes.md": "precious\n"},
        setup=_symlink("good/report.md", "../notes.md"),
        results=GOOD,
    ),
    Case(
        "report-figures-file",
        "not ours",
        ("report", "good"),
        "figures",
        {"good/figures": "a file, not a folder\n"},
        results=GOOD,
    ),
    Case(
        "scratch-user-partial-kept",
        "not ours",
        RUN,
        "runs",
        {
            ".thesis.partial-999999": "my thesis\n",
            ".out.partial-999999/x.txt": "mine\n",
            "exp.toml": exp(head="duration_s = 1e9\n"),
        },
    ),
    Case(
        "scratch-lookalike-kept",
        "not ours",
        RUN,
        "runs",
        {
            ".out.twinbench-scratch-999999-0123456789ab/notes.txt": "no marker: not a scratch folder\n",
            "exp.toml": exp(head="duration_s = 1e9\n"),
        },
    ),
    # --- plug-in results -----------------------------------------------------------------------------
    plug_case("plugin-nan-x", "step's x is NaN (run 0) at tick 0", "nan_x"),
    plug_case("plugin-inf-x", "step's x is infinite (run 0) at tick 3", "inf_x"),
    plug_case("plugin-nan-sigma", "step's sigma is NaN", "nan_sigma"),
    plug_case("plugin-inf-sigma", "step's sigma is infinite", "inf_sigma"),
    plug_case("plugin-negative-sigma", "sigma is negative (-0.1, must be >= 0) at tick 2", "neg_sigma"),
    plug_case("plugin-negative-prior-sigma", "prior_sigma is negative", "neg_prior_sigma"),
    plug_case("plugin-negative-innovation", "innovation_var is negative", "neg_innov"),
    plug_case("plugin-inf-innovation", "innovation_var is infinite", "inf_innov"),
    plug_case("plugin-complex-x", "x must be real numbers, got complex128", "complex_x"),
    plug_case("plugin-text-x", "x must be real numbers", "text_x"),
    plug_case("plugin-object-sigma", "sigma must be real numbers, got object", "object_sigma"),
    plug_case("plugin-synced-maybe", "synced must be booleans", "synced_maybe"),
    plug_case("plugin-synced-float", "synced must be booleans, got float64", "synced_float"),
    plug_case("plugin-synced-nan", "synced must be booleans", "synced_nan"),
    plug_case("plugin-step-exit", "step raised SystemExit", "exit_step"),
    plug_case("plugin-step-interrupt", "step raised KeyboardInterrupt", "interrupt_step"),
    plug_case("plugin-factory-exit", "factory raised SystemExit", "exit_factory"),
    plug_case("plugin-factory-interrupt", "factory raised KeyboardInterrupt", "interrupt_factory"),
    Case(
        "plugin-import-exit",
        "plug-in",
        RUN,
        "cannot import module 'plug_exit'",
        {"plug_exit.py": EXIT_ON_IMPORT, "exp.toml": exp('["plug_exit:make"]')},
    ),
    detector_case("detector-alarm-yes", "alarm must be booleans, got <U3 values ('yes'", "det_yes"),
    detector_case("detector-alarm-nan", "alarm must be booleans, got float64 values ('nan'", "det_nan"),
    detector_case("detector-alarm-int", "alarm must be booleans, got int", "det_int"),
    detector_case("detector-step-exit", "step raised SystemExit: 3 (at tick 0)", "det_exit"),
    # --- plant physics ---------------------------------------------------------------------------------
    tank_case("tank-area-zero", "area_m2 truth = 0.0", "water-tank", "[plant.truth]\narea_m2 = 0.0\n"),
    tank_case("tank-area-negative", "> 0 m²", "water-tank", "[plant.twin]\narea_m2 = -1.0\n"),
    tank_case("tank-drain-negative", "drain_r", "water-tank", "[plant.truth]\ndrain_r = -9.0\n"),
    tank_case("tank-pipe-area-zero", "pipe_area_m2", "three-tank", "[plant.truth]\npipe_area_m2 = 0.0\n"),
    tank_case("tank-coefficient-negative", "a12 twin = -0.5", "three-tank", "[plant.twin]\na12 = -0.5\n"),
    tank_case("tank-level-negative", "truth_x0 of level = -1.0", "water-tank", "[plant.truth_initial]\nlevel = -1.0\n"),
    tank_case("tank-level-huge", "level", "water-tank", "[plant.twin_initial]\nlevel = 1e300\n"),
    tank_case("tank-level-above-height", "h2 = 0.7", "three-tank", "[plant.truth_initial]\nh2 = 0.7\n"),
    tank_case(
        "tank-initial-sigma-negative",
        "twin_x0_sigma of level",
        "water-tank",
        "[plant.twin_initial_sigma]\nlevel = -0.01\n",
    ),
    tank_case("tank-param-sigma-negative", "twin_sigma", "water-tank", "[plant.twin_sigma]\narea_m2 = -0.01\n"),
    tank_case("tank-duration-inf", "duration_s must be a finite number", "water-tank", head="duration_s = inf\n"),
    tank_case("tank-duration-huge", "duration_s", "three-tank", head="duration_s = 1e300\n"),
    tank_case("tank-shorter-than-period", "shorter than one control period", "water-tank", head="duration_s = 0.05\n"),
    tank_case("tank-step-above-period", "longer than the control period", "water-tank", "solver_step_s = 0.5\n"),
    Case(
        "incubator-shorter-than-period",
        "plant physics",
        RUN,
        "shorter than one control period",
        {"exp.toml": exp(head="duration_s = 1.0\n")},
    ),
    Case(
        "plants-shorter-than-period",
        "plant physics",
        (*PLANTS, "--plants", "water-tank", "--duration", "0.05", "--out", "o"),
        "shorter than one control period",
    ),
    # --- the dask backend: addresses refused before anything is read or computed -----------------
    dask_case("dask-empty", "", "empty address"),
    dask_case("dask-inproc", "inproc://127.0.0.1/1/1", "in-process scheduler"),
    dask_case("dask-tls", "tls://127.0.0.1:8786", "TLS"),
    dask_case("dask-ucx", "ucx://127.0.0.1:8786", "UCX"),
    dask_case("dask-http", "http://127.0.0.1:8787/status", "web address"),
    dask_case("dask-no-port", "tcp://127.0.0.1", "tcp://HOST:PORT"),
    # --- output paths ---------------------------------------------------------------------------------------
    out_case("out-dangling-symlink", "gone", "dangling symbolic link", setup=_symlink("gone", "nowhere")),
    out_case("out-symlink-loop", "loop_a/x", "loop_a", setup=_loop),
    out_case("out-symlink-to-empty", "link", "symbolic link", setup=_empty_dir_link),
    out_case("out-dot", ".", "'.'"),
    out_case("out-empty", "", "--out"),
    out_case("out-dotdot", "sub/..", "existing folder", files={"sub/keep.txt": "x\n"}),
    out_case("out-long-component", "x" * 260 + "/out", "260 bytes"),
    out_case("out-4096-bytes", "{deep}", "bytes long"),
    Case("plants-out-dot", "output path", (*PLANTS, "--plants", "water-tank", "--out", "."), "'.'"),
    Case(
        "replay-out-dangling",
        "output path",
        ("replay", REC, "--quiet", "--out", "gone"),
        "dangling",
        {REC: recording()},
        setup=_symlink("gone", "nowhere"),
    ),
    rec_case("calibrate-out-long-name", "output path", ("calibrate", REC, "--out", "p" * 300 + ".toml"), "305 bytes"),
    rec_case("calibrate-out-dot", "output path", ("calibrate", REC, "--out", "."), "'.'"),
    Case(
        "compare-json-in-loop",
        "output path",
        ("compare", "good", "--json", "loop_a/x.json"),
        "loop_a",
        setup=_loop,
        results=GOOD,
    ),
    # --- study inputs -----------------------------------------------------------------------------------
    rec_case(
        "calibrate-kalman-constant",
        "study input",
        ("calibrate", REC, "--method", "kalman"),
        "not identifiable",
        rec=recording(constant=True),
    ),
    rec_case(
        "calibrate-kalman-sawtooth",
        "study input",
        ("calibrate", REC, "--method", "kalman"),
        "heater is off throughout",
        rec=sawtooth(),
    ),
    rec_case("calibrate-sawtooth", "study input", ("calibrate", REC), "not identifiable", rec=sawtooth()),
    rec_case("calibrate-same-file-twice", "study input", ("calibrate", REC, REC), "the same recording"),
    rec_case(
        "calibrate-kalman-same-twice",
        "study input",
        ("calibrate", REC, REC2, "--method", "kalman"),
        "the same recording",
        files={REC2: recording()},
    ),
    Case("plants-duplicate", "study input", (*PLANTS, "--plants", "water-tank,water-tank"), "water-tank listed twice"),
    Case(
        "plants-duplicate-incubator",
        "study input",
        (*PLANTS, "--plants", "incubator,three-tank,incubator"),
        "incubator listed twice",
    ),
    Case("plants-huge-duration", "study input", (*PLANTS, "--plants", "water-tank", "--duration", "1e9"), "memory"),
    rec_case(
        "calibrate-box-columns-twice", "study input", ("calibrate", REC, "--box-columns", "t2,t2"), "t2 listed twice"
    ),
    rec_case("calibrate-horizons-twice", "study input", ("calibrate", REC, "--horizons", "1,1"), "listed twice"),
]


def _prepare(case: Case, tmp: Path, good: Path | None) -> list[str]:
    import shutil

    write_files(tmp, case.files)
    if case.results:
        assert good is not None
        shutil.copytree(good, tmp / "good", dirs_exist_ok=True)
    if case.setup is not None:
        case.setup(tmp)
    return [a.replace("{tmp}", str(tmp)).replace("{deep}", _deep_path(tmp)) for a in case.argv]


@pytest.fixture(scope="module")
def good_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small valid 'twinbench run' folder (PT, 2 runs of 30 s)."""
    base = tmp_path_factory.mktemp("good")
    (base / "exp.toml").write_text(exp(), encoding="utf-8")
    assert cli.main(["run", str(base / "exp.toml"), "--out", str(base / "good"), "--quiet"]) == 0
    return base / "good"


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_2(
    case: Case,
    case_dir: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    request: pytest.FixtureRequest,
) -> None:
    monkeypatch.syspath_prepend(str(case_dir))
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    for mod in ("plug_bad", "plug_exit"):
        monkeypatch.delitem(sys.modules, mod, raising=False)
    good = request.getfixturevalue("good_folder") if case.results else None
    assert_refused(_prepare(case, case_dir, good), case_dir, capsys, case.expect)


# --- subprocess cases: a second process, a real process exit, the network ------------------------------


def _silent_port() -> Iterator[int]:
    """A loopback port that accepts connections and never answers (not a dask scheduler)."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    conns: list[socket.socket] = []
    stop = threading.Event()

    def serve() -> None:
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                conns.append(srv.accept()[0])
            except OSError:
                pass

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        yield srv.getsockname()[1]
    finally:
        stop.set()
        t.join(2)
        for c in conns:
            c.close()
        srv.close()


SCHEDULER = textwrap.dedent(
    """
    import asyncio, sys
    from distributed import Scheduler

    async def main():
        async with Scheduler(host="127.0.0.1", port=0, dashboard_address=None) as s:
            print(s.address, flush=True)
            await asyncio.sleep(float(sys.argv[1]))

    asyncio.run(main())
    """
)
"""A dask scheduler on loopback with no workers, for a bounded time."""

SUB_CASES: dict[str, tuple[str, tuple[str, ...], str]] = {
    # id: (class, scheduler address or a marker, expected text)
    "dask-refused": (
        "distributed",
        ("--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "2"),
        "tcp://127.0.0.1:9",
    ),
    "dask-silent-port": (
        "distributed",
        ("--scheduler", "{silent}", "--scheduler-timeout", "2"),
        "no dask scheduler answered",
    ),
    "dask-no-workers": ("distributed", ("--scheduler", "{scheduler}", "--scheduler-timeout", "8"), "has no workers"),
    "out-locked": ("concurrency", ("--out", "locked"), "another twinbench run is writing it"),
    "plugin-exit-process": ("plug-in", ("--plugin-exit",), "factory raised SystemExit"),
}


@pytest.fixture(scope="module")
def sub_runs(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[dict[str, tuple[Path, dict[str, str], int, str, str]]]:
    """Every subprocess case, started at once, then collected (each bounded in time)."""
    sched = subprocess.Popen(
        [sys.executable, "-c", SCHEDULER, "60"], stdout=PIPE, stderr=DEVNULL, stdin=DEVNULL, text=True
    )
    silent = _silent_port()
    port = next(silent)
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": str(SRC)}
    procs: dict[str, tuple[Path, dict[str, str], subprocess.Popen[str]]] = {}
    try:
        address = ""
        held = None
        order = [c for c in SUB_CASES if c != "dask-no-workers"] + ["dask-no-workers"]  # the scheduler starts meanwhile
        for case in order:
            extra = SUB_CASES[case][1]
            if case == "dask-no-workers":
                assert sched.stdout is not None
                deadline = time.monotonic() + 60
                while not address.startswith("tcp://") and time.monotonic() < deadline:
                    address = sched.stdout.readline().strip()
                assert address.startswith("tcp://127.0.0.1:"), address
            cwd = tmp_path_factory.mktemp(case)
            (cwd / "exp.toml").write_text(exp(), encoding="utf-8")
            args = [a.replace("{silent}", f"tcp://127.0.0.1:{port}").replace("{scheduler}", address) for a in extra]
            if case == "out-locked":  # this process holds the lock a first run would hold
                held = writes.lock_output((cwd / "locked").absolute())
                assert held is not None
            if case == "plugin-exit-process":
                (cwd / "plug_bad.py").write_text(PLUG, encoding="utf-8")
                (cwd / "exp.toml").write_text(exp('["plug_bad:exit_factory"]'), encoding="utf-8")
                args = []
            cmd = [sys.executable, "-m", "twinbench", "run", "exp.toml", "--quiet", *args]
            if "--out" not in args:
                cmd += ["--out", "out"]
            sub_env = {**env, "PYTHONPATH": f"{cwd}{os.pathsep}{SRC}"}
            before = tree(cwd)
            proc = subprocess.Popen(cmd, cwd=cwd, env=sub_env, stdout=PIPE, stderr=PIPE, stdin=DEVNULL, text=True)
            procs[case] = (cwd, before, proc)
        done = {}
        for case, (cwd, before, p) in procs.items():
            out, err = p.communicate(timeout=120)
            done[case] = (cwd, before, p.returncode, out, err)
        writes.release_locks()
        yield done
    finally:
        for _, _, p in procs.values():
            if p.poll() is None:
                p.kill()
        sched.kill()
        sched.wait(10)
        next(silent, None)


@pytest.mark.parametrize("case", sorted(SUB_CASES))
def test_bad_input_2_subprocess(case: str, sub_runs: dict[str, tuple[Path, dict[str, str], int, str, str]]) -> None:
    cwd, before, code, out, err = sub_runs[case]
    check_one_line(code, out, err, SUB_CASES[case][2])
    assert tree(cwd) == before, "the file system changed"


# --- the rules behind the cases ----------------------------------------------------------------------------


def test_cleanup_removes_only_twinbench_scratch(tmp_path: Path) -> None:
    """A dead process's scratch (marker inside, or a scratch file) is removed; look-alikes stay."""
    dead = 999_999_999
    ours_dir = tmp_path / f".out.twinbench-scratch-{dead}-0123456789ab"
    ours_dir.mkdir()
    (ours_dir / writes.SCRATCH_MARKER).write_text("x")
    ours_file = tmp_path / f".p.toml.twinbench-scratch-{dead}-abcdef012345"
    ours_file.write_text("x")
    alive = tmp_path / f".q.twinbench-scratch-{os.getpid()}-abcdef012345"
    alive.write_text("x")
    keep = [
        tmp_path / f".thesis.partial-{dead}",
        tmp_path / f".nomarker.twinbench-scratch-{dead}-0123456789ab",
        tmp_path / f".short.twinbench-scratch-{dead}-0123",
    ]
    keep[0].write_text("mine")
    keep[1].mkdir()
    keep[2].write_text("mine")
    removed = writes.clean_leftovers(tmp_path)
    assert sorted(removed) == sorted([ours_dir, ours_file])
    assert all(p.exists() for p in [*keep, alive])
    assert writes.SCRATCH.fullmatch(writes.partial_name(tmp_path / "x").name)


def test_report_replaces_its_own_report(good_folder: Path, tmp_path: Path) -> None:
    """``report`` twice: the second replaces the first (its marker line), figures/ included."""
    import shutil

    folder = tmp_path / "good"
    shutil.copytree(good_folder, folder)
    assert cli.main(["report", str(folder)]) == 0
    first = (folder / "report.md").read_text(encoding="utf-8")
    assert first.startswith("# Results: good") and first.splitlines()[-1].startswith("<!-- written by twinbench report")
    assert cli.main(["report", str(folder)]) == 0
    assert (folder / "report.md").read_text(encoding="utf-8") == first
    assert not [p for p in folder.iterdir() if writes.SCRATCH.fullmatch(p.name)]


def test_default_folders_differ_within_a_second(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """While one process holds results/KIND-STAMP (its lock), another picks a different default name
    (KIND-STAMP-2 in the same second) and cannot take the first one's lock."""
    from twinbench.output import results

    monkeypatch.chdir(tmp_path)
    first = results.default_out_dir("x")  # takes the lock of its name
    child = textwrap.dedent(
        f"""
        from pathlib import Path
        from twinbench.core import writes
        from twinbench.core.errors import TwinbenchError
        from twinbench.output import results
        print(results.default_out_dir("x"))
        try:
            writes.lock_output(Path({str(first.absolute())!r}))
        except TwinbenchError as exc:
            print(exc)
        """
    )
    try:
        proc = subprocess.run(
            [sys.executable, "-c", child],
            cwd=tmp_path,
            env={**os.environ, "PYTHONPATH": str(SRC)},
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        writes.release_locks()
    name, message = proc.stdout.strip().splitlines()
    assert Path(name) != first
    if Path(name).name.startswith(first.name):
        assert Path(name).name == f"{first.name}-2"
    assert "another twinbench run is writing it" in message
    assert not (tmp_path / "results").exists()  # choosing a name creates nothing


def test_events_text_contradicting_code_warns(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from twinbench.data import recordings

    (tmp_path / REC).write_text(recording(), encoding="utf-8")
    t = T0_NS + 30_000_000_000
    (tmp_path / "ev.csv").write_text(
        f"time,event,code\n{t},Lid Closed,lid_open\n{t + 9_000_000_000},Lid Closed,lid_close\n", encoding="utf-8"
    )
    rec = recordings.load(tmp_path / REC)
    ev = recordings.load_events(tmp_path / "ev.csv", rec)
    assert ev.kind == ("open", "close")
    err = capsys.readouterr().err
    assert "contradicts the code in row 1" in err and err.count("warning:") == 1


def test_cases_cover_every_class() -> None:
    kinds = {c.kind for c in CASES} | {k for k, _, _ in SUB_CASES.values()}
    assert kinds == {"not ours", "plug-in", "plant physics", "distributed", "output path", "concurrency", "study input"}
    assert len(CASES) + len(SUB_CASES) >= 40
    assert len({c.id for c in CASES} | set(SUB_CASES)) == len(CASES) + len(SUB_CASES)
