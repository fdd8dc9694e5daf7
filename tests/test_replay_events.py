"""Replay's per-event metrics: lid and object windows, false alarms outside them, syncs per hour; the CLI's new files."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.data.recordings import Events
from twinbench.studies import replay

sys.path.insert(0, str(Path(__file__).parent))
from test_replay import _synthetic, _write_csv, replay_argv

EVENTS = Events(
    np.array([100.0, 160.0, 400.0, 600.0, 800.0]),
    ("open", "close", "add", "remove", "note"),
    Path("events"),
    ("lid_open", "lid_close", "object_add", "object_remove", "set_temperature_desired"),
)


def _signals(approach: str, alarm_at: tuple[float, ...], resets_at: tuple[float, ...] = ()) -> replay.Signals:
    t = np.arange(0.0, 3600.0 + 1.0, 5.0)
    z = np.zeros(t.shape)
    return replay.Signals(
        approach, "nis", t, z, z, z, z, z, z, np.isin(t, alarm_at), np.isin(t, resets_at).astype(np.int64)
    )


def test_latency_per_lid_and_object_window_and_false_alarms_outside_all() -> None:
    sig = _signals("MDTS", (50.0, 110.0, 205.0, 450.0, 700.0, 900.0), resets_at=(5.0, 10.0, 15.0))
    m = replay.window_metrics(sig, EVENTS, margin_s=60.0)
    lid, obj, change = (w for w in m.windows)
    assert (change.label, change.start_s, change.latency_s, change.alarms_in_window) == ("setpoint", 800.0, None, 0)
    assert (lid.label, lid.latency_s, lid.alarms_in_window) == ("lid", 10.0, 2)  # 110 and 205 (<= 160 + 60)
    assert (obj.label, obj.latency_s, obj.alarms_in_window) == ("object", 50.0, 1)  # 700 is after 600 + 60
    assert m.alarms == 6 and m.false_alarms == 3  # 50, 700, 900; the annotation at 800 opens no window
    outside_h = (3600.0 - (220.0 - 100.0) - (660.0 - 400.0)) / 3600.0
    assert m.outside_h == pytest.approx(outside_h)
    assert m.false_alarms_per_hour == pytest.approx(3 / outside_h)
    assert m.syncs == 3 and m.syncs_per_hour == pytest.approx(3.0)


def test_summary_and_metrics_count_false_alarms_one_way() -> None:
    """An alarm while an object is in the box is no false alarm in summary.json either (it was,
    with the time the object was in counted as outside)."""
    sig = _signals("MDTS", (50.0, 110.0, 450.0, 830.0, 900.0))
    summ, wm = replay.event_metrics(sig, EVENTS, margin_s=60.0), replay.window_metrics(sig, EVENTS, margin_s=60.0)
    # 50, 830 and 900; 110 in the lid window, 450 the object's; 830 is scored with the set-point
    # change at 800 (its first alarm, 30 s) and stays a false alarm: the model follows a set-point change
    assert summ["false_alarms"] == wm.false_alarms == 3
    assert [(w.label, w.latency_s) for w in wm.windows if w.label == "setpoint"] == [("setpoint", 30.0)]
    assert summ["false_alarms_per_hour"] == pytest.approx(wm.false_alarms_per_hour)
    assert [o["latency_s"] for o in summ["openings"]] == [10.0]  # type: ignore[union-attr]


def test_a_missed_window_and_the_kalman_filters_syncs() -> None:
    kf = replay.window_metrics(_signals("KF", (450.0,)), EVENTS)
    assert kf.windows[0].latency_s is None and kf.windows[1].latency_s == 50.0
    assert kf.syncs == 721 - 1  # every sample but the alarm's: the KF takes each reading
    uadt = replay.window_metrics(_signals("UADT", ()), None)
    assert uadt.windows == () and uadt.syncs == 0 and uadt.false_alarms == 0


def test_cli_replay_new_approaches_metrics_files_and_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = _synthetic(n=260)
    csv = tmp_path / "run.csv"
    t0 = _write_csv(csv, rec)
    ev = tmp_path / "events.csv"
    rows = [
        (300.0, "lid_open"),
        (360.0, "lid_close"),
        (600.0, "object_add"),
        (660.0, "object_remove"),
        (700.0, "set_temperature_desired"),
    ]
    ev.write_text("time,event,code\n" + "".join(f"{t0 + int(t * 1e9)},{c},{c}\n" for t, c in rows))
    out = tmp_path / "out"
    approaches = "MDTS,KF,UADT-L,MDTS-L,VKF,IKF,PKF"
    argv = replay_argv(csv, ev, approaches, out, "--per-event")
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "syncs/h" in text and "obj det" in text
    lines = (out / "metrics.csv").read_text().splitlines()
    assert lines[0].split(",") == list(replay.METRIC_COLUMNS)
    assert len(lines) == 1 + 7 * 4
    rows_ = [dict(zip(replay.METRIC_COLUMNS, line.split(","))) for line in lines[1:]]
    assert {r["approach"] for r in rows_} == set(approaches.split(","))
    assert all(r["syncs_per_hour"] != "" for r in rows_)
    # resets: one definition for every approach (a per-sample KF's updates count, as a plug-in's do)
    assert all(r["resets"] == r["syncs"] for r in rows_)
    assert all(int(r["resets"]) > 0 for r in rows_ if r["approach"] in ("KF", "UKF"))
    assert all(r["lid_windows"] == "1" and r["object_windows"] == "1" for r in rows_)
    lat = (out / "window_latency.csv").read_text().splitlines()
    # a lid, an object and a set-point window per (approach, detector)
    assert lat[0].split(",") == list(replay.LATENCY_COLUMNS) and len(lat) == 1 + 7 * 4 * 3
    assert {line.split(",")[2] for line in lat[1:]} == {"lid", "object", "setpoint"}
