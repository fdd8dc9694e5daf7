"""The upstream incubator's anomaly rule as a detector (closed form, the Kalman posterior it reads,
where it runs) and ``twinbench reproduce realdata`` on a short subset of the recordings."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.core.errors import TwinbenchError
from twinbench.data import recordings as data
from twinbench.detectors import base as detectors
from twinbench.engines import harness
from twinbench.estimators.approaches import approach
from twinbench.experiments import spec
from twinbench.studies import realdata, replay
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario

DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "incubator"
needs_data = pytest.mark.skipif(not DATA_DIR.is_dir(), reason=f"recordings not found at {DATA_DIR}")


def _alarms(det: detectors.UpstreamResidual, nu: np.ndarray, s: float = 2.0, sigma_y: float = 1.0) -> list[int]:
    """Ticks at which ``det`` alarms on one run whose innovations y − x⁻ are ``nu`` (x⁻ = 0, S = ``s``)."""
    state = det.init(1)
    out = []
    for k, v in enumerate(nu.tolist()):
        sig = detectors.DetectorSignals(k, 3.0 * k, np.array([v]), sigma_y, np.zeros(1), np.ones(1), np.array([s]))
        state, a = det.step(state, sig)
        if a[0]:
            out.append(k)
    return out


def test_fires_at_the_second_consecutive_sample_at_or_above_the_threshold() -> None:
    # S = 2, σ_y = 1: the posterior residual y − x⁺ = (σ_y²/S)·ν = ν/2, so ν = 4 is exactly 2 °C
    eps = 1e-9
    below = 4.0 - 2 * eps  # 2 − ε after the update
    nu = np.array([4.0, 0.0, 4.0, 4.0, below, below, below, -4.0, -4.0, 5.0])
    det = detectors.detector("upstream")
    assert isinstance(det, detectors.UpstreamResidual)
    assert (det.threshold_c, det.n_consecutive, det.posterior) == (2.0, 2, True)
    # tick 0 alone arms it, tick 1 disarms; 2–3 fire at 3; 4–6 (threshold − ε) never; −4, −4 at 8; 5 keeps it
    assert _alarms(det, nu) == [3, 8, 9]
    assert _alarms(det, np.full(20, below)) == []
    assert _alarms(det, np.array([4.0, 4.0, 4.0])) == [1, 2]  # in closed loop the first one latches
    three = detectors.upstream(n_consecutive=3)
    assert _alarms(three, nu) == [9]
    # the prior residual ν itself: ν = 3.0 is above 2 on its own
    prior = dataclasses.replace(det, posterior=False)
    assert _alarms(prior, np.array([1.999, 2.0, 2.0, 3.0])) == [2, 3]


def test_ticks_without_evidence_hold_the_count() -> None:
    det = detectors.upstream()
    state = det.init(2)
    seen = []
    for k, (x, s) in enumerate(((0.0, 2.0), (np.nan, 2.0), (0.0, 0.0), (0.0, 2.0))):
        sig = detectors.DetectorSignals(k, 3.0 * k, np.full(2, 4.0), 1.0, np.array([x, 4.0]), np.ones(2), np.full(2, s))
        state, a = det.step(state, sig)
        seen.append(a.tolist())
    # run 0: evidence at ticks 0 and 3 only -> alarm at 3; run 1: ν = 0 throughout
    assert seen == [[False, False], [False, False], [False, False], [True, False]]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"threshold_c": 0.0}, "threshold_c"), ({"n_consecutive": 0}, "n_consecutive"), ({"n_consecutive": 1.5}, "whole")],
)
def test_bad_settings_are_one_error(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(TwinbenchError, match=match):
        detectors.upstream(**kwargs)  # type: ignore[arg-type]


def test_the_posterior_is_the_kalman_filters_own() -> None:
    """On the KF's closed-loop signals (R = σ_y²), (σ_y²/S)·ν is y − x⁺ of the filter itself."""
    sc = paper_scenario(plants.preset("incubator"), 300.0)
    tr = harness.run(sc, approach("BKF"), 2, 5)
    det = detectors.upstream()
    for k in range(1, tr.reading.shape[1]):
        sig = detectors.DetectorSignals(
            k, 3.0 * k, tr.reading[:, k], sc.sensor.sigma_c, tr.model_t[:, k], tr.sigma_model[:, k],
            tr.innovation_var[:, k],
        )  # fmt: skip
        np.testing.assert_allclose(det.residual(sig), np.abs(tr.reading[:, k] - tr.perceived_t[:, k]), atol=1e-9)


def test_registered_where_the_python_detectors_run() -> None:
    assert detectors.REGISTRY.entry("upstream").builtin
    assert "upstream" not in detectors.DETECTORS  # the compiled kernels' set is unchanged
    assert spec.runs_detector(approach("BKF"), "upstream")
    assert not spec.runs_detector(approach("MDTS"), "upstream")
    up = detectors.detector("upstream")
    assert replay.runs_detector("KF", up) and replay.runs_detector("MDTS-L", up)
    assert not replay.runs_detector("MDTS", up) and not replay.runs_detector("VKF", up)
    assert {"upstream", "upstream-noreinit"} <= set(realdata.default_detectors())


