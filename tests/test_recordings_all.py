"""Every upstream recording by name (issue 15, item 1): the table against UPSTREAM.sha256, every
copied file loads, both events forms, unknown codes and events outside the recording, the fetch of
an upstream-only file offline, and `data list`."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.core.errors import TwinbenchError
from twinbench.data import fetch
from twinbench.data import recordings as data

DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "incubator"
needs_data = pytest.mark.skipif(not DATA_DIR.is_dir(), reason=f"recordings not found at {DATA_DIR}")
T0 = 1_614_861_000_000_000_000  # ns since the epoch (4 March 2021, as upstream's 20210321 run)
HEADER_2021 = "time,t1,time_t1,t2,time_t2,t3,time_t3,average_temperature,heater_on,fan_on,execution_interval,elapsed"


def _rec(tmp_path: Path, n: int = 100) -> data.Recording:
    """A 2021-layout recording of ``n`` samples 3 s apart starting at :data:`T0`."""
    lines = [HEADER_2021] + [f"{T0 + k * 3_000_000_000},21,0,30,0,31,0,30.5,{k % 2 == 0},False,3,1.0" for k in range(n)]
    p = tmp_path / "r.csv"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return data.load(p, layout="lid2021")


def _events(tmp_path: Path, name: str, lines: list[str]) -> Path:
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


def _s(seconds: float) -> int:
    return T0 + int(seconds * 1e9)


def _coded(tmp_path: Path, name: str, rows: list[tuple[float, str, str]]) -> Path:
    """An events file in the three-column form: (seconds after :data:`T0`, text, code) a row."""
    return _events(tmp_path, name, ["time,event,code"] + [f'{_s(t)},"{text}","{code}"' for t, text, code in rows])


def _load_with_one_warning(
    tmp_path: Path, rows: list[tuple[float, str, str]], rec: data.Recording, capsys: pytest.CaptureFixture[str]
) -> tuple[data.Events, str]:
    """The events file of ``rows`` (:func:`_coded`) loaded against ``rec``, and the one line it printed: a warning."""
    ev = data.load_events(_coded(tmp_path, "ev.csv", rows), rec)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("warning: "), err
    return ev, err[0]


def test_table_knows_every_upstream_csv_once() -> None:
    names = set(data.RECORDINGS)
    assert len(data.RECORDINGS) == 17 and len({(r.folder, r.file) for r in data.RECORDINGS.values()}) == 17
    assert {"lid-2021", "lid-2021-events", "calibration-2023", "tuning-2020", "ramp-2020"} <= names  # contracts
    assert sum(r.upstream_only for r in data.RECORDINGS.values()) == 4
    for r in data.RECORDINGS.values():
        assert r.events is None or data.RECORDINGS[r.events].kind == "events"
        assert (r.layout is None) == (r.kind != "recording") and r.describe_layout()


@needs_data
def test_table_matches_upstream_manifest() -> None:
    manifest = fetch.read_manifest(DATA_DIR / "UPSTREAM.sha256")
    by_path = {f"{r.folder}/{r.file}": r for r in data.RECORDINGS.values()}
    assert len(manifest) == 17 and {m.path for m in manifest} == set(by_path)
    for m in manifest:
        r = by_path[m.path]
        assert (r.sha256, r.size_bytes, r.upstream_only) == (m.sha256, m.size_bytes, m.upstream_only), r.name


@needs_data
@pytest.mark.parametrize("name", [r.name for r in data.RECORDINGS.values() if not r.upstream_only])
def test_every_copied_file_loads_offline(name: str) -> None:
    r = data.RECORDINGS[name]
    path = data.known_path(name, DATA_DIR)
    assert path.is_file() and fetch.sha256_file(path) == r.sha256
    if r.kind == "recording":
        rec = data.load(path)
        assert rec.layout.name == r.layout and rec.n_samples >= data.MIN_SAMPLES
        assert np.all(np.diff(rec.time_s) > 0) and np.all(np.isfinite(rec.box_c))
        if rec.layout.room_column is None:
            assert np.all(np.isnan(rec.room_c))
            with pytest.raises(TwinbenchError, match="no room sensor"):
                data.require_samples(rec, "replay it")
        else:
            assert np.all(np.isfinite(rec.room_c)) and data.require_samples(rec, "replay it") is rec
    elif r.kind == "events":
        owner = next(o for o in data.RECORDINGS.values() if o.events == name)
        ev = data.load_events(path, data.load(data.known_path(owner.name, DATA_DIR)))
        assert ev.time_s.size == len(ev.kind) > 0
    else:
        with pytest.raises(TwinbenchError, match="not a temperature recording") as exc:
            data.load(path)
        assert "\n" not in str(exc.value)
        cur = data.load_currents(path)
        assert cur.time_s.shape == cur.current_a.shape == (11,) and cur.time_s[0] == 0.0
        # the upstream README of 20230605_measure_voltage_current: "The average is: 1.54 A"
        assert float(cur.current_a.mean()) == pytest.approx(1.54, abs=0.005)


@needs_data
def test_uniform_run_has_every_sensor_in_the_box_and_takes_a_room_override() -> None:
    path = data.known_path("uniform-2020", DATA_DIR)
    rec = data.load(path, room_column="t3")
    assert rec.layout.box_columns == ("t1", "t2") and rec.layout.room_column == "t3"
    assert np.all(np.isfinite(rec.room_c))


def test_two_column_form(tmp_path: Path) -> None:
    rec = _rec(tmp_path)
    p = _events(tmp_path, "ev.csv", ["time,event", f'{_s(30)},"Lid Opened"', f'{_s(90)},"Lid Closed"'])
    ev = data.load_events(p, rec)
    assert ev.kind == ("open", "close") and ev.code == ("lid_open", "lid_close")
    assert ev.text == ("Lid Opened", "Lid Closed")
    assert ev.intervals == ev.windows("lid") == ((30.0, 90.0),) and ev.windows("object") == ()
    assert ev.annotations == ()


def test_three_column_form_lid_object_and_set_point(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The shape of upstream's 20210321 file (an object added while the lid is open) and the tempeh set point."""
    rec = _rec(tmp_path)
    p = _coded(
        tmp_path,
        "ev.csv",
        [
            (30, "Lid Opened", "lid_open"),
            (31, "Added a cup of water", "object_add"),
            (90, "Lid Closed", "lid_close"),
            (120, "Set temp desired", "set_temperature_desired"),
            (200, "Lid Opened", "lid_open"),
            (201, "Added a cup of water", "object_remove"),  # upstream's text, its code says remove
            (240, "Lid Closed", "lid_close"),
        ],
    )
    ev = data.load_events(p, rec)
    assert capsys.readouterr().err == ""
    assert ev.kind == ("open", "add", "close", "note", "open", "remove", "close")
    assert ev.label == ("lid", "object", "lid", "annotation", "lid", "object", "lid")
    assert ev.intervals == ((30.0, 90.0), (200.0, 240.0))
    assert ev.windows("object") == ((31.0, 201.0),)
    assert ev.annotations == (data.Annotation(120.0, "set_temperature_desired", "Set temp desired"),)
    with pytest.raises(TwinbenchError, match="unknown event label"):
        ev.windows("door")


