"""A label's bootstrap CI depends only on its own runs and their seed: the same in every table.

Three tables of one label (alone, next to another label, in a different order; and across two
folders) give bit-identical CIs; identical rows are marked ``same_as`` and print as one; the CI of
``compare`` equals :func:`twinbench.analysis.metrics.bootstrap_mean_ci` on the same runs with the
stream the ``run`` command uses; ``--labels`` and ``--metrics`` choose rows and tables; the
decimals of a column are one number.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.analysis import compare, metrics
from twinbench.core.errors import TwinbenchError

HEAD = "approach,detector,run,seed,mean_abs_switch_error_c,switches,syncs,coverage_2sigma,rmse_c,alarm_time_s"


def _folder(path: Path, labels: dict[tuple[str, str], float], seed: int = 3, runs: int = 30) -> Path:
    path.mkdir(parents=True)
    lines = [HEAD]
    for (app, det), mu in labels.items():
        rng = np.random.default_rng(sum(map(ord, app)) if app != "MDTS" else 7)  # MDTS's runs: one fixed set
        for run in range(runs):
            e = mu + 0.01 * rng.standard_normal()
            lines.append(f"{app},{det},{run},{seed},{e!r},8,17,0.95,{e * 1.1!r},")
    (path / "runs.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_the_same_labels_ci_in_three_tables_is_equal(tmp_path: Path) -> None:
    alone = _folder(tmp_path / "alone", {("MDTS", "none"): 0.13})
    pair = _folder(tmp_path / "pair", {("KF", "none"): 0.09, ("MDTS", "none"): 0.13})
    many = _folder(tmp_path / "many", {("MDTS", "none"): 0.13, ("PT", "none"): 0.2, ("UAPT", "none"): 0.18})
    tables = [
        compare.compare([alone], None),
        compare.compare([pair], "KF"),
        compare.compare([many], "UAPT"),
    ]
    cis = [t["mean_abs_switch_error_c"]["MDTS"]["ci95"] for t in tables]  # type: ignore[index]
    assert cis[0] == cis[1] == cis[2]
    assert cis[0][0] < cis[0][1]  # a real interval
    two = compare.compare([pair, many], "pair:KF")  # a fourth: two folders side by side
    assert two["mean_abs_switch_error_c"]["many:MDTS"]["ci95"] == cis[0]  # type: ignore[index]
    # and it is the CI of the run's own summary: the same stream on the same runs (8 switches each)
    vals = np.array([v for _, v in sorted(compare.read_runs(alone)["MDTS"]["mean_abs_switch_error_c"].items())])
    switch_vals, groups = np.repeat(vals, 8), np.repeat(np.arange(vals.size), 8)
    m, lo, hi = metrics.bootstrap_mean_ci(switch_vals, groups, compare.bootstrap_rng(3))
    assert [lo, hi] == pytest.approx(cis[0], rel=1e-12) and m == pytest.approx(vals.mean(), rel=1e-12)
    # a paired difference's CI does not depend on the other labels either
    d1 = compare.compare([pair], "KF")["rmse_c"]["MDTS"]["diff_ci95"]  # type: ignore[index]
    both = _folder(tmp_path / "both", {("UAPT", "none"): 0.18, ("KF", "none"): 0.09, ("MDTS", "none"): 0.13})
    assert compare.compare([both], "KF")["rmse_c"]["MDTS"]["diff_ci95"] == d1  # type: ignore[index]


def test_the_seed_of_the_runs_sets_the_stream(tmp_path: Path) -> None:
    a = _folder(tmp_path / "a", {("MDTS", "none"): 0.13}, seed=3)
    b = _folder(tmp_path / "b", {("MDTS", "none"): 0.13}, seed=4)
    ca = compare.compare([a], None)["mean_abs_switch_error_c"]["MDTS"]["ci95"]  # type: ignore[index]
    cb = compare.compare([b], None)["mean_abs_switch_error_c"]["MDTS"]["ci95"]  # type: ignore[index]
    assert ca != cb  # same values, other seed: another bootstrap stream


def test_identical_rows_are_marked_and_print_as_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = _folder(tmp_path / "f", {("MDTS", "none"): 0.13, ("MDTS", "nis"): 0.13, ("KF", "none"): 0.09})
    res = compare.compare([f], "KF")
    block = res["mean_abs_switch_error_c"]
    assert block["MDTS/nis"]["same_as"] == "MDTS" and "same_as" not in block["MDTS"]  # type: ignore[index]
    assert block["MDTS/nis"]["ci95"] == block["MDTS"]["ci95"]  # type: ignore[index]
    for fmt, needle in (
        ("text", "MDTS = MDTS/nis"),
        ("markdown", "| MDTS = MDTS/nis |"),
        ("latex", "MDTS = MDTS/nis &"),
    ):
        assert cli.main(["compare", str(f), "--reference", "KF", "--format", fmt]) == 0
        out = capsys.readouterr().out
        assert needle in out
        assert sum(line.lstrip("| ").startswith("MDTS") for line in out.splitlines()) == len(res) - 1  # once per metric
    assert cli.main(["compare", str(f), "--reference", "KF", "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert {r["same_as"] for r in rows if r["label"] == "MDTS/nis"} == {"MDTS"}  # every row kept, marked


def test_labels_and_metrics_choose_the_rows_and_tables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = _folder(tmp_path / "f", {("MDTS", "none"): 0.13, ("KF", "none"): 0.09, ("PT", "none"): 0.2})
    argv = ["compare", str(f), "--reference", "MDTS", "--labels", "KF,MDTS", "--metrics", "rmse_c", "--format", "csv"]
    assert cli.main(argv) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert [(r["metric"], r["label"]) for r in rows] == [("rmse_c", "KF"), ("rmse_c", "MDTS")]
    full = compare.compare([f], "MDTS")["rmse_c"]["KF"]  # type: ignore[index]
    assert float(rows[0]["ci95_lo"]) == full["ci95"][0]  # type: ignore[index]
    for bad in (["--labels", "KF,nope"], ["--metrics", "rmse"]):
        assert cli.main(["compare", str(f), *bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and ("nope" in err or "rmse" in err)


def test_a_column_keeps_one_number_of_decimals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = _folder(tmp_path / "f", {("MDTS", "none"): 0.13, ("KF", "none"): 9.0, ("PT", "none"): 0.2})
    assert cli.main(["compare", str(f), "--reference", "MDTS", "--metrics", "rmse_c", "--format", "markdown"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ") and "label" not in line]
    means = [line.split("|")[2].strip() for line in rows]
    assert len(means) == 3 and len({len(m.split(".")[1]) for m in means}) == 1


def test_the_text_table_keeps_a_columns_decimals_and_names_identical_runs_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = _folder(tmp_path / "f", {("MDTS", "none"): 0.13, ("MDTS", "nis"): 0.13, ("KF", "none"): 9.0})
    assert cli.main(["compare", str(f), "--reference", "KF", "--metrics", "rmse_c"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = [x.split() for x in out if x.startswith("  MDTS") or x.startswith("  KF")]
    assert [r[0] for r in rows] == ["MDTS", "KF"] and rows[0][1:3] == ["(+1", "same)"]
    means = [rows[0][3], rows[1][1]]  # the cell after the label
    assert len({len(m.split(".")[1]) for m in means}) == 1
    assert "  identical runs: MDTS = MDTS/nis" in out


def test_the_default_reference_is_the_first_label_with_a_value(tmp_path: Path) -> None:
    f = tmp_path / "f"
    f.mkdir()
    lines = [HEAD] + [f"PT,none,{r},3,0.2,8,0,0.9,0.3," for r in range(3)]
    lines += [f"MDTS,nis,{r},3,0.1,8,9,0.95,0.2,{600.0 + r!r}" for r in range(3)]
    (f / "runs.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    assert compare.compare([f], None, metrics=["alarm_time_s"])["reference"] == "MDTS/nis"  # PT: no alarm
    assert compare.compare([f], None)["reference"] == "PT"  # PT has a value in another metric


def test_study_folders_without_runs_are_refused_in_one_line(tmp_path: Path) -> None:
    plants = tmp_path / "plants"
    plants.mkdir()
    (plants / "plants.csv").write_text("plant,approach\n", encoding="utf-8")
    with pytest.raises(TwinbenchError, match=r"'reproduce plants' folder has no runs\.csv.*no folder per plant"):
        compare.compare([plants], None)
    old = tmp_path / "failure"  # a failure folder written before detections.csv had its case column
    old.mkdir()
    (old / "detections.csv").write_text(
        "approach,detector,run,fault,fault_time_s,alarm_time_s,latency_s\nMDTS,nis,0,insulation_loss,600,609,9\n",
        encoding="utf-8",
    )
    with pytest.raises(TwinbenchError, match="no case column"):
        compare.compare([old], None)


REALDATA_HEAD = "recording,approach,detector,events,detected,mean_latency_s,false_alarms_per_h,resets_per_h"


def test_a_realdata_folder_compares_approaches_paired_by_recording(tmp_path: Path) -> None:
    f = tmp_path / "realdata"
    f.mkdir()
    rows = [
        "a,MDTS,nis,2,2,12,0,300",
        "a,KF,nis,2,2,10,2.5,1200",
        "a,MDTS,trace-window,0,,,,",  # a pair replay does not run: no values
        "b,MDTS,nis,0,,,0,280",
        "b,KF,nis,0,,,1.5,1190",
    ]
    (f / "realdata.csv").write_text("\n".join([REALDATA_HEAD, *rows]) + "\n", encoding="utf-8")
    res = compare.compare([f], "MDTS/nis")
    fa = res["false_alarms_per_h"]
    assert fa["KF/nis"]["mean"] == pytest.approx(2.0) and fa["KF/nis"]["n_paired"] == 2  # type: ignore[index]
    assert fa["KF/nis"]["diff"] == pytest.approx(2.0)  # type: ignore[index]
    lat = res["mean_latency_s"]
    assert lat["KF/nis"]["n"] == 1 and lat["KF/nis"]["diff"] == pytest.approx(-2.0)  # type: ignore[index]
    assert "MDTS/trace-window" not in res["resets_per_h"]  # type: ignore[operator]
    assert "KF/nis" in compare.latex(res)


def test_a_replay_folder_is_one_recording(tmp_path: Path) -> None:
    f = tmp_path / "replay"
    f.mkdir()
    cols = "approach,detector,lid_detected,lid_latency_mean_s,object_detected,object_latency_mean_s"
    (f / "metrics.csv").write_text(
        f"{cols},false_alarms_per_hour,syncs_per_hour\nMDTS,nis,2,13,1,40,0,300\nKF,nis,2,11,0,,3.0,1200\n",
        encoding="utf-8",
    )
    (f / "alarms.csv").write_text("approach,detector,time_s\n", encoding="utf-8")
    res = compare.compare([f], "MDTS/nis")
    assert res["mean_latency_s"]["MDTS/nis"]["mean"] == pytest.approx((2 * 13 + 40) / 3)  # type: ignore[index]
    assert res["false_alarms_per_h"]["KF/nis"]["diff"] == pytest.approx(3.0)  # type: ignore[index]
    old = tmp_path / "old"  # a replay folder from before metrics.csv
    old.mkdir()
    (old / "alarms.csv").write_text("approach,detector,time_s\n", encoding="utf-8")
    with pytest.raises(TwinbenchError, match="no metrics.csv"):
        compare.compare([old], None)
