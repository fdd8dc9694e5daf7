"""Recorded runs of the real incubator: CSV loader, layouts, gaps and lid events.

Source of the recordings: INTO-CPS-Association/example_digital-twin_incubator, commit
2f08c4f6916258582715e6fc705b4c315d55baaa, ``software/incubator/datasets/`` (copies in
``../shared/data/incubator/``; see its README). Two CSV formats:

* 2021 and 2023: ``time`` in ns since the epoch (integers), then t1, time_t1, t2, time_t2, t3,
  time_t3, average_temperature, heater_on ("True"/"False"), fan_on, execution_interval, elapsed;
* 2020: ``time`` in s since the epoch (floats), execution_interval, heater_on, fan_on, t1, time_t1,
  t2, time_t2, t3, time_t3, elapsed.

Which DS18S20 sensors are in the box and which one hangs in the room differs by recording
(:data:`LAYOUTS`):

* 2021 lid-opening run: box = mean(t2, t3), room = t1 (README of the copies; its
  ``average_temperature`` column is exactly (t2 + t3)/2);
* 2023 calibration run: box = mean(t1, t2), room = t3 (README of the copies);
* 2020 files: box = mean(t2, t3), room = t1. Chosen from the data — t1 stays within 24.125–24.25 °C
  (ramp) and 21.25–21.44 °C (controller tuning) while t2 and t3 swing by 15–30 °C with the heater —
  and from upstream, whose 2020 calibration code feeds ``t1`` to the model as the room temperature
  (``models/plant_models/model_functions.py``, ``in_room_temperature = ... data["t1"]``).

The time unit is taken from the magnitude of the first time stamp (> 1e12: ns, else s) unless a
layout fixes it; ns stamps are parsed as integers so no precision is lost before the first sample
is subtracted. ``heater_on`` in row k is the command the controller decided at t_k; it is held
until t_{k+1} (as upstream's lookup table ``create_lookup_table`` does). Missing ticks are kept as
gaps (see :func:`gaps`), never interpolated.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Iterator

import numpy as np

from twinbench.core import paths
from twinbench.core.errors import TwinbenchError, warn
from twinbench.core.textfiles import read_text

TIME_COLUMN = "time"
HEATER_COLUMN = "heater_on"
SENSOR_COLUMNS = ("t1", "t2", "t3")
NS_THRESHOLD = 1e12
"""A first time stamp above this is taken as ns since the epoch (1e12 s is year 33658)."""
SENSOR_RANGE_C = (-55.0, 125.0)
"""Measuring range of the incubator's DS18S20 sensors, °C (Maxim Integrated, DS18S20 data sheet:
"measures temperatures from -55°C to +125°C"); a reading outside it is a corrupt cell."""
MIN_SAMPLES = 10
"""Fewest samples a recording must have: calibration fits 5 unknowns and replay's detectors need
several ticks in a row (5 for the consistency rule); fewer rows are a truncated file."""
DEFAULT_GAP_S = 6.0
"""A spacing above this (two 3 s control periods) is a gap (README of the copies: '5 gaps > 6 s')."""


@dataclass(frozen=True)
class Layout:
    """Which columns hold the box and room temperatures, and the time unit ('s', 'ns' or 'auto')."""

    name: str
    box_columns: tuple[str, ...]
    room_column: str
    time_unit: str = "auto"

    def __post_init__(self) -> None:
        if not self.box_columns:
            raise TwinbenchError(f"layout {self.name}: at least one box column is needed")
        if self.room_column in self.box_columns:
            raise TwinbenchError(f"layout {self.name}: room column {self.room_column!r} is also a box column")
        if self.time_unit not in ("s", "ns", "auto"):
            raise TwinbenchError(f"layout {self.name}: time unit must be s, ns or auto, got {self.time_unit!r}")


LAYOUTS: dict[str, Layout] = {
    "lid2021": Layout("lid2021", ("t2", "t3"), "t1", "ns"),
    "cal2023": Layout("cal2023", ("t1", "t2"), "t3", "ns"),
    "y2020": Layout("y2020", ("t2", "t3"), "t1", "s"),
}
"""Named layouts (sources in the module docstring)."""


@dataclass(frozen=True)
class KnownRecording:
    """A recording of the upstream repository: where it lives, its pinned SHA-256 and layout."""

    name: str
    folder: str
    file: str
    sha256: str
    size_bytes: int
    layout: str | None
    """Key of :data:`LAYOUTS`; None for an events file."""
    what: str


RECORDINGS: dict[str, KnownRecording] = {
    r.name: r
    for r in (
        KnownRecording(
            "lid-2021", "20210122_lid_opening_kalman", "lid_opening_experiment_jan_2021.csv",
            "b8cc1857a3830ba882175081bb6cc1c3f4f7fce6bc52680e7011ee5a277759e8", 62223, "lid2021",
            "closed-loop run, lid opened twice (467 rows)",
        ),
        KnownRecording(
            "lid-2021-events", "20210122_lid_opening_kalman", "events.csv",
            "a91c3213b6fcd69f060a102ef8ea7ace842f0d619035cf7afd97f28250a8d507", 148, None,
            "lid open/close times of lid-2021 (4 events)",
        ),
        KnownRecording(
            "calibration-2023", "20230501_calibration_empty_system", "20230501_calibration_empty_system.csv",
            "f9a0a4dcc71ba2b5636ab827f43ae6d94cd3d8b64bfb52c363ae48a81dbb14dc", 313839, "cal2023",
            "heating/cooling for calibration, lid closed (2216 rows, 5 gaps)",
        ),
        KnownRecording(
            "tuning-2020", "20201221_controller_tunning", "exp2_ht20_hg30.csv",
            "42e96a99f6ee4b3fdd56d34faf14c0256fb2ad16afe341641f48d78ed0237bb4", 144136, "y2020",
            "bang-bang run, desired 35, lower 30 (1121 rows)",
        ),
        KnownRecording(
            "ramp-2020", "20200917_calibration_fan_12v", "ramp_up_cool_down.csv",
            "670b262635fc8388c9431523cd8b3c4a75bbd4bc21fc4b55e56c38ebd6a9a477", 252448, "y2020",
            "ramp up then cool down (1962 rows)",
        ),
    )
}
"""The recordings copied in ``../shared/data/incubator/`` (SHA-256 and sizes of those copies, which
the README states are unchanged from the upstream commit)."""


@dataclass(frozen=True)
class Recording:
    """One recorded run, sample axis first; every array has shape (n_samples,)."""

    name: str
    time_s: np.ndarray
    """Time since the first sample, s (float64)."""
    box_c: np.ndarray
    """Box air temperature (mean of the layout's box sensors), °C."""
    room_c: np.ndarray
    """Room temperature, °C."""
    heater: np.ndarray
    """Heater command decided at the sample and held until the next one, 0/1 (int8)."""
    source: Path
    start_unix_ns: int
    """Epoch time of the first sample, ns (to place events.csv on ``time_s``)."""
    layout: Layout

    @property
    def n_samples(self) -> int:
        return int(self.time_s.shape[0])

    @property
    def intervals_s(self) -> np.ndarray:
        """Spacing to the next sample, (n_samples - 1,)."""
        return np.diff(self.time_s)


@dataclass(frozen=True)
class Gap:
    """Missing ticks between samples ``index`` and ``index + 1``."""

    index: int
    start_s: float
    duration_s: float


def gaps(rec: Recording, threshold_s: float = DEFAULT_GAP_S) -> tuple[Gap, ...]:
    """The spacings longer than ``threshold_s`` (default 6 s: two control periods)."""
    dt = rec.intervals_s
    idx = np.flatnonzero(dt > threshold_s)
    return tuple(Gap(int(i), float(rec.time_s[i]), float(dt[i])) for i in idx)


def _layout_for(path: Path, layout: str | Layout | None) -> Layout | None:
    if isinstance(layout, Layout):
        return layout
    if layout is None or layout == "auto":
        for r in RECORDINGS.values():
            if r.file == path.name and r.layout is not None:
                return LAYOUTS[r.layout]
        return None
    try:
        return LAYOUTS[layout]
    except KeyError:
        known = ", ".join(["auto", *LAYOUTS])
        raise TwinbenchError(f"unknown layout {layout!r} (known: {known})") from None


def _number(path: Path, row: int, column: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise TwinbenchError(f"{path}: row {row}, column {column}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise TwinbenchError(f"{path}: row {row}, column {column}: {text!r} is not a finite number")
    return v


def _temperature(path: Path, row: int, column: str, text: str) -> float:
    """A sensor reading, °C, within the sensor's measuring range :data:`SENSOR_RANGE_C`."""
    v = _number(path, row, column, text)
    lo, hi = SENSOR_RANGE_C
    if not lo <= v <= hi:
        raise TwinbenchError(
            f"{path}: row {row}, column {column}: {text.strip()} °C is outside the sensors' range {lo:g} to {hi:g} °C"
        )
    return v


def _time_ns(path: Path, row: int, text: str, unit: str) -> int:
    """A time stamp as integer ns: integer text exactly, decimals via float (s files); it must lie
    in [0, 2^63) ns (1970 to 2262), the range of the int64 clock."""
    t = text.strip()
    if unit == "ns":
        try:
            ns = int(t)
        except ValueError:
            ns = None
        value = float(ns) if ns is not None else _number(path, row, TIME_COLUMN, t)
    else:
        value = _number(path, row, TIME_COLUMN, t) * 1e9
    if not 0.0 <= value < 2.0**63:
        raise TwinbenchError(f"{path}: row {row}, column {TIME_COLUMN}: {t!r} is not a time stamp in 1970-2262 ({unit})")
    return ns if unit == "ns" and ns is not None else int(round(value))


def _heater(path: Path, row: int, text: str) -> int:
    t = text.strip().lower()
    if t in ("true", "1", "1.0"):
        return 1
    if t in ("false", "0", "0.0"):
        return 0
    raise TwinbenchError(f"{path}: row {row}, column {HEATER_COLUMN}: {text!r} is not True/False")


def require_samples(rec: Recording, purpose: str) -> Recording:
    """``rec`` if it has at least :data:`MIN_SAMPLES` samples, else a one-line error naming it."""
    if rec.n_samples < MIN_SAMPLES:
        raise TwinbenchError(f"{rec.source}: {rec.n_samples} data rows, at least {MIN_SAMPLES} are needed to {purpose}")
    return rec


def load(
    path: str | Path,
    layout: str | Layout | None = "auto",
    box_columns: tuple[str, ...] | None = None,
    room_column: str | None = None,
    name: str | None = None,
) -> Recording:
    """Read one recording CSV (either format, see the module docstring).

    ``layout``: a key of :data:`LAYOUTS`, a :class:`Layout`, or "auto" — the documented layout when
    the file name is a known recording, else the room sensor is the one of t1..t3 with the smallest
    range and the box is the mean of the other two. ``box_columns``/``room_column`` override the
    layout's. Rows are numbered from 1 after the header. Malformed files raise
    :class:`TwinbenchError` naming file and row.
    """
    path = Path(path)
    header, reader = _csv_with_header(path)
    rows = [r for r in reader if r and any(c.strip() for c in r)]
    if not rows:
        raise TwinbenchError(f"{path}: no data rows after the header")
    chosen = _layout_for(path, layout)
    needed = [TIME_COLUMN, HEATER_COLUMN]
    if chosen is None and (box_columns is None or room_column is None):
        needed += list(SENSOR_COLUMNS)
    else:
        assert chosen is not None or (box_columns is not None and room_column is not None)
        needed += list(box_columns if box_columns is not None else chosen.box_columns)  # type: ignore[union-attr]
        needed.append(room_column if room_column is not None else chosen.room_column)  # type: ignore[union-attr]
    for c in needed:
        if c not in header:
            raise TwinbenchError(f"{path}: row 0 (header): missing column {c!r} (header: {','.join(header)})")
    col = {c: header.index(c) for c in header}
    n = len(rows)
    unit = chosen.time_unit if chosen is not None else "auto"
    if unit == "auto":
        first = _number(path, 1, TIME_COLUMN, rows[0][col[TIME_COLUMN]] if len(rows[0]) > col[TIME_COLUMN] else "")
        unit = "ns" if abs(first) > NS_THRESHOLD else "s"
    t_ns = np.empty(n, dtype=np.int64)
    sensor_names = sorted(set(needed) - {TIME_COLUMN, HEATER_COLUMN})
    values = {c: np.empty(n) for c in sensor_names}
    heater = np.empty(n, dtype=np.int8)
    for i, r in enumerate(rows):
        row = i + 1
        if len(r) != len(header):
            raise TwinbenchError(f"{path}: row {row}: {len(r)} fields, the header has {len(header)}")
        t_ns[i] = _time_ns(path, row, r[col[TIME_COLUMN]], unit)
        if i > 0 and t_ns[i] <= t_ns[i - 1]:
            raise TwinbenchError(
                f"{path}: row {row}: time goes backwards or repeats ({r[col[TIME_COLUMN]].strip()} "
                f"after {rows[i - 1][col[TIME_COLUMN]].strip()})"
            )
        for c in sensor_names:
            values[c][i] = _temperature(path, row, c, r[col[c]])
        heater[i] = _heater(path, row, r[col[HEATER_COLUMN]])
    if chosen is None and (box_columns is None or room_column is None):
        ranges = {c: float(np.ptp(values[c])) for c in SENSOR_COLUMNS}
        room = room_column if room_column is not None else min(SENSOR_COLUMNS, key=lambda c: ranges[c])
        box = box_columns if box_columns is not None else tuple(c for c in SENSOR_COLUMNS if c != room)
        chosen = Layout("auto", box, room, unit)
    elif chosen is None:
        assert box_columns is not None and room_column is not None
        chosen = Layout("custom", tuple(box_columns), room_column, unit)
    else:
        chosen = Layout(
            chosen.name if (box_columns is None and room_column is None) else "custom",
            tuple(box_columns) if box_columns is not None else chosen.box_columns,
            room_column if room_column is not None else chosen.room_column,
            unit,
        )
    box_c = np.mean(np.stack([values[c] for c in chosen.box_columns]), axis=0)
    return Recording(
        name=name if name is not None else path.stem,
        time_s=(t_ns - t_ns[0]).astype(np.float64) / 1e9,
        box_c=box_c,
        room_c=values[chosen.room_column].copy(),
        heater=heater,
        source=path,
        start_unix_ns=int(t_ns[0]),
        layout=chosen,
    )


@dataclass(frozen=True)
class Events:
    """Lid events on a recording's clock (s from its first sample), in file order."""

    time_s: np.ndarray
    """(n_events,) float64."""
    kind: tuple[str, ...]
    """'open' or 'close' per event."""
    source: Path

    @property
    def intervals(self) -> tuple[tuple[float, float], ...]:
        """(open, close) pairs, s; an opening never closed lasts to +inf."""
        out = []
        opened: float | None = None
        for t, k in zip(self.time_s.tolist(), self.kind):
            if k == "open":
                opened = t
            else:
                assert opened is not None
                out.append((opened, t))
                opened = None
        if opened is not None:
            out.append((opened, math.inf))
        return tuple(out)


_EVENT_KINDS = {"lid opened": "open", "lid_open": "open", "open": "open",
                "lid closed": "close", "lid_close": "close", "close": "close"}


def _csv_with_header(path: Path) -> tuple[list[str], Iterator[list[str]]]:
    """The stripped header and a reader over the remaining rows; one-line errors naming the file."""
    reader = csv.reader(read_text(path).splitlines())
    header = next(reader, None)
    if header is None or not any(h.strip() for h in header):
        raise TwinbenchError(f"{path}: empty file (no header)")
    return [h.strip() for h in header], reader


def load_events(path: str | Path, recording: Recording) -> Events:
    """Read an events.csv (columns ``time`` in ns since the epoch, ``event`` "Lid Opened"/"Lid Closed";
    upstream's later ``code`` column lid_open/lid_close is accepted too) onto ``recording``'s clock.

    Opens and closes must alternate, starting with an open; errors name file and row.
    """
    path = Path(path)
    header, reader = _csv_with_header(path)
    label = "code" if "code" in header else "event"
    for c in (TIME_COLUMN, label):
        if c not in header:
            raise TwinbenchError(f"{path}: row 0 (header): missing column {c!r} (header: {','.join(header)})")
    it, il = header.index(TIME_COLUMN), header.index(label)
    times: list[float] = []
    kinds: list[str] = []
    prev_ns: int | None = None
    for i, r in enumerate(r for r in reader if r and any(c.strip() for c in r)):
        row = i + 1
        if len(r) != len(header):
            raise TwinbenchError(f"{path}: row {row}: {len(r)} fields, the header has {len(header)}")
        t_ns = _time_ns(path, row, r[it], "ns")
        if prev_ns is not None and t_ns < prev_ns:
            raise TwinbenchError(f"{path}: row {row}: time goes backwards ({r[it].strip()})")
        prev_ns = t_ns
        kind = _EVENT_KINDS.get(r[il].strip().lower())
        if kind is None:
            raise TwinbenchError(f"{path}: row {row}, column {label}: unknown event {r[il].strip()!r}")
        expected = "open" if not kinds or kinds[-1] == "close" else "close"
        if kind != expected:
            raise TwinbenchError(f"{path}: row {row}: lid {kind} event, expected {expected}")
        times.append((t_ns - recording.start_unix_ns) / 1e9)
        kinds.append(kind)
    if not kinds:
        raise TwinbenchError(f"{path}: no events after the header")
    span = float(recording.time_s[-1])
    outside = [t for t in times if not 0.0 <= t <= span]
    if outside:
        warn(
            f"{path}: {len(outside)} of {len(times)} events lie outside the recording {recording.source} "
            f"(0 to {span:.0f} s; first at {outside[0]:.6g} s): they can never be detected "
            "(are the times in ns since the epoch, from the same run?)"
        )
    return Events(np.array(times, dtype=np.float64), tuple(kinds), path)


def default_data_dir() -> Path:
    """The first folder of :func:`twinbench.core.paths.data_search_dirs` (where copies are looked for first)."""
    return paths.data_search_dirs()[0][1]


def known_path(name: str, root: str | Path | None = None) -> Path:
    """Where the known recording ``name`` lives: under ``root`` if given, else in the first folder
    of the search order (:func:`twinbench.core.paths.data_search_dirs`) that holds it; if none does,
    where ``twinbench data fetch`` would put it."""
    try:
        r = RECORDINGS[name]
    except KeyError:
        raise TwinbenchError(f"unknown recording {name!r} (known: {', '.join(RECORDINGS)})") from None
    if root is not None:
        return Path(root) / r.folder / r.file
    for _, folder in paths.data_search_dirs():
        candidate = folder / r.folder / r.file
        if candidate.is_file():
            return candidate
    return paths.default_fetch_dir() / r.folder / r.file
