"""``twinbench run`` / ``compare`` / ``report`` on the shipped experiment files (in-process).

Every file runs with ``--runs 2`` (its own duration), once per module; the tests then read the
folders. The kernels run single-threaded here: the per-tick engine (KF) launches two parallel
kernels per tick, which on a small shared machine costs far more than it saves.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import shutil
import sys
from pathlib import Path

import pytest

from twinbench import cli
from twinbench.output import results

sys.path.insert(0, str(Path(__file__).parent))
from conftest import experiment_text

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "experiments"
FILES = sorted(BENCH.glob("*.toml"))
SWITCH_HEAD = "approach,run,switch,time_s,perceived,actual,error"
RUNS_HEAD = "approach,detector,run,seed,mean_abs_switch_error_c,switches,syncs,coverage_2sigma,rmse_c,alarm_time_s,reliable_share,reliable_share_hidden"
DETECTIONS_HEAD = "approach,detector,run,fault,fault_time_s,alarm_time_s,latency_s"
SWEEPS = {
    "sweep_fault_size": ("faults.0.g_box_factor", ["1.1", "1.25", "1.5", "2", "4"]),
    "sweep_reliability_limit": ("mdts.reliability_limit_c", ["0.1", "0.2", "0.3", "0.5", "1"]),
    "sweep_sensor_sigma": ("sensor.half_width_c", ["0.25", "0.5", "1", "2"]),
}
WITH_DETECTORS = {"paper_failure", "sweep_fault_size", "water_tank_leak", "three_tank_leak"}
SHORTENED = {
    "tradeoff_front": ("duration_s = 2500.0", "duration_s = 600.0"),
    "sweep_sensor_sigma": ("duration_s = 2500.0", "duration_s = 600.0"),
    "sweep_fault_size": ("duration_s = 1500.0", "duration_s = 900.0"),  # the fault at 600 s stays inside
    "dts200_nominal": ("duration_s = 1200.0", "duration_s = 300.0"),  # the per-tick loop: 50 s at full length
}
"""Sweep files run at a shorter duration here (their own file is still loaded, configs counted
from it, by test_runs_csv_has_every_config_and_run): at full length tradeoff_front's 48 points x 5
approaches took 27 s of the suite, the other two 11 s; what these tests check of their folders
(files, headers, switch rows, detections.csv, one row per config and run, the grid as columns,
the points) does not depend on the length."""

SMALL = experiment_text(
    name="small", runs=3, seed=4, duration_s=660.0, approaches=["PT", "MDTS", "BKF"], detectors=["consistency"]
) + experiment_text(
    faults=[{"kind": "insulation_loss", "start_s": 600.0, "g_box_factor": 4.0}],
    sweep={"mdts.reliability_limit_c": [0.2, 0.3]},
)


pytestmark = pytest.mark.usefixtures("one_numba_thread")


def main_quiet(argv: list[str]) -> tuple[int, str]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = cli.main(argv)
    return code, buf.getvalue()


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def bench_runs(tmp_path_factory, one_numba_thread):
    """stem -> (exit code, stdout, results folder) of ``twinbench run FILE --runs 2``."""
    base = tmp_path_factory.mktemp("bench")
    out = {}
    for f in FILES:
        folder = base / f.stem
        path = f
        if f.stem in SHORTENED:  # a copy that differs only in duration_s (asserted)
            text = f.read_text(encoding="utf-8")
            old, new = SHORTENED[f.stem]
            assert text.count(old) == 1
            path = base / f.name
            path.write_text(text.replace(old, new), encoding="utf-8")
        code, text = main_quiet(["run", str(path), "--runs", "2", "--out", str(folder), "--quiet"])
        out[f.stem] = (code, text, folder)
    return out


@pytest.fixture
def small_file(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL, encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------------
# every shipped file runs


@pytest.mark.parametrize("stem", [f.stem for f in FILES])
def test_run_each_experiment_file(bench_runs, stem):
    code, text, folder = bench_runs[stem]
    assert code == 0
    names = {p.name for p in folder.iterdir()}
    assert {
        "switch_errors.csv",
        "runs.csv",
        "summary.json",
        "manifest.json",
        "uncertainty.csv",
        "trace_run0.csv",
    } <= names
    assert ("detections.csv" in names) == (stem in WITH_DETECTORS)
    assert not any(n.startswith(".") for n in names)
    # the folder is alone: no scratch or task store left beside it
    assert sorted(p.name for p in folder.parent.iterdir() if p.name.startswith(f".{stem}")) == []
    sw = (folder / "switch_errors.csv").read_text(encoding="utf-8").splitlines()
    assert sw[0].startswith(SWITCH_HEAD + ",detector")
    assert len(sw) > 1
    runs_lines = (folder / "runs.csv").read_text(encoding="utf-8").splitlines()
    assert runs_lines[0].startswith(RUNS_HEAD)
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    assert summary.get("points")
    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["command"][:2] == ["twinbench", "run"]
    assert manifest["seed_entropy"] == 0
    assert "results in" in text


@pytest.mark.parametrize("stem", [f.stem for f in FILES])
def test_runs_csv_has_every_config_and_run(bench_runs, stem):
    from twinbench.experiments import backends
    from twinbench.experiments import spec as experiments

    exps = experiments.with_overrides(experiments.load(BENCH / f"{stem}.toml"), 2, None)
    expected = sum(len(backends.configs(e)) for e in exps) * 2
    got = rows(bench_runs[stem][2] / "runs.csv")
    assert len(got) == expected
    assert {r["run"] for r in got} == {"0", "1"} and {r["seed"] for r in got} == {"0"}
    summary = json.loads((bench_runs[stem][2] / "summary.json").read_text(encoding="utf-8"))
    assert len(summary["points"]) == len(exps)


@pytest.mark.parametrize("stem", sorted(SWEEPS))
def test_sweep_results_carry_the_grid_as_columns(bench_runs, stem):
    key, grid = SWEEPS[stem]
    folder = bench_runs[stem][2]
    names = ["switch_errors.csv", "runs.csv", "uncertainty.csv", "trace_run0.csv"]
    names += ["detections.csv"] if (folder / "detections.csv").is_file() else []  # sweep_fault_size's
    for name in names:
        header = (folder / name).read_text(encoding="utf-8").splitlines()[0].split(",")
        assert header[-1] == key, name
        assert sorted({r[key] for r in rows(folder / name)}, key=float) == grid, name
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    assert [f"{p['point'][key]:g}" for p in summary["points"]] == grid
    assert "metrics" not in summary  # several points: metrics only per point


def test_detections_csv_of_the_failure_file(bench_runs):
    folder = bench_runs["paper_failure"][2]
    lines = (folder / "detections.csv").read_text(encoding="utf-8").splitlines()
    assert lines[0] == DETECTIONS_HEAD
    det = rows(folder / "detections.csv")
    # PT (no model) only without detector; MDTS and KF with none, consistency and nis
    labels = {(r["approach"], r["detector"]) for r in det}
    assert ("PT", "none") in labels and ("MDTS", "consistency") in labels and ("KF", "nis") in labels
    assert ("PT", "consistency") not in labels
    assert {r["fault"] for r in det} == {"insulation_loss"}
    assert {r["fault_time_s"] for r in det} == {"600"}
    for r in det:
        if r["detector"] == "none":
            assert r["alarm_time_s"] == "" and r["latency_s"] == ""
        elif r["alarm_time_s"]:
            assert float(r["latency_s"]) == pytest.approx(float(r["alarm_time_s"]) - 600.0)
    # the reference fault is caught by MDTS with consistency in both runs
    mdts = [r for r in det if (r["approach"], r["detector"]) == ("MDTS", "consistency")]
    assert all(r["latency_s"] and 0 <= float(r["latency_s"]) <= 300 for r in mdts)
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    detection = summary["metrics"]["detection"]
    assert detection["MDTS/consistency"]["detected_within_deadline"] == 2
    assert detection["MDTS/consistency"]["stopped_fusing_after_alarm"] is True


# ---------------------------------------------------------------------------------------------
# reproducibility


@pytest.fixture(scope="module")
def small_runs(tmp_path_factory, one_numba_thread):
    """The small experiment run to folders a and b (its seed 4) and c (--seed 5)."""
    base = tmp_path_factory.mktemp("small")
    path = base / "small.toml"
    path.write_text(SMALL, encoding="utf-8")
    for name, extra in (("a", []), ("b", []), ("c", ["--seed", "5"])):
        assert main_quiet(["run", str(path), *extra, "--out", str(base / name), "--quiet"])[0] == 0
    return base


def test_same_seed_same_bytes(small_runs):
    a, b, c = small_runs / "a", small_runs / "b", small_runs / "c"
    for name in ("switch_errors.csv", "runs.csv", "detections.csv", "uncertainty.csv", "trace_run0.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert (a / "switch_errors.csv").read_bytes() != (c / "switch_errors.csv").read_bytes()
    assert json.loads((a / "manifest.json").read_text())["seed_entropy"] == 4
    assert json.loads((c / "manifest.json").read_text())["seed_entropy"] == 5


def test_run_refuses_a_non_empty_out(tmp_path, small_file, capsys):
    out = tmp_path / "full"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    assert cli.main(["run", str(small_file), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "not empty" in err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


# ---------------------------------------------------------------------------------------------
# compare


def test_compare_two_folders(bench_runs, capsys, tmp_path):
    nominal, quant = bench_runs["paper_nominal"][2], bench_runs["quantised_sensor"][2]
    js = tmp_path / "cmp.json"
    code = cli.main(["compare", str(nominal), str(quant), "--reference", "paper_nominal:MDTS", "--json", str(js)])
    out = capsys.readouterr().out
    assert code == 0
    assert "95% CI" in out and "diff vs ref" in out and "(ref)" in out
    assert "paper_nominal:MDTS" in out and "quantised_sensor:MDTS" in out
    assert "mean_abs_switch_error_c" in out
    assert any(ch.isdigit() for ch in out.split("mean_abs_switch_error_c", 1)[1])
    result = json.loads(js.read_text())
    assert result["reference"] == "paper_nominal:MDTS"
    row = result["mean_abs_switch_error_c"]["quantised_sensor:MDTS"]
    assert row["n"] == 2 and row["n_paired"] == 2
    lo, hi = row["ci95"]
    assert lo <= row["mean"] <= hi
    dlo, dhi = row["diff_ci95"]
    assert dlo <= row["diff"] <= dhi
    assert "diff" not in result["mean_abs_switch_error_c"]["paper_nominal:MDTS"]


def test_compare_same_seed_paired_difference_is_zero(small_runs, tmp_path, capsys):
    a, b = small_runs / "a", small_runs / "b"
    js = tmp_path / "cmp.json"
    ref = "a:MDTS@mdts.reliability_limit_c=0.3"
    assert cli.main(["compare", str(a), str(b), "--reference", ref, "--json", str(js)]) == 0
    capsys.readouterr()
    row = json.loads(js.read_text())["rmse_c"]["b:MDTS@mdts.reliability_limit_c=0.3"]
    assert row["diff"] == 0.0 and row["diff_ci95"] == [0.0, 0.0] and row["n_paired"] == 3


@pytest.mark.parametrize("ref", ["nope", "MDTS"])
def test_compare_bad_reference(bench_runs, capsys, ref):
    nominal, quant = bench_runs["paper_nominal"][2], bench_runs["quantised_sensor"][2]
    code = cli.main(["compare", str(nominal), str(quant), "--reference", ref])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and ref in lines[0]
    assert "Traceback" not in captured.err and captured.out == ""


def test_compare_not_a_results_folder(tmp_path, capsys):
    assert cli.main(["compare", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "runs.csv" in err


# ---------------------------------------------------------------------------------------------
# report


@pytest.mark.parametrize("stem", ["paper_failure", "sweep_reliability_limit"])
def test_report_writes_markdown_and_figures(bench_runs, tmp_path, capsys, stem):
    folder = tmp_path / stem
    shutil.copytree(bench_runs[stem][2], folder)
    assert cli.main(["report", str(folder)]) == 0
    capsys.readouterr()
    md = (folder / "report.md").read_text(encoding="utf-8")
    assert md.startswith(f"# Results: {stem}")
    pngs = sorted(p.stem for p in (folder / "figures").glob("*.png"))
    svgs = sorted(p.stem for p in (folder / "figures").glob("*.svg"))
    assert pngs and pngs == svgs
    assert {"switch_errors", "uncertainties", "flow_pipe"} <= set(pngs)
    for stem_ in pngs:
        assert (folder / "figures" / f"{stem_}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"figures/{stem_}.png" in md
    if stem == "paper_failure":
        assert "| MDTS |" in md  # one point: the summary table


def test_report_of_a_non_folder(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path / "absent")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    (tmp_path / "half").mkdir()
    assert cli.main(["report", str(tmp_path / "half")]) == 2
    assert "summary.json" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# an interrupted run leaves no results folder


def test_interrupted_write_leaves_no_folder(tmp_path, small_file, small_runs, monkeypatch, capsys):
    real = results.write_text
    written: list[str] = []

    def flaky(folder, name, text):
        if written:
            raise KeyboardInterrupt
        written.append(name)
        real(folder, name, text)

    monkeypatch.setattr(results, "write_text", flaky)
    out = tmp_path / "res"
    code = cli.main(["run", str(small_file), "--out", str(out), "--quiet"])
    assert code == 130
    assert "interrupted" in capsys.readouterr().err
    assert len(written) == 1  # it really was cut after the first file
    assert not out.exists()
    left = sorted(p.name for p in tmp_path.iterdir())
    assert not any(".twinbench-scratch-" in n for n in left), left
    assert set(left) <= {"small.toml", ".res.tasks"}, left  # at most the resumable task store

    # a rerun completes (resuming from the task store) and equals an uninterrupted run
    monkeypatch.setattr(results, "write_text", real)
    assert main_quiet(["run", str(small_file), "--out", str(out), "--quiet"])[0] == 0
    for name in ("switch_errors.csv", "runs.csv", "detections.csv"):
        assert (out / name).read_bytes() == (small_runs / "a" / name).read_bytes(), name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res", "small.toml"]  # the task store is gone


def test_interrupted_atomic_dir_leaves_nothing(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with results.atomic_dir(target) as scratch:
            results.write_text(scratch, "switch_errors.csv", SWITCH_HEAD + "\n")
            raise RuntimeError("disk full")
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# known problems (see the report to the lead)


def test_compare_folders_with_the_same_name(bench_runs, tmp_path):
    from twinbench.analysis import compare
    from twinbench.core.errors import TwinbenchError

    x, y = tmp_path / "x" / "res", tmp_path / "y" / "res"
    shutil.copytree(bench_runs["paper_nominal"][2], x)  # PT, UAPT, UADT, MDTS, KF
    shutil.copytree(bench_runs["quantised_sensor"][2], y)  # PT, UAPT, MDTS, KF
    try:
        result = compare.compare([x, y], None)
    except TwinbenchError:
        return  # refusing is fine too
    assert len(result["mean_abs_switch_error_c"]) == 9


def test_run_time_error_leaves_nothing_behind(tmp_path, capsys):
    bad = tmp_path / "two.toml"
    bad.write_text(
        'name = "two"\nruns = 1\nduration_s = 30.0\napproaches = ["PT"]\n'
        '[[faults]]\nkind = "sensor_bias"\nstart_s = 3.0\nbias_c = 1.0\n'
        '[[faults]]\nkind = "sensor_bias"\nstart_s = 6.0\nbias_c = 1.0\n',
        encoding="utf-8",
    )
    out = tmp_path / "res"
    assert cli.main(["run", str(bad), "--out", str(out), "--quiet"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["two.toml"]
