"""twinbench.output.results: atomic results folders, the CSV contracts, JSON."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from twinbench.core.errors import TwinbenchError
from twinbench.output import results

SWITCH_HEADER = "approach,run,switch,time_s,perceived,actual,error"
UNCERTAINTY_HEADER = "approach,run,time_s,sigma_reading,sigma_model,sigma_fused"


# ---------------------------------------------------------------------------------------------
# atomic folders


def leftovers(parent):
    return sorted(p.name for p in parent.iterdir())


def test_atomic_dir_success(tmp_path):
    target = tmp_path / "out"
    with results.atomic_dir(target) as scratch:
        assert scratch != target and not target.exists()
        results.write_text(scratch, "a.txt", "hello\n")
    assert (target / "a.txt").read_text() == "hello\n"
    assert leftovers(tmp_path) == ["out"]


def test_atomic_dir_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(RuntimeError, match="boom"):
        with results.atomic_dir(target) as scratch:
            results.write_text(scratch, "a.txt", "half")
            raise RuntimeError("boom")
    assert not target.exists()
    assert leftovers(tmp_path) == []  # no hidden scratch (.out.twinbench-scratch-*) either


def test_atomic_dir_leaves_nothing_on_keyboard_interrupt(tmp_path):
    target = tmp_path / "nested" / "out"
    with pytest.raises(KeyboardInterrupt):
        with results.atomic_dir(target):
            raise KeyboardInterrupt
    assert not target.exists()
    assert leftovers(tmp_path / "nested") == []


def test_atomic_dir_refuses_non_empty_folder(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    (target / "keep.txt").write_text("precious")
    with pytest.raises(TwinbenchError, match="not empty"):
        with results.atomic_dir(target):
            pytest.fail("must not get here")
    assert (target / "keep.txt").read_text() == "precious"
    assert leftovers(tmp_path) == ["out"]


def test_atomic_dir_refuses_a_file(tmp_path):
    target = tmp_path / "out"
    target.write_text("x")
    with pytest.raises(TwinbenchError):
        with results.atomic_dir(target):
            pass


def test_atomic_dir_accepts_empty_existing_folder(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    with results.atomic_dir(target) as scratch:
        results.write_text(scratch, "b.txt", "ok")
    assert (target / "b.txt").read_text() == "ok"


# ---------------------------------------------------------------------------------------------
# CSV contracts


@pytest.fixture
def traces(trace_factory):
    nan = np.nan
    pt = trace_factory(
        approach="PT",
        command=np.array([[1, 1, 0], [0, 1, 1]]),
        true_t=np.array([[20.0, 30.0, 55.5], [40.0, 34.9, 36.0]]),
        perceived_t=np.array([[20.25, 30.0, 55.125], [40.0, 34.5, 36.0]]),
        sigma_reading=np.full((2, 3), 0.2041241452319315),
    )
    mdts = trace_factory(
        approach="MDTS",
        command=np.array([[1, 0, 0]]),
        true_t=np.array([[20.0, 56.0, 50.0]]),
        perceived_t=np.array([[20.1, 55.9, 50.0]]),
        sigma_reading=np.full((1, 3), 0.2041241452319315),
        sigma_model=np.array([[0.006, 0.1, nan]]),
        sigma_fused=np.array([[0.00599, 0.09, nan]]),
    )
    return [pt, mdts]


def test_switch_errors_csv(traces):
    text = results.switch_errors_csv(traces)
    lines = text.splitlines()
    assert lines[0] == SWITCH_HEADER + ",actuator"  # the actuator column extends the contract at the end
    assert ",".join(results.SWITCH_COLUMNS) == SWITCH_HEADER
    rows = list(csv.DictReader(io.StringIO(text)))
    assert [(r["approach"], r["run"], r["switch"]) for r in rows] == [
        ("PT", "0", "0"),
        ("PT", "0", "1"),
        ("PT", "1", "0"),
        ("MDTS", "0", "0"),
        ("MDTS", "0", "1"),
    ]
    first = rows[0]
    assert float(first["time_s"]) == 0.0
    assert float(first["perceived"]) == 20.25 and float(first["actual"]) == 20.0
    assert float(first["error"]) == pytest.approx(0.25)
    assert float(rows[1]["time_s"]) == 6.0 and float(rows[1]["error"]) == pytest.approx(-0.375)
    for r in rows:
        assert float(r["error"]) == pytest.approx(float(r["perceived"]) - float(r["actual"]), abs=1e-12)


def test_uncertainty_csv_with_blank_fields(traces):
    text = results.uncertainty_csv(traces)
    lines = text.splitlines()
    assert lines[0] == UNCERTAINTY_HEADER
    assert ",".join(results.UNCERTAINTY_COLUMNS) == UNCERTAINTY_HEADER
    assert len(lines) == 1 + 2 * 3 + 1 * 3
    rows = list(csv.DictReader(io.StringIO(text)))
    pt0 = rows[0]
    assert (pt0["approach"], pt0["run"], float(pt0["time_s"])) == ("PT", "0", 0.0)
    assert float(pt0["sigma_reading"]) == 0.2041241452319315  # round-trips exactly
    assert pt0["sigma_model"] == "" and pt0["sigma_fused"] == ""
    assert lines[1] == "PT,0,0.0,0.2041241452319315,,"
    md = [r for r in rows if r["approach"] == "MDTS"]
    assert [r["sigma_model"] for r in md] == ["0.006", "0.1", ""]
    assert [r["sigma_fused"] for r in md] == ["0.00599", "0.09", ""]
    assert [r["time_s"] for r in md] == ["0.0", "3.0", "6.0"]


def test_csv_of_no_traces_is_the_header():
    assert results.switch_errors_csv([]) == SWITCH_HEADER + ",actuator\n"
    assert results.uncertainty_csv([]) == UNCERTAINTY_HEADER + "\n"


# ---------------------------------------------------------------------------------------------
# JSON


def test_dumps_converts_nan_arrays_and_dataclasses():
    from twinbench.system.sensors import AveragedSensor

    text = results.dumps({"a": np.array([1.0, 2.0]), "b": float("nan"), "c": np.float64(3.5), "s": AveragedSensor()})
    obj = json.loads(text)
    assert obj == {
        "a": [1.0, 2.0],
        "b": None,
        "c": 3.5,
        "s": {"half_width_c": 0.5, "n_sensors": 2, "quantisation_c": 0.0, "period_s": 0.0},
    }


def test_manifest_records_seed_and_versions():
    m = results.manifest({"runs": 2}, 1234, ["twinbench", "reproduce", "paper"])
    assert m["seed_entropy"] == 1234
    assert m["package"] == "twinbench"
    assert m["command"] == ["twinbench", "reproduce", "paper"]
    assert m["resolved"] == {"runs": 2}
    assert set(results.DEPENDENCIES) <= set(m["dependencies"])
    json.loads(results.dumps(m))  # serialisable


def test_default_out_dir_is_fresh(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    first = results.default_out_dir("paper")
    assert first.parent.name == "results" and first.name.startswith("paper-")
    first.mkdir(parents=True)
    second = results.default_out_dir("paper")
    assert second != first and not second.exists()
