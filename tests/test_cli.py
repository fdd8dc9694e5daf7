"""The ``twinbench`` command line, run as a user runs it: in a subprocess.

A few extra cases run ``cli.main`` in-process (same code path, no interpreter start-up).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from twinbench import cli
from twinbench.system.scenario import paper_scenario

CONSOLE_SCRIPT = Path(sys.executable).with_name("twinbench")
FILES = {"switch_errors.csv", "uncertainty.csv", "summary.json", "manifest.json", "trace_run0.csv"}


def module_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "twinbench", *args]


def script_cmd(*args: str) -> list[str]:
    if not CONSOLE_SCRIPT.exists():
        pytest.skip(f"no console script at {CONSOLE_SCRIPT} (package not installed in this environment)")
    return [str(CONSOLE_SCRIPT), *args]


def run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module", autouse=True)
def warm_kernel():
    """Compile the lock-step kernel once in this process first: numba's on-disk cache then serves
    the subprocesses below (a cold cache would otherwise be compiled twice, here and there)."""
    from twinbench.engines import harness
    from twinbench.estimators.approaches import approach
    from twinbench.system import plants

    harness.run(paper_scenario(plants.paper(), 3.0), approach("MDTS"), 1, 0)


# ---------------------------------------------------------------------------------------------
# good input


@pytest.mark.parametrize("make_cmd", [module_cmd, script_cmd], ids=["module", "script"])
def test_list(make_cmd, tmp_path):
    proc = run(make_cmd("list"), tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "presets:" in out and "approaches:" in out
    for name in ("paper", "incubator", "GT", "PT", "UAPT", "UADT", "MDTS"):
        assert name in out
    assert "Traceback" not in proc.stderr


def test_version(tmp_path):
    proc = run(module_cmd("--version"), tmp_path)
    assert proc.returncode == 0
    assert proc.stdout.startswith("twinbench ")


def test_reproduce_paper_writes_results_folder(tmp_path):
    out = tmp_path / "res"
    proc = run(
        module_cmd("reproduce", "paper", "--runs", "2", "--duration", "60", "--out", str(out), "--quiet"), tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert {p.name for p in out.iterdir()} == FILES
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed_entropy"] == 0
    assert manifest["command"][:3] == ["twinbench", "reproduce", "paper"]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["approaches"]) == {"PT", "UAPT", "UADT", "MDTS"}
    header = (out / "switch_errors.csv").read_text().splitlines()[0]
    assert header == "approach,run,switch,time_s,perceived,actual,error,actuator"
    lines = (out / "uncertainty.csv").read_text().splitlines()
    assert lines[0] == "approach,run,time_s,sigma_reading,sigma_model,sigma_fused"
    assert len(lines) == 1 + 4 * 2 * 21  # 4 approaches x 2 runs x 21 ticks (0, 3, ..., 60 s)
    for name in ("PT", "UAPT", "UADT", "MDTS"):
        assert name in proc.stdout
    # nothing but the results folder was written
    assert [p.name for p in tmp_path.iterdir()] == ["res"]


def test_reproduce_paper_in_process_seed(tmp_path, capsys):
    """The seed is recorded and drives the sensor errors (in-process: the kernel is warm)."""
    a, b = tmp_path / "a", tmp_path / "b"
    for out, seed in ((a, "7"), (b, "8")):
        argv = [
            "reproduce",
            "paper",
            "--runs",
            "1",
            "--duration",
            "30",
            "--approaches",
            "PT,MDTS",
            "--seed",
            seed,
            "--out",
            str(out),
            "--quiet",
        ]
        assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert json.loads((a / "manifest.json").read_text())["seed_entropy"] == 7
    assert json.loads((b / "manifest.json").read_text())["seed_entropy"] == 8
    assert (a / "switch_errors.csv").read_text() != (b / "switch_errors.csv").read_text()


# ---------------------------------------------------------------------------------------------
# bad input: exit 2, one line on stderr, no traceback, nothing written

BAD = {
    "runs-zero": ["reproduce", "paper", "--runs", "0"],
    "runs-abc": ["reproduce", "paper", "--runs", "abc"],
    "preset": ["reproduce", "paper", "--runs", "1", "--preset", "nope"],
    "duration-negative": ["reproduce", "paper", "--runs", "1", "--duration", "-5"],
    "duration-nan": ["reproduce", "paper", "--runs", "1", "--duration", "nan"],
    "approaches": ["reproduce", "paper", "--runs", "1", "--approaches", "XX"],
    "out-not-empty": ["reproduce", "paper", "--runs", "1", "--duration", "30", "--out", "{full}"],
    "unknown-subcommand": ["frobnicate"],
    "no-command": [],
}

MORE_BAD = {
    "duration-inf": ["reproduce", "paper", "--duration", "inf"],
    "duration-below-step": ["reproduce", "paper", "--runs", "1", "--duration", "0.0001"],
    "approaches-twice": ["reproduce", "paper", "--runs", "1", "--approaches", "PT,pt"],
    "approaches-empty": ["reproduce", "paper", "--runs", "1", "--approaches", ","],
    "seed-negative": ["reproduce", "paper", "--seed", "-1"],
    "out-is-a-file": ["reproduce", "paper", "--runs", "1", "--duration", "30", "--out", "{file}"],
    "unknown-study": ["reproduce", "nope"],
    "unknown-option": ["list", "--bogus"],
}


@pytest.fixture(scope="module")
def bad_runs(tmp_path_factory):
    """Every BAD case, started at once (interpreter start-up dominates), then collected."""
    procs = {}
    for case, args in BAD.items():
        cwd = tmp_path_factory.mktemp(case)
        full = cwd / "full"
        full.mkdir()
        (full / "keep.txt").write_text("precious")
        cmd = module_cmd(*[a.replace("{full}", str(full)) for a in args])
        procs[case] = (
            cwd,
            subprocess.Popen(
                cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True
            ),
        )
    done = {}
    for case, (cwd, p) in procs.items():
        out, err = p.communicate(timeout=300)
        done[case] = (cwd, p.returncode, out, err)
    return done


def check_one_line_error(returncode: int, out: str, err: str) -> None:
    assert returncode == 2, (out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    assert out == ""


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_subprocess(case, bad_runs):
    cwd, returncode, out, err = bad_runs[case]
    check_one_line_error(returncode, out, err)
    # nothing written: the non-empty folder is untouched and no results/ appeared
    assert sorted(p.name for p in cwd.iterdir()) == ["full"]
    assert [p.name for p in (cwd / "full").iterdir()] == ["keep.txt"]


def test_bad_input_messages_name_the_problem(bad_runs):
    assert "'0'" in bad_runs["runs-zero"][3]
    assert "nope" in bad_runs["preset"][3] and "paper" in bad_runs["preset"][3]
    assert "XX" in bad_runs["approaches"][3]
    assert "not empty" in bad_runs["out-not-empty"][3]
    assert "frobnicate" in bad_runs["unknown-subcommand"][3]


def test_bad_input_via_console_script(tmp_path):
    proc = run(script_cmd("reproduce", "paper", "--runs", "0"), tmp_path)
    check_one_line_error(proc.returncode, proc.stdout, proc.stderr)


@pytest.mark.parametrize("case", sorted(MORE_BAD))
def test_more_bad_input_in_process(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("x")
    argv = [a.replace("{file}", str(tmp_path / "file")) for a in MORE_BAD[case]]
    code = cli.main(argv)
    captured = capsys.readouterr()
    check_one_line_error(code, captured.out, captured.err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
