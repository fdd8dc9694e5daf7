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


def experiment(extra: str = "", name: str = "tiny", head: str | None = None) -> str:
    text = EXPERIMENT.replace('name = "tiny"', f"name = {json.dumps(name)}") if head is None else head
    return text + extra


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


def _preset_with(line_from: str, line_to: str) -> str:
    text = preset_text()
    assert line_from in text
    return text.replace(line_from, line_to)


REC = "rec.csv"
RUN = ("run", "exp.toml", "--quiet")

CASES: list[Case] = [
    # --- experiment files (run) -----------------------------------------------------------
    Case("run-missing-file", "user file", ("run", "nope.toml"), "no such experiment file"),
    Case("run-invalid-toml", "user file", RUN, "not valid TOML", {"exp.toml": "name = \n"}),
    Case("run-unknown-key", "user file", RUN, "colour", {"exp.toml": experiment("colour = 1\n")}),
    Case("run-runs-zero", "user file", RUN, "runs", {"exp.toml": experiment().replace("runs = 2", "runs = 0")}),
    Case("run-name-dotdot", "output path", RUN, "name", {"exp.toml": experiment(name="../escape")}),
    Case("run-name-slash", "output path", RUN, "name", {"exp.toml": experiment(name="a/b")}),
    Case("run-name-too-long", "output path", RUN, "name", {"exp.toml": experiment(name="x" * 300)}),
    Case("run-name-empty", "output path", RUN, "name", {"exp.toml": experiment(name="")}),
    Case("run-name-hidden", "output path", RUN, "name", {"exp.toml": experiment(name=".hidden")}),
    Case(
        "run-sweep-faults-empty",
        "user file",
        RUN,
        "faults",
        {"exp.toml": experiment('faults = []\n[sweep]\n"faults.0.g_box_factor" = [1.5, 2.0]\n')},
    ),
    Case(
        "run-sweep-fault-key-absent",
        "user file",
        RUN,
        "faults.0.bias_c",
        {
            "exp.toml": experiment(
                '[[faults]]\nkind = "insulation_loss"\nstart_s = 10.0\ng_box_factor = 2.0\n'
                '[sweep]\n"faults.0.bias_c" = [0.5]\n'
            )
        },
    ),
    Case(
        "run-fault-after-end",
        "silent nonsense",
        RUN,
        "start_s",
        {"exp.toml": experiment('[[faults]]\nkind = "insulation_loss"\nstart_s = 600.0\ng_box_factor = 2.0\n')},
    ),
    Case(
        "run-half-width-huge",
        "overflow",
        RUN,
        "half_width_c",
        {"exp.toml": experiment("[sensor]\nhalf_width_c = 1e300\n")},
    ),
    Case(
        "run-half-width-negative",
        "user file",
        RUN,
        "half_width_c",
        {"exp.toml": experiment("[sensor]\nhalf_width_c = -1.0\n")},
    ),
    Case(
        "run-unknown-approach",
        "user file",
        RUN,
        "FOO",
        {"exp.toml": experiment(head=EXPERIMENT.replace('["PT", "MDTS"]', '["PT", "FOO"]'))},
    ),
    Case(
        "run-no-approaches",
        "user file",
        RUN,
        "approaches",
        {"exp.toml": experiment(head=EXPERIMENT.replace('["PT", "MDTS"]', "[]"))},
    ),
    Case(
        "run-confidence", "user file", RUN, "confidence", {"exp.toml": experiment("[controller]\nconfidence = 1.5\n")}
    ),
    Case(
        "run-limit-zero",
        "user file",
        RUN,
        "reliability_limit_c",
        {"exp.toml": experiment("[mdts]\nreliability_limit_c = 0.0\n")},
    ),
    Case(
        "run-sweep-unknown",
        "user file",
        RUN,
        "not sweepable",
        {"exp.toml": experiment('[sweep]\n"plant.colour" = [1.0]\n')},
    ),
    Case(
        "run-sweep-empty",
        "user file",
        RUN,
        "non-empty",
        {"exp.toml": experiment('[sweep]\n"mdts.reliability_limit_c" = []\n')},
    ),
    Case(
        "run-detector-no-model",
        "user file",
        RUN,
        "detector",
        {"exp.toml": experiment('detectors = ["consistency"]\n', head=EXPERIMENT.replace('["PT", "MDTS"]', '["PT"]'))},
    ),
    Case(
        "run-missing-preset-file",
        "user file",
        RUN,
        "nope.toml",
        {"exp.toml": experiment('[plant]\npreset = "nope.toml"\n')},
    ),
    Case(
        "run-n-sensors-fraction",
        "user file",
        RUN,
        "whole",
        {"exp.toml": experiment('[sweep]\n"sensor.n_sensors" = [1.5]\n')},
    ),
    Case("run-sensor-nan", "user file", RUN, "nan", {"exp.toml": experiment("[sensor]\nhalf_width_c = nan\n")}),
    # --- resources -------------------------------------------------------------------------
    Case(
        "run-runs-huge",
        "resources",
        RUN,
        "memory",
        {"exp.toml": experiment().replace("runs = 2", "runs = 1000000000000")},
    ),
    Case(
        "run-duration-huge",
        "resources",
        RUN,
        "memory",
        {"exp.toml": experiment().replace("duration_s = 30.0", "duration_s = 1e12")},
    ),
    Case(
        "run-solver-step-tiny",
        "resources",
        RUN,
        "solver_step_s",
        {"exp.toml": experiment("[plant]\nsolver_step_s = 1e-9\n")},
    ),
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
    Case(
        "run-out-is-file",
        "output path",
        (*RUN, "--out", "taken.txt"),
        "not a folder",
        {"exp.toml": experiment(), "taken.txt": "mine\n"},
    ),
    Case(
        "run-out-not-empty",
        "output path",
        (*RUN, "--out", "full"),
        "not empty",
        {"exp.toml": experiment(), "full/keep.txt": "mine\n"},
    ),
    Case(
        "run-out-under-file",
        "output path",
        (*RUN, "--out", "taken.txt/sub"),
        "taken.txt",
        {"exp.toml": experiment(), "taken.txt": "mine\n"},
    ),
    Case(
        "run-out-unwritable", "output path", (*RUN, "--out", "/proc/twinbench-out"), "/proc", {"exp.toml": experiment()}
    ),
    Case(
        "paper-out-is-file",
        "output path",
        ("reproduce", "paper", "--out", "taken.txt", "--quiet"),
        "not a folder",
        {"taken.txt": "mine\n"},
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
        {"taken.txt": "mine\n"},
    ),
    Case(
        "tradeoff-out-is-file",
        "output path",
        ("reproduce", "tradeoff", "--out", "taken.txt", "--quiet"),
        "not a folder",
        {"taken.txt": "mine\n"},
    ),
    Case(
        "replay-out-is-file",
        "output path",
        ("replay", REC, "--out", "taken.txt", "--quiet"),
        "not a folder",
        {REC: recording(), "taken.txt": "mine\n"},
    ),
    Case(
        "replay-out-unwritable",
        "output path",
        ("replay", REC, "--out", "/proc/twinbench-out", "--quiet"),
        "/proc",
        {REC: recording()},
    ),
    Case(
        "calibrate-out-exists",
        "overwrite",
        ("calibrate", REC, "--out", "taken.toml"),
        "already exists",
        {REC: recording(), "taken.toml": "mine\n"},
    ),
    Case(
        "calibrate-out-under-file",
        "output path",
        ("calibrate", REC, "--out", "taken.txt/p.toml"),
        "taken.txt",
        {REC: recording(), "taken.txt": "mine\n"},
    ),
    # --- command-line names and numbers ----------------------------------------------------
    Case("run-workers-zero", "command line", (*RUN, "--workers", "0"), "workers", {"exp.toml": experiment()}),
    Case(
        "run-workers-and-scheduler",
        "command line",
        (*RUN, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"),
        "exclude",
        {"exp.toml": experiment()},
    ),
    Case("run-runs-text", "command line", (*RUN, "--runs", "abc"), "runs", {"exp.toml": experiment()}),
    Case("run-task-runs-zero", "command line", (*RUN, "--task-runs", "0"), "task-runs", {"exp.toml": experiment()}),
    Case("paper-runs-zero", "command line", ("reproduce", "paper", "--runs", "0"), "runs"),
    Case("paper-unknown-approach", "command line", ("reproduce", "paper", "--approaches", "FOO"), "FOO"),
    Case("paper-unknown-preset", "command line", ("reproduce", "paper", "--preset", "nope"), "nope"),
    Case("paper-duration-negative", "command line", ("reproduce", "paper", "--duration", "-5"), "-5"),
    Case("uncertainty-samples-one", "command line", ("reproduce", "uncertainty", "--samples", "1"), "samples"),
    Case("tradeoff-semantics", "command line", ("reproduce", "tradeoff", "--semantics", "foo"), "foo"),
    Case("replay-unknown-approach", "command line", ("replay", REC, "--approaches", "FOO"), "FOO", {REC: recording()}),
    Case("replay-unknown-preset", "command line", ("replay", REC, "--preset", "nope"), "nope", {REC: recording()}),
    Case("calibrate-unknown-start", "command line", ("calibrate", REC, "--start", "nope"), "nope", {REC: recording()}),
    Case("calibrate-check-spec", "command line", ("calibrate", REC, "--check", "a,b,c"), "a,b,c", {REC: recording()}),
    Case(
        "calibrate-horizons-zero", "command line", ("calibrate", REC, "--horizons", "0"), "horizons", {REC: recording()}
    ),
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
    Case(
        "preset-missing-key",
        "user file",
        ("reproduce", "paper", "--preset", "p.toml"),
        "lower_c",
        {"p.toml": _preset_with("lower_c = 35.0\n", "")},
    ),
    Case(
        "preset-unknown-key",
        "user file",
        ("reproduce", "paper", "--preset", "p.toml"),
        "colour",
        {"p.toml": "colour = 1\n" + preset_text()},
    ),
    Case(
        "preset-negative-sigma",
        "user file",
        ("reproduce", "paper", "--preset", "p.toml"),
        "g_box_w_per_k",
        {"p.toml": _preset_with("g_box_w_per_k = 0.015", "g_box_w_per_k = -0.015")},
    ),
    Case(
        "preset-nan",
        "user file",
        ("reproduce", "paper", "--preset", "p.toml"),
        "t_room_c",
        {"p.toml": _preset_with("t_room_c = 21.0", "t_room_c = nan")},
    ),
    Case(
        "preset-huge-step",
        "user file",
        ("reproduce", "paper", "--preset", "p.toml"),
        "solver_step_s",
        {"p.toml": _preset_with("solver_step_s = 0.001", "solver_step_s = 1e-12")},
    ),
    # --- recordings and events (replay, calibrate) -----------------------------------------
    Case("replay-missing-recording", "user file", ("replay", "nope.csv"), "nope.csv"),
    Case("replay-one-row", "silent nonsense", ("replay", REC, "--quiet"), "rows", {REC: recording(n=1)}),
    Case("replay-huge-cell", "overflow", ("replay", REC, "--quiet"), "t2", {REC: recording(cell="1e300")}),
    Case("replay-all-cells-huge", "overflow", ("replay", REC, "--quiet"), "t1", {REC: recording(every_cell="1e300")}),
    Case("replay-text-cell", "user file", ("replay", REC, "--quiet"), "t2", {REC: recording(cell="warm")}),
    Case("replay-nan-cell", "user file", ("replay", REC, "--quiet"), "t2", {REC: recording(cell="nan")}),
    Case(
        "replay-missing-column",
        "user file",
        ("replay", REC, "--quiet"),
        "heater_on",
        {REC: recording().replace("heater_on", "heater")},
    ),
    Case(
        "replay-time-backwards", "user file", ("replay", REC, "--quiet"), "backwards", {REC: recording(backwards_at=30)}
    ),
    Case(
        "replay-empty-events",
        "user file",
        ("replay", REC, "--events", "ev.csv", "--quiet"),
        "ev.csv",
        {REC: recording(), "ev.csv": ""},
    ),
    Case(
        "replay-events-bad-order",
        "user file",
        ("replay", REC, "--events", "ev.csv", "--quiet"),
        "expected open",
        {REC: recording(), "ev.csv": f'time,event\n{T0_NS + 30_000_000_000},"Lid Closed"\n'},
    ),
    Case(
        "replay-events-bad-time",
        "user file",
        ("replay", REC, "--events", "ev.csv", "--quiet"),
        "ev.csv",
        {REC: recording(), "ev.csv": 'time,event\nsoon,"Lid Opened"\n'},
    ),
    Case("calibrate-unidentifiable", "overflow", ("calibrate", REC), REC, {REC: recording(constant=True)}),
    Case("calibrate-huge-cell", "overflow", ("calibrate", REC), "t2", {REC: recording(cell="1e300")}),
    Case("calibrate-empty-file", "user file", ("calibrate", REC), "empty", {REC: ""}),
    Case("calibrate-header-only", "user file", ("calibrate", REC), "no data rows", {REC: HEADER + "\n"}),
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
        {"taken.txt": "mine\n"},
    ),
    Case(
        "data-fetch-unreachable",
        "user file",
        ("data", "fetch", "lid-2021", "--dest", "d", "--base-url", "http://127.0.0.1:9", "--timeout", "2"),
        "download failed",
    ),
]


def _tree(root: Path) -> dict[str, str]:
    """Every file and folder under ``root`` with a hash of its bytes (folders: 'dir')."""
    out: dict[str, str] = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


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
    case: Case,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    request: pytest.FixtureRequest,
) -> None:
    import shutil

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TWINBENCH_DATA", str(tmp_path / "no-data-here"))
    for rel, text in case.files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text.replace("{tmp}", str(tmp_path)), encoding="utf-8")
    if case.results:
        folders = request.getfixturevalue("results_folders")
        for name in case.results:
            shutil.copytree(folders[name], tmp_path / name)
    before = _tree(tmp_path)
    capsys.readouterr()
    code = cli.main(list(case.argv))
    out, err = capsys.readouterr()
    assert code == 2, f"exit {code}; stderr: {err!r}"
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {err!r}"
    assert lines[0].startswith("error: ")
    assert "Traceback" not in out + err
    assert case.expect in lines[0], f"{case.expect!r} not in {lines[0]!r}"
    assert _tree(tmp_path) == before, "the file system changed"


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
