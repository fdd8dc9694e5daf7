"""The incubator CSV loader: the recorded runs, gaps, events, layouts and malformed files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twinbench.core.errors import TwinbenchError
from twinbench.data import recordings as data

DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "incubator"
needs_data = pytest.mark.skipif(not DATA_DIR.is_dir(), reason=f"recordings not found at {DATA_DIR}")

HEADER_2021 = "time,t1,time_t1,t2,time_t2,t3,time_t3,average_temperature,heater_on,fan_on,execution_interval,elapsed"
HEADER_2020 = "time,execution_interval,heater_on,fan_on,t1,time_t1,t2,time_t2,t3,time_t3,elapsed"


def _row_2021(t_ns: int, t1: object, t2: object, t3: object, heater: str = "False") -> str:
    return f"{t_ns},{t1},{t_ns},{t2},{t_ns},{t3},{t_ns},0,{heater},False,3,1.0"


def _write(tmp_path: Path, name: str, lines: list[str]) -> Path:
    p = tmp_path / name
    p.write_text("\n".join(lines) + ("\n" if lines else ""), encoding="utf-8")
    return p


@needs_data
@pytest.mark.parametrize(
    "name, rows, box, room",
    [
        ("lid-2021", 467, ("t2", "t3"), "t1"),
        ("calibration-2023", 2216, ("t1", "t2"), "t3"),
        ("tuning-2020", 1121, ("t2", "t3"), "t1"),
        ("ramp-2020", 1962, ("t2", "t3"), "t1"),
    ],
)
def test_recordings_load_with_the_readme_row_counts(name: str, rows: int, box: tuple[str, ...], room: str) -> None:
    path = data.known_path(name, DATA_DIR)
    rec = data.load(path)
    assert rec.n_samples == rows
    assert rec.layout.box_columns == box and rec.layout.room_column == room
    for a in (rec.time_s, rec.box_c, rec.room_c, rec.heater):
        assert a.ndim == 1 and a.shape == (rows,)
    assert rec.time_s.dtype == np.float64 and rec.time_s[0] == 0.0
    assert np.all(np.diff(rec.time_s) > 0)
    assert rec.heater.dtype == np.int8 and set(np.unique(rec.heater)) == {0, 1}
    # first row by hand: box = mean of the layout's sensors
    header, first = [line for line in path.read_text().splitlines() if line.strip()][:2]  # 2020: "\r\r\n" endings
    row = dict(zip(header.split(","), first.split(",")))
    assert rec.box_c[0] == pytest.approx(np.mean([float(row[c]) for c in box]))
    assert rec.room_c[0] == pytest.approx(float(row[room]))
    # a median spacing of one 3 s control period, whatever the time unit of the file
    assert np.median(np.diff(rec.time_s)) == pytest.approx(3.0, abs=0.05)


@needs_data
def test_auto_layout_from_the_data_matches_the_documented_one(tmp_path: Path) -> None:
    for name in ("lid-2021", "calibration-2023", "ramp-2020"):
        src = data.known_path(name, DATA_DIR)
        copy = tmp_path / "unknown_name.csv"
        copy.write_bytes(src.read_bytes())
        auto = data.load(copy)
        known = data.load(src)
        assert auto.layout.room_column == known.layout.room_column
        np.testing.assert_array_equal(auto.box_c, known.box_c)


@needs_data
def test_gaps_are_kept_not_interpolated() -> None:
    rec = data.load(data.known_path("calibration-2023", DATA_DIR))
    g = data.gaps(rec)
    assert len(g) == 5  # README: 5 gaps > 6 s
    for gap in g:
        assert gap.duration_s > 6.0
        assert rec.time_s[gap.index + 1] - rec.time_s[gap.index] == pytest.approx(gap.duration_s)
    assert rec.n_samples == 2216
    assert data.gaps(data.load(data.known_path("lid-2021", DATA_DIR))) == ()


@needs_data
def test_lid_events_pair_into_two_openings() -> None:
    rec = data.load(data.known_path("lid-2021", DATA_DIR))
    ev = data.load_events(data.known_path("lid-2021-events", DATA_DIR), rec)
    assert ev.kind == ("open", "close", "open", "close")
    (o1, c1), (o2, c2) = ev.intervals
    assert c1 - o1 == pytest.approx(60.0) and c2 - o2 == pytest.approx(66.0)  # README: 60 s and 66 s
    # README: 1st open 15:59:58 GMT+1 = 1611327598 s; the recording starts at 1611326938.72029 s
    assert o1 == pytest.approx(1611327598.0 - 1611326938.72029, abs=1e-6)
    assert 0.0 < o1 < o2 < rec.time_s[-1]


def test_ns_and_s_files_and_overrides(tmp_path: Path) -> None:
    t0 = 1_611_326_938_720_290_000
    lines = [HEADER_2021] + [
        _row_2021(t0 + k * 3_000_000_000, 21.0, 30.0 + k, 32.0 + k, "True" if k % 2 else "False") for k in range(4)
    ]
    p = _write(tmp_path, "a.csv", lines)
    rec = data.load(p, layout="lid2021")
    np.testing.assert_allclose(rec.time_s, [0.0, 3.0, 6.0, 9.0])
    np.testing.assert_allclose(rec.box_c, [31.0, 32.0, 33.0, 34.0])
    np.testing.assert_array_equal(rec.heater, [0, 1, 0, 1])
    assert rec.start_unix_ns == t0
    custom = data.load(p, box_columns=("t3",), room_column="t2")
    np.testing.assert_allclose(custom.box_c, [32.0, 33.0, 34.0, 35.0])
    np.testing.assert_allclose(custom.room_c, [30.0, 31.0, 32.0, 33.0])
    lines = [HEADER_2020] + [f"{1600362965.5 + 3 * k},3,False,True,24.1,0,{28 + k},0,{29 + k},0,2.6" for k in range(3)]
    rec = data.load(_write(tmp_path, "b.csv", lines))
    np.testing.assert_allclose(rec.time_s, [0.0, 3.0, 6.0], atol=1e-6)
    assert rec.layout.room_column == "t1"
    np.testing.assert_allclose(rec.box_c, [28.5, 29.5, 30.5])


def _one_line_error(path: Path, needle: str, **kwargs: object) -> str:
    with pytest.raises(TwinbenchError) as exc:
        data.load(path, **kwargs)  # type: ignore[arg-type]
    msg = str(exc.value)
    assert "\n" not in msg
    assert str(path) in msg
    assert needle in msg, msg
    return msg


def test_malformed_files_give_one_line_errors_naming_file_and_row(tmp_path: Path) -> None:
    t0 = 1_611_326_938_720_290_000
    good = [_row_2021(t0 + k * 3_000_000_000, 21.0, 30.0, 31.0) for k in range(4)]
    # missing column
    p = _write(tmp_path, "missing.csv", [HEADER_2021.replace(",t3,", ",tx,")] + good)
    _one_line_error(p, "missing column 't3'", layout="lid2021")
    # text in a number
    bad = list(good)
    bad[2] = _row_2021(t0 + 6_000_000_000, 21.0, "abc", 31.0)
    _one_line_error(
        _write(tmp_path, "text.csv", [HEADER_2021] + bad), "row 3, column t2: 'abc' is not a number", layout="lid2021"
    )
    # time going backwards
    bad = list(good)
    bad[3] = _row_2021(t0 + 1_000_000_000, 21.0, 30.0, 31.0)
    _one_line_error(_write(tmp_path, "back.csv", [HEADER_2021] + bad), "row 4: time goes backwards", layout="lid2021")
    # empty file, header only
    _one_line_error(_write(tmp_path, "empty.csv", []), "empty file")
    _one_line_error(_write(tmp_path, "header.csv", [HEADER_2021]), "no data rows")
    # a heater value that is neither True nor False, a short row
    bad = list(good)
    bad[1] = _row_2021(t0 + 3_000_000_000, 21.0, 30.0, 31.0, "maybe")
    _one_line_error(_write(tmp_path, "heater.csv", [HEADER_2021] + bad), "row 2, column heater_on", layout="lid2021")
    bad = list(good)
    bad[0] = bad[0].rsplit(",", 2)[0]
    _one_line_error(_write(tmp_path, "short.csv", [HEADER_2021] + bad), "row 1:", layout="lid2021")
    with pytest.raises(TwinbenchError, match="no such file"):
        data.load(tmp_path / "nope.csv")
    with pytest.raises(TwinbenchError, match="unknown layout"):
        data.load(_write(tmp_path, "ok.csv", [HEADER_2021] + good), layout="nope")


def test_malformed_events(tmp_path: Path) -> None:
    t0 = 1_611_326_938_720_290_000
    rec = data.load(
        _write(tmp_path, "r.csv", [HEADER_2021] + [_row_2021(t0 + k * 3_000_000_000, 21, 30, 31) for k in range(3)]),
        layout="lid2021",
    )
    p = _write(tmp_path, "ev.csv", ["time,event", f'{t0 + 1_000_000_000},"Lid Closed"'])
    with pytest.raises(TwinbenchError, match=r"row 1: lid close event, expected open"):
        data.load_events(p, rec)
    p = _write(tmp_path, "ev2.csv", ["time,event", f'{t0 + 1_000_000_000},"Lid Opened"'])
    ev = data.load_events(p, rec)
    assert ev.intervals == ((1.0, float("inf")),)
    p = _write(tmp_path, "ev3.csv", ["time,what", "1,x"])
    with pytest.raises(TwinbenchError, match="missing column 'event'"):
        data.load_events(p, rec)