def test_unknown_code_is_kept_with_one_warning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = _rec(tmp_path)
    rows = [
        (10, "Fan swapped", "fan_change"),
        (30, "Lid Opened", "lid_open"),
        (40, "Fan swapped back", "fan_change"),
        (60, "Lid Closed", "lid_close"),
    ]
    ev, warning = _load_with_one_warning(tmp_path, rows, rec, capsys)
    assert "'fan_change'" in warning and "rows 1, 3" in warning
    assert [a.code for a in ev.annotations] == ["fan_change", "fan_change"]
    assert [a.text for a in ev.annotations] == ["Fan swapped", "Fan swapped back"]
    assert ev.intervals == ((30.0, 60.0),)
    # in the two-column form an unknown text is a code of its own, kept the same way
    p = _events(tmp_path, "ev2.csv", ["time,event", f'{_s(10)},"Heater replaced"'])
    ev = data.load_events(p, rec)
    assert ev.kind == ("note",) and ev.annotations[0].text == "Heater replaced"
    assert capsys.readouterr().err.count("warning: ") == 1


def test_events_outside_the_recording_are_warned_not_lost(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = _rec(tmp_path, n=20)  # 57 s long
    inside = [(30, "Lid Opened", "lid_open"), (50, "Lid Closed", "lid_close")]
    outside = [(600, "Set temp desired", "set_temperature_desired"), (700, "Added a cup of water", "object_add")]
    ev, warning = _load_with_one_warning(tmp_path, inside + outside, rec, capsys)
    assert "2 of 4 events lie outside" in warning
    assert ev.time_s.tolist() == [30.0, 50.0, 600.0, 700.0]
    assert ev.windows("object") == ((700.0, float("inf")),) and ev.annotations[0].time_s == 600.0


def test_object_and_lid_order_errors_name_the_row(tmp_path: Path) -> None:
    rec = _rec(tmp_path)
    p = _coded(tmp_path, "ev.csv", [(1, "Took it out", "object_remove")])
    with pytest.raises(TwinbenchError, match=r"ev.csv: row 1: object remove event, expected add"):
        data.load_events(p, rec)
    p = _coded(tmp_path, "ev2.csv", [(1, "x", "lid_open"), (2, "y", "lid_open")])
    with pytest.raises(TwinbenchError, match=r"row 2: lid open event, expected close"):
        data.load_events(p, rec)
    p = _coded(tmp_path, "ev3.csv", [(1, "Lid Opened", "")])  # empty code: the text
    assert data.load_events(p, rec).code == ("lid_open",)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])  # closed when the block ends: connections are refused


@pytest.mark.parametrize("name", [r.name for r in data.RECORDINGS.values() if r.upstream_only])
def test_upstream_only_fetch_offline_is_refused_in_one_line(name: str, tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    with pytest.raises(TwinbenchError) as exc:
        fetch.fetch(name, dest, f"http://127.0.0.1:{_closed_port()}", timeout_s=5.0)
    msg = str(exc.value)
    assert "\n" not in msg and "download failed" in msg and f"{name} is upstream only" in msg
    assert data.RECORDINGS[name].sha256 in msg and not dest.exists()


def test_data_list_shows_all_17(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["data", "list", "--dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = [x for x in out if x.startswith("  ") and x.split()[0] in data.RECORDINGS]
    assert len(rows) == 17 and {x.split()[0] for x in rows} == set(data.RECORDINGS)
    for x in rows:
        r = data.RECORDINGS[x.split()[0]]
        assert r.sha256 in x and f"{r.size_bytes} B" in x and r.describe_layout() in x and "[absent" in x
        assert ("upstream only" in x) == r.upstream_only
