"""Bad input across the CLI: every case exits 2 with one line naming what is wrong, no traceback,
and leaves the file system as it was (apart from what the command was asked to write, which for a
refused command is nothing).

Each case is (id, class, files to create, argv, expected text in the error). ``{tmp}`` in argv and
file contents is the case's working folder. The class labels group the cases in the issue note:
output paths, resources, user files (experiments, presets, recordings, events), results folders
read back, names and numbers on the command line, and overwrites.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from twinbench import cli

HEADER = "time,t1,time_t1,t2,time_t2,t3,time_t3,average_temperature,heater_on,fan_on,execution_interval,elapsed"
T0_NS = 1611326938720290000


def recording(
    n: int = 60,
    cell: str | None = None,
    every_cell: str | None = None,
    bom: bool = False,
    backwards_at: int | None = None,
    constant: bool = False,
) -> str:
    """A small recording in the 2021 layout (ns clock, 3 s period); options break it on purpose."""
    lines = [HEADER]
    t_box = 25.0
    for k in range(n):
        on = (k // 10) % 2 == 0 and not constant
        t_box += (0.4 if on else -0.2) if not constant else 0.0
        t = T0_NS + 3_000_000_000 * (k if backwards_at is None or k != backwards_at else k - 3)
        cells = [
            str(t),
            "21.3",
            str(t),
            f"{t_box:.3f}",
            str(t),
            f"{t_box + 0.1:.3f}",
            str(t),
            f"{t_box + 0.05:.3f}",
            "True" if on else "False",
            "False",
            "3",
            "0.1",
        ]
        if every_cell is not None:
            cells[1] = cells[3] = cells[5] = every_cell
        if cell is not None and k == n // 2:
            cells[3] = cell
        lines.append(",".join(cells))
    text = "\n".join(lines) + "\n"
    return ("\ufeff" + text) if bom else text


EXPERIMENT = """name = "tiny"
runs = 2
seed = 0
duration_s = 30.0
approaches = ["PT", "MDTS"]
"""


def experiment(extra: str = "", name: str = "tiny", approaches: str = '["PT", "MDTS"]') -> str:
    text = EXPERIMENT.replace('name = "tiny"', f"name = {json.dumps(name)}")
    return text.replace('["PT", "MDTS"]', approaches) + extra


def preset_text() -> str:
    from twinbench.system import plants

    return plants.dump_preset_file(plants.paper())


@dataclass(frozen=True)
class Case:
    id: str
    kind: str
    argv: tuple[str, ...]
    expect: str
    files: dict[str, str] = field(default_factory=dict)
    results: tuple[str, ...] = ()
    """Names of valid small results folders to copy in (built once per module)."""
    setup: Callable[[Path], None] | None = None
    """Makes in the case's folder what ``files`` cannot (symbolic links)."""


def _preset_with(line_from: str, line_to: str) -> str:
    text = preset_text()
    assert line_from in text
    return text.replace(line_from, line_to)


REC = "rec.csv"
RUN = ("run", "exp.toml", "--quiet")
TAKEN = {"taken.txt": "mine\n"}
"""A file of the user's where a command is told to write a folder (or under it)."""


def run_case(
    id_: str, kind: str, expect: str, toml: str, more: tuple[str, ...] = (), files: dict[str, str] | None = None
) -> Case:
    """``twinbench run exp.toml --quiet MORE`` on the experiment text ``toml`` (and other ``files``)."""
    return Case(id_, kind, (*RUN, *more), expect, {"exp.toml": toml, **(files or {})})


def rec_case(
    id_: str, kind: str, argv: tuple[str, ...], expect: str, rec: str | None = None, files: dict[str, str] | None = None
) -> Case:
    """A case on the recording :data:`REC`: ``rec`` (default: a valid :func:`recording`), and other ``files``."""
    return Case(id_, kind, argv, expect, {REC: recording() if rec is None else rec, **(files or {})})


def events_case(id_: str, expect: str, events: str) -> Case:
    """``twinbench replay rec.csv --events ev.csv --quiet`` on a valid recording and the events text ``events``."""
    return rec_case(
        id_, "user file", ("replay", REC, "--events", "ev.csv", "--quiet"), expect, files={"ev.csv": events}
    )


