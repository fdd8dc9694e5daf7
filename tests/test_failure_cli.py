"""``twinbench reproduce failure``: the failure experiment end to end, and its trade-off sweep.

The full trade-off sweep (six detector curves x 6-7 thresholds x 2 cases of 2500 s runs) takes
minutes on a small shared machine, so the command runs in-process with a one-point grid per
detector (``failure.SWEEPS`` patched); :func:`failure.tradeoff` is checked on its own with a tiny
grid. The kernels run single-threaded (see tests/test_runner.py).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json

import numpy as np
import pytest

from twinbench import cli
from twinbench.analysis import alarms
from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness
from twinbench.studies import failure
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario

TINY = {"consistency": ("r", (0.05,)), "nis": ("gate", (6.635,)), "cusum": ("h", (8.0,))}
DETECTIONS_HEAD = "approach,detector,run,fault,fault_time_s,alarm_time_s,latency_s,case"


pytestmark = pytest.mark.usefixtures("one_numba_thread")


@pytest.fixture(scope="module")
def failure_run(tmp_path_factory, one_numba_thread):
    """``twinbench reproduce failure --runs 2 --sweep-runs 2 --out DIR --quiet`` (tiny sweep grid)."""
    out = tmp_path_factory.mktemp("failure") / "res"
    mp = pytest.MonkeyPatch()
    mp.setattr(failure, "SWEEPS", TINY)
    buf, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
            code = cli.main(["reproduce", "failure", "--runs", "2", "--sweep-runs", "2", "--out", str(out), "--quiet"])
    finally:
        mp.undo()
    return code, buf.getvalue(), err.getvalue(), out


def rows(path):
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_failure_command_writes_its_folder(failure_run):
    code, out, err, folder = failure_run
    assert code == 0, err
    assert err == ""
    names = {p.name for p in folder.iterdir()}
    assert names == {
        "detections.csv",
        "tradeoff.csv",
        "summary.json",
        "manifest.json",
        "failure.png",
        "failure.svg",
        "detector_tradeoff.png",
        "detector_tradeoff.svg",
    }
    for png in ("failure.png", "detector_tradeoff.png"):
        assert (folder / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "reference" in out and "MDTS/consistency" in out and "results in" in out
    assert not [p for p in folder.parent.iterdir() if ".twinbench-scratch-" in p.name]


def test_failure_detections(failure_run):
    folder = failure_run[3]
    text = (folder / "detections.csv").read_text(encoding="utf-8")
    assert text.splitlines()[0] == DETECTIONS_HEAD
    det = rows(folder / "detections.csv")
    configs = failure.default_configs()
    assert len(det) == 3 * len(configs) * 2  # 3 cases x configs x 2 runs
    assert {r["fault"] for r in det} == {"insulation_loss", "none"}
    assert {r["case"] for r in det} == {"reference", "none", "small"}  # the case names every row
    assert all((r["case"] == "none") == (r["fault"] == "none") for r in det)
    for r in det:
        if r["fault"] == "none":
            assert r["fault_time_s"] == "" and r["latency_s"] == ""
        else:
            assert r["fault_time_s"] == "600"
    # PT has no detector and never alarms
    assert all(r["alarm_time_s"] == "" for r in det if r["approach"] == "PT")


def test_failure_summary(failure_run):
    folder = failure_run[3]
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    assert {"reference", "none", "small", "tradeoff"} <= set(summary)
    ref = summary["reference"]
    keys = {f"{c.approach}/{c.detector}" for c in failure.default_configs()}
    assert set(ref) == keys and set(summary["none"]) == keys
    # the paper's point: MDTS with consistency detects the broken box and stops heating; PT does not
    m = ref["MDTS/consistency"]
    assert m["detected_within_deadline"] == 2 and m["missed"] == 0 and m["alarms_before_fault"] == 0
    assert 0 <= m["latency_median_s"] <= failure.DEADLINE_S
    assert m["stopped_fusing_after_alarm"] is True
    pt = ref["PT/none"]
    assert pt["detected_within_deadline"] == 0 and pt["missed"] == 2
    assert pt["heater_energy_after_fault_kj_mean"] > 10 * m["heater_energy_after_fault_kj_mean"]
    # fault-free runs: the paper's detector raises no false alarm
    assert summary["none"]["MDTS/consistency"]["false_alarms"] == 0
    assert summary["none"]["MDTS/consistency"]["false_alarms_per_hour"] == 0.0
    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["command"][:3] == ["twinbench", "reproduce", "failure"]
    assert manifest["resolved"]["runs"] == 2 and manifest["resolved"]["deadline_s"] == failure.DEADLINE_S


def test_failure_tradeoff_csv(failure_run):
    folder = failure_run[3]
    lines = (folder / "tradeoff.csv").read_text(encoding="utf-8").splitlines()
    assert lines[0] == ",".join(failure.TRADEOFF_COLUMNS)
    tr = rows(folder / "tradeoff.csv")
    assert {(r["approach"], r["detector"]) for r in tr} == {
        (a, d) for a in ("MDTS", "BKF") for d in ("consistency", "nis", "cusum")
    }
    assert all(r["runs"] == "2" for r in tr)
    for r in tr:
        assert int(r["detected"]) + int(r["missed"]) + int(r["alarms_before_fault"]) == 2


def test_failure_out_not_empty(tmp_path, capsys):
    out = tmp_path / "full"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert cli.main(["reproduce", "failure", "--runs", "1", "--out", str(out), "--quiet", "--no-sweep"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "not empty" in err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_tradeoff_tiny_grid(monkeypatch):
    """failure.tradeoff on a 2-point grid of two MDTS detectors, checked against direct runs."""
    grid = {"consistency": ("r", (0.05, 0.5)), "nis": ("gate", (2.0, 6.635))}
    monkeypatch.setattr(failure, "SWEEPS", grid)
    base = paper_scenario(plants.paper(), 900.0)
    notes: list[str] = []
    out = failure.tradeoff(base, (("MDTS", "consistency"), ("MDTS", "nis")), 2, 0, notes.append)
    assert [(r["detector"], r["parameter"], r["value"]) for r in out] == [
        ("consistency", "r", 0.05),
        ("consistency", "r", 0.5),
        ("nis", "gate", 2.0),
        ("nis", "gate", 6.635),
    ]
    assert len(notes) == 4 and all("trade-off" in n for n in notes)
    for r in out:
        assert set(r) == set(failure.TRADEOFF_COLUMNS)
        assert r["approach"] == "MDTS" and r["runs"] == 2
        det = failure.swept_detector(r["detector"], r["value"])
        clean = harness.run(base, failure.approach("MDTS"), 2, 0, det)
        assert r["false_alarms_per_hour"] == alarms.false_alarm_summary(clean)["false_alarms_per_hour"]
    # a looser threshold alarms at least as early on the small fault
    c = {r["value"]: r for r in out if r["detector"] == "consistency"}
    assert c[0.05]["detected"] + c[0.05]["alarms_before_fault"] <= c[0.5]["detected"] + c[0.5]["alarms_before_fault"]
    text = failure.tradeoff_csv(out)
    assert text.splitlines()[0] == ",".join(failure.TRADEOFF_COLUMNS)
    assert len(text.splitlines()) == 5


def test_swept_detector_kinds():
    assert failure.swept_detector("consistency", 0.4).p2 == 0.4
    assert failure.swept_detector("nis", 3.0).p1 == 3.0
    assert failure.swept_detector("cusum", 2.0).p1 == 2.0


def test_sweep_by_replayed_alarms_equals_one_run_per_threshold(monkeypatch: pytest.MonkeyPatch) -> None:
    """failure.tradeoff (detectors replayed on detector-free runs) = one closed loop per threshold."""

    from twinbench.engines import harness as hn
    from twinbench.studies import failure as fl
    from twinbench.system import plants as pl

    monkeypatch.setattr(
        fl, "SWEEPS", {"consistency": ("r", (0.05, 0.9)), "nis": ("gate", (1.0, 6.635)), "cusum": ("h", (0.5, 8.0))}
    )
    sc = hn.paper_scenario(pl.paper(), 750.0)
    pairs = (("MDTS", "consistency"), ("MDTS", "cusum"), ("BKF", "nis"), ("BKF", "cusum"))
    fast = fl.tradeoff(sc, pairs, 3, 2)
    assert fast == fl.tradeoff_full(sc, pairs, 3, 2)
    assert any(r["detected"] for r in fast) and any(r["false_alarms_per_hour"] for r in fast)


def test_approaches_run_only_those_with_the_same_numbers(failure_run, tmp_path, capsys):
    out = tmp_path / "mdts"
    mp = pytest.MonkeyPatch()
    mp.setattr(failure, "SWEEPS", TINY)
    try:
        argv = ["reproduce", "failure", "--runs", "2", "--sweep-runs", "2", "--approaches", "mdts", "--out", str(out)]
        assert cli.main([*argv, "--quiet"]) == 0
    finally:
        mp.undo()
    capsys.readouterr()
    assert {r["approach"] for r in rows(out / "detections.csv")} == {"MDTS"}
    assert {r["approach"] for r in rows(out / "tradeoff.csv")} == {"MDTS"}
    mine = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    full = json.loads((failure_run[3] / "summary.json").read_text(encoding="utf-8"))
    for case in ("reference", "none", "small"):
        assert set(mine[case]) == {k for k in full[case] if k.startswith("MDTS/")}
        for k, s in mine[case].items():  # the same numbers as in the run of every approach
            assert {a: v for a, v in s.items() if a != "wall_time_s"} == {
                a: v for a, v in full[case][k].items() if a != "wall_time_s"
            }
    # a failure folder: report reads it, compare pairs its detections
    assert cli.main(["report", str(out)]) == 0
    assert "Kind: `failure`" in (out / "report.md").read_text(encoding="utf-8")
    capsys.readouterr()
    assert cli.main(["compare", str(out)]) == 0
    assert "MDTS/nis@case=reference" in capsys.readouterr().out


def test_compare_pairs_a_failure_folders_latencies(failure_run) -> None:
    """Per case, approach and detector, from detections.csv: latency = alarm − fault time, its
    paired difference against a reference label on the same runs; fault-free runs have none."""
    from twinbench.analysis import compare

    folder = failure_run[3]
    det = rows(folder / "detections.csv")
    lat = {(r["approach"], r["detector"], r["case"], r["run"]): r["latency_s"] for r in det}
    ref = "MDTS/consistency@case=reference"
    res = compare.compare([folder], ref, metrics=["latency_s"])
    block = res["latency_s"]
    assert isinstance(block, dict)
    for label in ("MDTS/nis@case=reference", "MDTS/consistency@case=small"):
        app_det, case = label.split("@case=")
        app, d = app_det.split("/")
        got = [float(lat[(app, d, case, str(r))]) for r in range(2)]
        want = [float(lat[("MDTS", "consistency", "reference", str(r))]) for r in range(2)]
        assert block[label]["mean"] == pytest.approx(np.mean(got))
        assert block[label]["diff"] == pytest.approx(np.mean(np.subtract(got, want)))
    assert "MDTS/nis@case=none" not in block  # no fault: no latency, no row
    with pytest.raises(TwinbenchError, match="not among"):
        compare.compare([folder], ref, metrics=["latency"])