@needs_data
def test_in_replay_it_reads_the_kfs_posterior() -> None:
    rec = data.load(DATA_DIR / "20210122_lid_opening_kalman" / "lid_opening_experiment_jan_2021.csv")
    sig = replay.alarm_free(rec, plants.preset("incubator-2021"), ("KF",))["KF"]
    over = np.abs(sig.reading - sig.perceived_x) >= 2.0  # the posterior residual, straight from the filter
    first = int(np.flatnonzero(over[1:] & over[:-1])[0]) + 1
    assert replay.first_alarm(sig, detectors.detector("upstream"), 0.5 / math.sqrt(3) / math.sqrt(2)) == first


@needs_data
def test_without_reinitialisation_the_filter_runs_as_if_unwatched() -> None:
    """``upstream-noreinit``: an alarm only re-arms the detector, so the KF is the alarm-free KF and
    the alarms are the rule applied to its posterior residual, the count restarting after each."""
    rec = data.load(DATA_DIR / "20210122_lid_opening_kalman" / "lid_opening_experiment_jan_2021.csv")
    preset = plants.preset("incubator-2021")
    free = replay.alarm_free(rec, preset, ("KF",))["KF"]
    plain = detectors.detector("upstream-noreinit")
    assert isinstance(plain, detectors.UpstreamResidual) and not plain.resync_on_alarm
    got = replay.run(rec, preset, "KF", plain)
    assert np.array_equal(got.perceived_x, free.perceived_x) and np.array_equal(got.prior_x, free.prior_x)
    want, count = [], 0
    for k, r in enumerate(np.abs(free.reading - free.perceived_x).tolist()):
        count = count + 1 if r >= 2.0 else 0
        if count >= 2:
            want.append(k)
            count = 0
    assert np.flatnonzero(got.alarm).tolist() == want and len(want) >= 2
    reinit = replay.run(rec, preset, "KF", detectors.detector("upstream"))
    first = want[0]
    assert np.flatnonzero(reinit.alarm)[0] == first and reinit.perceived_x[first] == rec.box_c[first]
    assert got.perceived_x[first] != rec.box_c[first]
    # the filter updated at every sample, alarms included; with the re-arm rule not at the alarms
    assert replay.syncs_of(got) == rec.n_samples
    assert replay.syncs_of(reinit) == rec.n_samples - int(reinit.alarm.sum())


SUBSET = "lid-2021,random-2020-2"
APPROACHES = "KF,MDTS,MDTS-L"
DETECTORS = "nis,upstream"


@pytest.fixture(scope="module")
def realdata_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not DATA_DIR.is_dir():
        pytest.skip(f"recordings not found at {DATA_DIR}")
    out = tmp_path_factory.mktemp("rd") / "out"
    argv = ["reproduce", "realdata", "--recordings", SUBSET, "--approaches", APPROACHES]
    assert cli.main([*argv, "--detectors", DETECTORS, "--out", str(out), "--quiet"]) == 0
    return out


@needs_data
def test_realdata_rows_columns_and_values(realdata_out: Path) -> None:
    text = (realdata_out / "realdata.csv").read_text(encoding="utf-8")
    assert text.splitlines()[0] == ",".join(realdata.COLUMNS)
    rows = list(csv.DictReader(text.splitlines()))
    assert len(rows) == 2 * 3 * 2
    assert {(r["recording"], r["approach"], r["detector"]) for r in rows} == {
        (n, a, d) for n in SUBSET.split(",") for a in APPROACHES.split(",") for d in DETECTORS.split(",")
    }
    for r in rows:
        lid = r["recording"] == "lid-2021"
        assert r["events"] == ("2" if lid else "0")
        if (r["approach"], r["detector"]) == ("MDTS", "upstream"):  # not run: the compiled twin
            assert [r[c] for c in realdata.COLUMNS[4:]] == ["", "", "", ""]
            continue
        assert math.isfinite(float(r["false_alarms_per_h"])) and float(r["false_alarms_per_h"]) >= 0
        assert math.isfinite(float(r["resets_per_h"])) and float(r["resets_per_h"]) >= 0
        if lid:
            assert 0 <= int(r["detected"]) <= 2
            assert (r["mean_latency_s"] == "") == (r["detected"] == "0")
        else:
            assert r["detected"] == r["mean_latency_s"] == ""
    kf = {(r["recording"], r["detector"]): r for r in rows if r["approach"] == "KF"}
    assert float(kf[("lid-2021", "nis")]["resets_per_h"]) > 1000  # a KF takes every reading (~1200/h at 3 s)
    man = json.loads((realdata_out / "manifest.json").read_text(encoding="utf-8"))
    assert [r["preset"] for r in man["resolved"]["recordings"]] == ["incubator-2021", "incubator-2021"]
    assert (realdata_out / "realdata.png").is_file()