def preset_case(id_: str, expect: str, line_from: str, line_to: str) -> Case:
    """``twinbench reproduce paper --preset p.toml`` on the paper's preset file with one line changed."""
    return Case(
        id_,
        "user file",
        ("reproduce", "paper", "--preset", "p.toml"),
        expect,
        {"p.toml": _preset_with(line_from, line_to)},
    )


CASES: list[Case] = [
    # --- experiment files (run) -----------------------------------------------------------
    Case("run-missing-file", "user file", ("run", "nope.toml"), "no such experiment file"),
    run_case("run-invalid-toml", "user file", "not valid TOML", "name = \n"),
    run_case("run-unknown-key", "user file", "colour", experiment("colour = 1\n")),
    run_case("run-runs-zero", "user file", "runs", experiment().replace("runs = 2", "runs = 0")),
    run_case("run-name-dotdot", "output path", "name", experiment(name="../escape")),
    run_case("run-name-slash", "output path", "name", experiment(name="a/b")),
    run_case("run-name-too-long", "output path", "name", experiment(name="x" * 300)),
    run_case("run-name-empty", "output path", "name", experiment(name="")),
    run_case("run-name-hidden", "output path", "name", experiment(name=".hidden")),
    run_case(
        "run-sweep-faults-empty",
        "user file",
        "faults",
        experiment('faults = []\n[sweep]\n"faults.0.g_box_factor" = [1.5, 2.0]\n'),
    ),
    run_case(
        "run-sweep-fault-key-absent",
        "user file",
        "faults.0.bias_c",
        experiment(
            '[[faults]]\nkind = "insulation_loss"\nstart_s = 10.0\ng_box_factor = 2.0\n'
            '[sweep]\n"faults.0.bias_c" = [0.5]\n'
        ),
    ),
    run_case(
        "run-fault-after-end",
        "silent nonsense",
        "start_s",
        experiment('[[faults]]\nkind = "insulation_loss"\nstart_s = 600.0\ng_box_factor = 2.0\n'),
    ),
    run_case("run-half-width-huge", "overflow", "half_width_c", experiment("[sensor]\nhalf_width_c = 1e300\n")),
    run_case("run-half-width-negative", "user file", "half_width_c", experiment("[sensor]\nhalf_width_c = -1.0\n")),
    run_case("run-unknown-approach", "user file", "FOO", experiment(approaches='["PT", "FOO"]')),
    run_case("run-no-approaches", "user file", "approaches", experiment(approaches="[]")),
    run_case("run-confidence", "user file", "confidence", experiment("[controller]\nconfidence = 1.5\n")),
    run_case("run-limit-zero", "user file", "reliability_limit_c", experiment("[mdts]\nreliability_limit_c = 0.0\n")),
    run_case("run-sweep-unknown", "user file", "not sweepable", experiment('[sweep]\n"plant.colour" = [1.0]\n')),
    run_case("run-sweep-empty", "user file", "non-empty", experiment('[sweep]\n"mdts.reliability_limit_c" = []\n')),
    run_case(
        "run-detector-no-model",
        "user file",
        "detector",
        experiment('detectors = ["consistency"]\n', approaches='["PT"]'),
    ),
    run_case("run-missing-preset-file", "user file", "nope.toml", experiment('[plant]\npreset = "nope.toml"\n')),
    run_case("run-n-sensors-fraction", "user file", "whole", experiment('[sweep]\n"sensor.n_sensors" = [1.5]\n')),
    run_case("run-sensor-nan", "user file", "nan", experiment("[sensor]\nhalf_width_c = nan\n")),
    # --- resources -------------------------------------------------------------------------
    run_case("run-runs-huge", "resources", "memory", experiment().replace("runs = 2", "runs = 1000000000000")),
    run_case(
        "run-duration-huge", "resources", "memory", experiment().replace("duration_s = 30.0", "duration_s = 1e12")
    ),
    run_case("run-solver-step-tiny", "resources", "solver_step_s", experiment("[plant]\nsolver_step_s = 1e-9\n")),
    Case("paper-runs-huge", "resources", ("reproduce", "paper", "--runs", "1000000000000", "--quiet"), "memory"),
    Case("paper-duration-huge", "resources", ("reproduce", "paper", "--duration", "1e12", "--quiet"), "memory"),
    Case("tradeoff-runs-huge", "resources", ("reproduce", "tradeoff", "--runs", "1000000000", "--quiet"), "memory"),
    Case(
        "uncertainty-samples-huge",
        "resources",
        ("reproduce", "uncertainty", "--samples", "1000000000000", "--quiet"),
        "memory",
    ),
    # --- output paths ----------------------------------------------------------------------
    run_case("run-out-is-file", "output path", "not a folder", experiment(), ("--out", "taken.txt"), TAKEN),
    run_case(
        "run-out-not-empty", "output path", "not empty", experiment(), ("--out", "full"), {"full/keep.txt": "mine\n"}
    ),
    run_case("run-out-under-file", "output path", "taken.txt", experiment(), ("--out", "taken.txt/sub"), TAKEN),
    run_case("run-out-unwritable", "output path", "/proc", experiment(), ("--out", "/proc/twinbench-out")),
    Case(
        "paper-out-is-file",
        "output path",
        ("reproduce", "paper", "--out", "taken.txt", "--quiet"),
        "not a folder",
        TAKEN,
    ),
    Case(
        "paper-out-unwritable",
        "output path",
        ("reproduce", "paper", "--out", "/proc/twinbench-out", "--quiet"),
        "/proc",
    ),
    Case(
        "failure-out-not-empty",
        "output path",
        ("reproduce", "failure", "--out", "full", "--quiet"),
        "not empty",
        {"full/keep.txt": "mine\n"},
    ),
    Case(
        "uncertainty-out-under-file",
        "output path",
        ("reproduce", "uncertainty", "--out", "taken.txt/x", "--quiet"),
        "taken.txt",
        TAKEN,
    ),
    Case(
        "tradeoff-out-is-file",
        "output path",
        ("reproduce", "tradeoff", "--out", "taken.txt", "--quiet"),
        "not a folder",
        TAKEN,
    ),
    rec_case(
        "replay-out-is-file",
        "output path",
        ("replay", REC, "--out", "taken.txt", "--quiet"),
        "not a folder",
        files=TAKEN,
    ),
    rec_case(
        "replay-out-unwritable", "output path", ("replay", REC, "--out", "/proc/twinbench-out", "--quiet"), "/proc"
    ),
    rec_case(
        "calibrate-out-exists",
        "overwrite",
        ("calibrate", REC, "--out", "taken.toml"),
        "already exists",
        files={"taken.toml": "mine\n"},
    ),
    rec_case(
        "calibrate-out-under-file",
        "output path",
        ("calibrate", REC, "--out", "taken.txt/p.toml"),
        "taken.txt",
        files=TAKEN,
    ),
    # --- command-line names and numbers ----------------------------------------------------
    run_case("run-workers-zero", "command line", "workers", experiment(), ("--workers", "0")),
    run_case(
        "run-workers-and-scheduler",
        "command line",
        "exclude",
        experiment(),
        ("--workers", "2", "--scheduler", "tcp://127.0.0.1:1"),
    ),
    run_case("run-runs-text", "command line", "runs", experiment(), ("--runs", "abc")),
    run_case("run-task-runs-zero", "command line", "task-runs", experiment(), ("--task-runs", "0")),
    Case("paper-runs-zero", "command line", ("reproduce", "paper", "--runs", "0"), "runs"),
    Case("paper-unknown-approach", "command line", ("reproduce", "paper", "--approaches", "FOO"), "FOO"),
    Case("paper-unknown-preset", "command line", ("reproduce", "paper", "--preset", "nope"), "nope"),
    Case("paper-duration-negative", "command line", ("reproduce", "paper", "--duration", "-5"), "-5"),
    Case("uncertainty-samples-one", "command line", ("reproduce", "uncertainty", "--samples", "1"), "samples"),
    Case("tradeoff-semantics", "command line", ("reproduce", "tradeoff", "--semantics", "foo"), "foo"),
    rec_case("replay-unknown-approach", "command line", ("replay", REC, "--approaches", "FOO"), "FOO"),
    rec_case("replay-unknown-preset", "command line", ("replay", REC, "--preset", "nope"), "nope"),
    rec_case("calibrate-unknown-start", "command line", ("calibrate", REC, "--start", "nope"), "nope"),
    rec_case("calibrate-check-spec", "command line", ("calibrate", REC, "--check", "a,b,c"), "a,b,c"),
    rec_case("calibrate-horizons-zero", "command line", ("calibrate", REC, "--horizons", "0"), "horizons"),
    Case("data-fetch-unknown", "command line", ("data", "fetch", "nope", "--dest", "d"), "nope"),
    Case("unknown-command", "command line", ("frobnicate",), "frobnicate"),
    # --- preset files ----------------------------------------------------------------------
    Case(
        "preset-upper-inf",
        "user file",
        ("reproduce", "paper", "--preset", "p.toml", "--runs", "1", "--quiet"),
        "p.toml",
        {"p.toml": _preset_with("upper_c = 55.0", "upper_c = inf")},
    ),
    preset_case("preset-missing-key", "lower_c", "lower_c = 35.0\n", ""),
    Case(
        "preset-unknown-key",
        "user file",
        ("reproduce", "paper", "--preset", "p.toml"),
        "colour",
        {"p.toml": "colour = 1\n" + preset_text()},
    ),
    preset_case("preset-negative-sigma", "g_box_w_per_k", "g_box_w_per_k = 0.015", "g_box_w_per_k = -0.015"),
    preset_case("preset-nan", "t_room_c", "t_room_c = 21.0", "t_room_c = nan"),
    preset_case("preset-huge-step", "solver_step_s", "solver_step_s = 0.001", "solver_step_s = 1e-12"),
    # --- recordings and events (replay, calibrate) -----------------------------------------
    Case("replay-missing-recording", "user file", ("replay", "nope.csv"), "nope.csv"),
    rec_case("replay-one-row", "silent nonsense", ("replay", REC, "--quiet"), "rows", rec=recording(n=1)),
    rec_case("replay-huge-cell", "overflow", ("replay", REC, "--quiet"), "t2", rec=recording(cell="1e300")),
    rec_case("replay-all-cells-huge", "overflow", ("replay", REC, "--quiet"), "t1", rec=recording(every_cell="1e300")),
    rec_case("replay-text-cell", "user file", ("replay", REC, "--quiet"), "t2", rec=recording(cell="warm")),
    rec_case("replay-nan-cell", "user file", ("replay", REC, "--quiet"), "t2", rec=recording(cell="nan")),
    rec_case(
        "replay-missing-column",
        "user file",
        ("replay", REC, "--quiet"),
        "heater_on",
        rec=recording().replace("heater_on", "heater"),
    ),
    rec_case(
        "replay-time-backwards", "user file", ("replay", REC, "--quiet"), "backwards", rec=recording(backwards_at=30)
    ),
    events_case("replay-empty-events", "ev.csv", ""),
    events_case("replay-events-bad-order", "expected open", f'time,event\n{T0_NS + 30_000_000_000},"Lid Closed"\n'),
    events_case("replay-events-bad-time", "ev.csv", 'time,event\nsoon,"Lid Opened"\n'),
    rec_case("calibrate-unidentifiable", "overflow", ("calibrate", REC), REC, rec=recording(constant=True)),
    rec_case("calibrate-huge-cell", "overflow", ("calibrate", REC), "t2", rec=recording(cell="1e300")),
    rec_case("calibrate-empty-file", "user file", ("calibrate", REC), "empty", rec=""),
    rec_case("calibrate-header-only", "user file", ("calibrate", REC), "no data rows", rec=HEADER + "\n"),
    # --- results folders read back (compare, report) ----------------------------------------
    Case("compare-missing-folder", "results read back", ("compare", "nope"), "nope"),
    Case("compare-no-runs-csv", "results read back", ("compare", "empty"), "runs.csv", {"empty/x.txt": "x\n"}),
    Case("compare-truncated-runs", "results read back", ("compare", "trunc"), "runs.csv", results=("trunc",)),
    Case("compare-bad-header", "results read back", ("compare", "badhead"), "runs.csv", results=("badhead",)),
    Case(
        "compare-json-exists",
        "overwrite",
        ("compare", "good", "--json", "existing.txt"),
        "existing.txt",
        {"existing.txt": "precious\n"},
        results=("good",),
    ),
    Case(
        "compare-no-common-runs", "results read back", ("compare", "good", "other"), "common", results=("good", "other")
    ),
    Case(
        "compare-unknown-reference",
        "results read back",
        ("compare", "good", "--reference", "NOPE"),
        "NOPE",
        results=("good",),
    ),
    Case("report-missing-folder", "results read back", ("report", "nope"), "nope"),
    Case("report-empty-folder", "results read back", ("report", "empty"), "empty", {"empty/x.txt": "x\n"}),
    Case(
        "report-truncated-summary", "results read back", ("report", "truncsum"), "summary.json", results=("truncsum",)
    ),
    Case("report-truncated-runs", "results read back", ("report", "trunc"), "runs.csv", results=("trunc",)),
    # --- data ------------------------------------------------------------------------------
    Case(
        "data-fetch-dest-under-file",
        "output path",
        ("data", "fetch", "lid-2021", "--dest", "taken.txt/d"),
        "taken.txt",
        TAKEN,
    ),
    Case(
        "data-fetch-unreachable",
        "user file",
        ("data", "fetch", "lid-2021", "--dest", "d", "--base-url", "http://127.0.0.1:9", "--timeout", "2"),
        "download failed",
    ),
]


