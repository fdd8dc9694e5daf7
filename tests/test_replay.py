"""Open-loop replay: detectors alarm on an injected step; the re-arm rule; settings; output folder."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.data import recordings as data
from twinbench.data.recordings import Events
from twinbench.detectors import base as detectors
from twinbench.studies import calibration, replay
from twinbench.system import plants

sys.path.insert(0, str(Path(__file__).parent))
from test_calibration import heater_blocks

PRESET = plants.incubator()
WINDOWS = ((300.0, 360.0), (600.0, 660.0))


def _synthetic(
    n: int = 300, seed: int = 0, windows: tuple[tuple[float, float], ...] = WINDOWS, drop_c: float = 3.0
) -> data.Recording:
    """The preset's true plant (exact ZOH) under a random heater schedule, read by the averaged
    DS18S20 pair (mean of two U(±0.5) errors) every 3 s with one 9 s gap at sample 50 (two missing
    ticks); readings ``drop_c`` lower inside ``windows``. Few distinct intervals: the Kalman
    models are built once per interval."""
    rng = np.random.default_rng(seed)
    dt = np.full(n - 1, 3.0)
    dt[50] = 9.0
    t = np.r_[0.0, np.cumsum(dt)]
    h = heater_blocks(rng, n, 10, 40)
    tmpl = data.Recording(
        "synthetic", t, np.full(n, 30.0), np.full(n, 21.0), h, Path("synthetic"), 0, data.LAYOUTS["cal2023"]
    )
    rec = calibration.simulate_recording(tmpl, PRESET.truth, 30.0, 0.0, seed)
    y = rec.box_c + rng.uniform(-0.5, 0.5, (n, 2)).mean(axis=1)
    for lo, hi in windows:
        y = np.where((t >= lo) & (t < hi), y - drop_c, y)
    return dataclasses.replace(rec, box_c=y)


def replay_argv(csv: Path, events: Path, approaches: str, out: Path, *more: str) -> list[str]:
    """``twinbench replay`` of a synthetic recording in the 2021 layout (``_write_csv``) with its
    events, from 30 °C, quiet."""
    args = ["--layout", "lid2021", "--approaches", approaches, "--th0", "30", "--out", str(out), "--quiet"]
    return ["replay", str(csv), "--events", str(events), *args, *more]


def _events(windows: tuple[tuple[float, float], ...] = WINDOWS) -> Events:
    times = np.array([v for w in windows for v in w])
    return Events(times, ("open", "close") * len(windows), Path("events"))


CONFIG = replay.ReplayConfig(th0_c=30.0)


@pytest.fixture(scope="module")
def caches() -> dict[str, object]:
    """Kalman models shared by the tests of this module (one per approach)."""
    return {a: replay.model_cache(PRESET, a, CONFIG) for a in replay.APPROACHES}


@pytest.mark.parametrize("approach", ["MDTS", "KF"])
@pytest.mark.parametrize("name", ["nis", "cusum"])
def test_an_injected_step_raises_an_alarm(approach: str, name: str, caches: dict[str, object]) -> None:
    rec = _synthetic(windows=((450.0, 900.0),))
    sig = replay.run(rec, PRESET, approach, detectors.detector(name), CONFIG, caches[approach])  # type: ignore[arg-type]
    times = sig.alarm_times_s
    assert times.size >= 1
    assert 450.0 <= times[0] <= 450.0 + 30.0  # within ten ticks of the step
    assert not np.any(times < 450.0)  # nothing before it


def test_rearm_rule_two_separated_events_two_alarms(caches: dict[str, object]) -> None:
    rec = _synthetic()
    ev = _events()
    for approach in ("MDTS", "KF", "UKF"):
        for name in ("nis", "cusum"):
            sig = replay.run(rec, PRESET, approach, detectors.detector(name), CONFIG, caches[approach])  # type: ignore[arg-type]
            m = replay.event_metrics(sig, ev)
            lat = [e["latency_s"] for e in m["openings"]]  # type: ignore[index]
            assert all(v is not None and v <= 30.0 for v in lat), (approach, name, lat)
            assert m["false_alarms"] == 0, (approach, name, sig.alarm_times_s)
    # the rule itself: at an alarm the approach takes the reading, and σ_T = σ_reading
    sig = replay.run(rec, PRESET, "KF", detectors.detector("cusum"), CONFIG, caches["KF"])  # type: ignore[arg-type]
    k = int(np.flatnonzero(sig.alarm)[0])
    assert sig.perceived_x[k] == rec.box_c[k]
    assert sig.perceived_sigma[k] == pytest.approx(CONFIG.sensor.sigma_c)
    assert abs(sig.prior_x[k + 1] - rec.box_c[k]) < 0.5  # re-synchronised, next prior starts from it


def test_until_the_first_alarm_a_run_equals_the_alarm_free_run() -> None:
    rec = _synthetic()
    free = replay.run(rec, PRESET, "MDTS", detectors.no_detector(), CONFIG)
    sig = replay.run(rec, PRESET, "MDTS", detectors.detector("nis"), CONFIG)
    k = int(np.flatnonzero(sig.alarm)[0])
    np.testing.assert_array_equal(sig.prior_x[: k + 1], free.prior_x[: k + 1])
    assert replay.first_alarm(free, detectors.detector("nis"), CONFIG.sensor.sigma_c) == k
    assert not free.alarm.any()


def test_choose_settings_gives_no_alarm_on_the_tuning_run(caches: dict[str, object]) -> None:
    clean = _synthetic(n=200, seed=3, windows=())
    settings = replay.choose_settings(clean, PRESET, ("MDTS", "KF"), CONFIG)
    assert set(settings) == {(a, d) for a in ("MDTS", "KF") for d in detectors.DETECTORS}
    free = {
        a: replay.run(clean, PRESET, a, detectors.no_detector(), CONFIG, caches[a])  # type: ignore[arg-type]
        for a in ("MDTS", "KF")
    }
    for (a, d), s in settings.items():
        if s.clean:
            assert replay.first_alarm(free[a], s.detector, CONFIG.sensor.sigma_c) == -1
            grid = replay.SWEEP_GRIDS[d][1]
            i = grid.index(s.threshold)
            if i + 1 < len(grid):  # the next, more sensitive value alarms
                assert replay.first_alarm(free[a], replay.with_threshold(d, grid[i + 1]), CONFIG.sensor.sigma_c) >= 0
        assert replay.threshold_of(d, s.detector) == s.threshold


def test_uadt_twin_sigma_grows_and_mdts_resets() -> None:
    rec = _synthetic(n=100, windows=())  # includes the 9 s gap: predicted across, heater held
    uadt = replay.run(rec, PRESET, "UADT", detectors.no_detector(), CONFIG)
    mdts = replay.run(rec, PRESET, "MDTS", detectors.no_detector(), CONFIG)
    assert np.all(np.diff(uadt.prior_sigma) > 0)
    assert mdts.resets.sum() > 0 and mdts.prior_sigma.max() < 0.3 + 0.1
    assert uadt.resets.sum() == 0


def _write_csv(path: Path, rec: data.Recording) -> int:
    t0 = 1_611_326_938_720_290_000
    lines = ["time,t1,time_t1,t2,time_t2,t3,time_t3,average_temperature,heater_on,fan_on,execution_interval,elapsed"]
    for k in range(rec.n_samples):
        t = t0 + int(round(rec.time_s[k] * 1e9))
        y, r = rec.box_c[k], rec.room_c[k]
        lines.append(f"{t},{r:.4f},{t},{y:.4f},{t},{y:.4f},{t},{y:.4f},{bool(rec.heater[k])},False,3,1.0")
    path.write_text("\n".join(lines) + "\n")
    return t0


def test_cli_replay_writes_the_results_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = _synthetic(n=260)
    csv = tmp_path / "run.csv"
    t0 = _write_csv(csv, rec)
    ev = tmp_path / "events.csv"
    ev.write_text(
        "time,event\n"
        + "".join(f'{t0 + int(a * 1e9)},"Lid Opened"\n{t0 + int(b * 1e9)},"Lid Closed"\n' for a, b in WINDOWS)
    )
    out = tmp_path / "out"
    argv = replay_argv(csv, ev, "MDTS,KF", out)
    assert cli.main(argv) == 0
    assert "MDTS" in capsys.readouterr().out
    for f in ("alarms.csv", "summary.json", "manifest.json", "events.csv", "replay.png", "replay.svg"):
        assert (out / f).is_file(), f
    lines = (out / "alarms.csv").read_text().splitlines()
    assert lines[0] == "approach,detector,time_s" and len(lines) > 4
    summ = json.loads((out / "summary.json").read_text())
    assert len(summ["results"]) == 2 * len(detectors.DETECTORS)
    kf_nis = next(r for r in summ["results"] if r["approach"] == "KF" and r["detector"] == "nis")
    assert [e["latency_s"] is not None for e in kf_nis["openings"]] == [True, True]
    # the share of samples with a sync, per hour of the recording (one partial hour here)
    share = (out / "reset_share.csv").read_text(encoding="utf-8").splitlines()
    assert share[0] == ",".join(replay.RESET_SHARE_COLUMNS) and len(share) == 1 + 2 * len(detectors.DETECTORS)
    for line in share[1:]:
        app, det, hour, n, k, frac = line.split(",")
        r = next(r for r in summ["results"] if r["approach"] == app and r["detector"] == det)
        assert hour == "0" and int(n) == rec.n_samples and int(k) == r["resets"]
        assert float(frac) == pytest.approx(int(k) / int(n)) and r["reset_share_by_hour"] == [
            pytest.approx(float(frac))
        ]
    assert cli.main(argv) == 2  # refuses a non-empty output folder
    assert cli.main(["replay", str(csv), "--approaches", "XX", "--out", str(tmp_path / "o2")]) == 2


def test_reset_share_by_hour_counts_each_hours_synced_samples() -> None:
    """Per whole hour from the first sample: MDTS its resets, the KF every sample its alarm does not
    re-synchronise; the last, partial hour is its own row."""
    t = np.arange(0.0, 3 * 3600.0, 600.0) + 100.0  # 18 samples, 6 an hour, from t = 100 s
    resets = np.zeros(t.size, dtype=np.int64)
    resets[[0, 6, 7, 8, 12, 13, 14, 15, 16, 17]] = 1
    nan = np.full(t.size, np.nan)
    alarm = np.zeros(t.size, dtype=bool)
    alarm[[2, 3]] = True
    kw = dict(reading=nan, prior_x=nan, prior_sigma=nan, innovation_var=nan, perceived_x=nan, perceived_sigma=nan)
    mdts = replay.Signals("MDTS", "none", t, alarm=alarm, resets=resets, **kw)
    assert replay.reset_share_by_hour(mdts) == [(0, 6, 1), (1, 6, 3), (2, 6, 6)]
    kf = replay.Signals("KF", "nis", t, alarm=alarm, resets=np.zeros(t.size, dtype=np.int64), **kw)
    assert replay.reset_share_by_hour(kf) == [(0, 6, 4), (1, 6, 6), (2, 6, 6)]
    assert replay.syncs_of(kf) == 16