@needs_data
def test_the_report_tables_the_pooled_figures(
    realdata_out: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pool = json.loads((realdata_out / "summary.json").read_text(encoding="utf-8"))["realdata"]["pooled"]
    rows = list(csv.DictReader((realdata_out / "realdata.csv").open(encoding="utf-8")))
    kf = next(p for p in pool if (p["approach"], p["detector"]) == ("KF", "nis"))
    per = [r for r in rows if (r["approach"], r["detector"]) == ("KF", "nis")]
    assert kf["events"] == sum(int(r["events"]) for r in per) == 2  # the lid run's two windows
    assert kf["false_alarms"] == pytest.approx(kf["false_alarms_per_h"] * kf["outside_h"])
    assert cli.main(["report", str(realdata_out)]) == 0
    md = (realdata_out / "report.md").read_text(encoding="utf-8")
    assert "Kind: `realdata`" in md and "realdata.png" in md
    line = next(x for x in md.splitlines() if x.startswith("| KF/nis |"))
    assert line.split("|")[2].strip() == f"{kf['detected']}/2"
    assert line.split("|")[4].strip() == f"{kf['false_alarms_per_h']:.2f}"
    # its figure is the study's: --approaches there, a one-line refusal here
    capsys.readouterr()
    assert cli.main(["report", str(realdata_out), "--approaches", "KF"]) == 2
    assert "redraws no figure of a 'realdata' folder" in capsys.readouterr().err
    # a summary.json without a pooled figure: one line naming it, the copy's report not written
    broken = tmp_path / "broken"
    shutil.copytree(realdata_out, broken)
    text = json.loads((broken / "summary.json").read_text(encoding="utf-8"))
    del text["realdata"]["pooled"][0]["resets_per_h"]
    (broken / "summary.json").write_text(json.dumps(text), encoding="utf-8")
    (broken / "report.md").unlink()
    assert cli.main(["report", str(broken)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "realdata.pooled" in err and "resets_per_h" in err
    assert not (broken / "report.md").exists()


@needs_data
@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--recordings", "nope"], "unknown recording 'nope'"),
        (["--recordings", "lid-2021-events"], "not a temperature recording"),
        (["--recordings", "uniform-2020"], "no room sensor"),
        (["--recordings", "lid-2021,lid-2021"], "listed twice"),
        (["--approaches", "KF,bogus"], "bogus"),
        (["--detectors", "nis,bogus"], "bogus"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str], match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["reproduce", "realdata", *argv, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and len(err.splitlines()) == 1 and match in err
    assert not (tmp_path / "o").exists()


@needs_data
def test_thresholds_tuned_on_training_recordings_are_bracketed_and_left_out_of_the_table(tmp_path: Path) -> None:
    out = tmp_path / "tuned"
    common = ["reproduce", "realdata", "--approaches", APPROACHES, "--detectors", DETECTORS, "--quiet"]
    both = ["--recordings", SUBSET, "--tune-on", "random-2020-2", "--out", str(tmp_path / "no")]
    assert cli.main([*common, *both]) == 2 and not (tmp_path / "no").exists()  # tune and evaluate apart
    assert cli.main([*common, "--recordings", "lid-2021", "--tune-on", "random-2020-2", "--out", str(out)]) == 0
    man = json.loads((out / "manifest.json").read_text(encoding="utf-8"))["resolved"]
    assert [r["name"] for r in man["recordings"]] == ["lid-2021"] and man["settings"]["tuned_on"] == ["random-2020-2"]
    tuned, not_tuned = man["settings"]["thresholds"], man["settings"]["not_tuned"]
    rec = data.load(data.known_path("random-2020-2"))
    preset = replay.resolve_preset("incubator-2021")
    for label, t in tuned.items():
        a, d = label.split("/")
        if d not in replay.SWEEP_GRIDS:
            continue  # no grid: the default, not a tuned value
        grid = replay.SWEEP_GRIDS[d][1]
        i = grid.index(t["threshold"])
        free = replay.alarm_free(rec, preset, (a,))[a]
        sy = replay.sigma_y(preset, replay.ReplayConfig())
        # bracketed: no alarm on the training recording at the choice, one at the next grid value
        assert replay.first_alarm(free, replay.with_threshold(d, grid[i]), sy) < 0
        assert replay.first_alarm(free, replay.with_threshold(d, grid[i + 1]), sy) >= 0
    rows = {(r["approach"], r["detector"]): r for r in csv.DictReader(open(out / "realdata.csv", encoding="utf-8"))}
    for label in not_tuned:  # an edge is never reported as tuned: its row is blank
        assert [rows[tuple(label.split("/"))][c] for c in realdata.COLUMNS[4:]] == ["", "", "", ""]  # type: ignore[index]
    assert tuned or not_tuned


def test_era_presets() -> None:
    by_name = {r.name: realdata.era_preset(r) for r in realdata.temperature_recordings()}
    assert by_name["lid-2021"] == by_name["tuning-2020"] == "incubator-2021"
    assert by_name["calibration-2023"] == by_name["tempeh-2023"] == "incubator"
    assert "currents-2023" not in by_name and "lid-2021-events" not in by_name