def tree(root: Path) -> dict[str, str]:
    """Every file, folder and symbolic link under ``root`` (links not followed) with its content."""
    out: dict[str, str] = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = "link:" + os.readlink(p)
            elif p.is_dir():
                out[rel] = "dir"
            else:
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def check_one_line(code: int, out: str, err: str, expect: str) -> None:
    """Exit 2, one line ``error: ...`` on stderr containing ``expect``, no traceback anywhere."""
    assert code == 2, f"exit {code}; stderr: {err!r}"
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {err!r}"
    assert lines[0].startswith("error: ")
    assert "Traceback" not in out + err
    assert expect in lines[0], f"{expect!r} not in {lines[0]!r}"


def write_files(root: Path, files: dict[str, str]) -> None:
    """Each text at its path under ``root`` (folders made as needed)."""
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text, encoding="utf-8")


def assert_refused(argv: list[str], root: Path, capsys: pytest.CaptureFixture[str], expect: str) -> None:
    """``twinbench ARGV`` in-process is refused in one line naming ``expect`` and changes nothing under ``root``."""
    before = tree(root)
    capsys.readouterr()
    code = cli.main(argv)
    out, err = capsys.readouterr()
    check_one_line(code, out, err, expect)
    assert tree(root) == before, "the file system changed"


@pytest.fixture(scope="module")
def results_folders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Small valid 'twinbench run' folders and broken copies of them."""
    import shutil

    base = tmp_path_factory.mktemp("results")
    (base / "exp.toml").write_text(experiment(), encoding="utf-8")
    (base / "other.toml").write_text(experiment(name="other").replace("seed = 0", "seed = 5"), encoding="utf-8")
    assert cli.main(["run", str(base / "exp.toml"), "--out", str(base / "good"), "--quiet"]) == 0
    assert cli.main(["run", str(base / "other.toml"), "--out", str(base / "other"), "--quiet"]) == 0
    made = {"good": base / "good", "other": base / "other"}
    for name in ("trunc", "badhead", "truncsum"):
        shutil.copytree(base / "good", base / name)
        made[name] = base / name
    runs = (base / "good" / "runs.csv").read_text(encoding="utf-8")
    (base / "trunc" / "runs.csv").write_text(runs[: len(runs) // 2].rsplit(",", 1)[0], encoding="utf-8")
    (base / "badhead" / "runs.csv").write_text("a,b,c\n1,2,3\n", encoding="utf-8")
    summary = (base / "good" / "summary.json").read_text(encoding="utf-8")
    (base / "truncsum" / "summary.json").write_text(summary[: len(summary) // 2], encoding="utf-8")
    return made


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(
    case: Case, case_dir: Path, capsys: pytest.CaptureFixture[str], request: pytest.FixtureRequest
) -> None:
    import shutil

    write_files(case_dir, {rel: text.replace("{tmp}", str(case_dir)) for rel, text in case.files.items()})
    if case.results:
        folders = request.getfixturevalue("results_folders")
        for name in case.results:
            shutil.copytree(folders[name], case_dir / name)
    if case.setup is not None:
        case.setup(case_dir)
    assert_refused(list(case.argv), case_dir, capsys, case.expect)


def test_cases_cover_every_command() -> None:
    """The suite spans every command named in the issue, with at least 60 cases."""
    commands = {c.argv[0] if c.argv[0] != "reproduce" else f"reproduce {c.argv[1]}" for c in CASES}
    for needed in (
        "run",
        "reproduce paper",
        "reproduce failure",
        "reproduce uncertainty",
        "reproduce tradeoff",
        "replay",
        "calibrate",
        "compare",
        "report",
        "data",
    ):
        assert needed in commands
    assert any(c.id.startswith("preset-") for c in CASES)
    assert len(CASES) >= 60
    assert len({c.id for c in CASES}) == len(CASES)
