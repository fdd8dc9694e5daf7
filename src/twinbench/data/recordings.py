"""Recorded runs of the real incubator: CSV loader, layouts, gaps, events and every upstream file.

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
* 2020 uniformity runs (``uniform2020``): box = mean(t1, t2, t3), no room sensor — their README:
  the three sensors sit in the box at different distances from the heat bed (t1 hottest, t3 coldest);
* other 2020 files: box = mean(t2, t3), room = t1. Chosen from the data — t1 stays within 24.125–24.25 °C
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
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from twinbench.core import paths
from twinbench.core.errors import TwinbenchError, warn
from twinbench.core.textfiles import read_text

TIME_COLUMN = "time"
HEATER_COLUMN = "heater_on"
CURRENT_COLUMN = "current"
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
    """Which columns hold the box and room temperatures, and the time unit ('s', 'ns' or 'auto').

    ``room_column`` None: no sensor hangs in the room (the 2020 uniformity runs put all three in the
    box); such a recording loads with ``room_c`` NaN and is refused by :func:`require_samples`.
    """

    name: str
    box_columns: tuple[str, ...]
    room_column: str | None
    time_unit: str = "auto"

    def describe(self) -> str:
        """``box t2,t3; room t1; time ns`` (for ``twinbench data list``)."""
        room = self.room_column if self.room_column is not None else "none (all sensors in the box)"
        return f"box {','.join(self.box_columns)}; room {room}; time {self.time_unit}"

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
    "uniform2020": Layout("uniform2020", ("t1", "t2", "t3"), None, "s"),
}
"""Named layouts (sources in the module docstring)."""


KINDS = ("recording", "events", "currents")
"""What a known file holds: a temperature recording (:func:`load`), an events file
(:func:`load_events`) or heater current measurements (:func:`load_currents`)."""


@dataclass(frozen=True)
class KnownRecording:
    """A file of the upstream repository: where it lives, its pinned SHA-256 and size, its layout.

    Every CSV upstream is one (``UPSTREAM.sha256`` of the copies lists them); ``upstream_only``
    marks the ones not copied in ``../shared/data/incubator/`` (available by download only).
    """

    name: str
    folder: str
    file: str
    sha256: str
    size_bytes: int
    layout: str | None
    """Key of :data:`LAYOUTS`; None for an events or currents file."""
    what: str
    kind: str = ""
    """One of :data:`KINDS`; empty: 'recording' if there is a layout, else 'events' (the first release's table)."""
    events: str | None = None
    """Name of the events file of this recording, if upstream has one."""
    upstream_only: bool = False

    def __post_init__(self) -> None:
        if not self.kind:
            object.__setattr__(self, "kind", "recording" if self.layout is not None else "events")
        if self.kind not in KINDS:
            raise TwinbenchError(f"recording {self.name}: kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if (self.layout is None) != (self.kind != "recording"):
            raise TwinbenchError(f"recording {self.name}: a layout is needed exactly for kind 'recording'")

    def describe_layout(self) -> str:
        """The columns and time unit, in words (for ``twinbench data list``)."""
        if self.kind == "events":
            return "time ns, event[, code]"
        if self.kind == "currents":
            return "time ns, current A"
        assert self.layout is not None
        return LAYOUTS[self.layout].describe()


def _k(
    name: str,
    folder: str,
    file: str,
    sha256: str,
    size: int,
    layout: str | None,
    what: str,
    kind: str = "recording",
    events: str | None = None,
    upstream_only: bool = False,
) -> KnownRecording:
    return KnownRecording(name, folder, file, sha256, size, layout, what, kind, events, upstream_only)


_UNIFORM = "20200712_uniform_temperature"
_FAN12 = "20200917_calibration_fan_12v"
_TUNING = "20201221_controller_tunning"
_LID_JAN = "20210122_lid_opening_kalman"
_LID_MAR = "20210321_lid_opening_7pmodel"
_TEMPEH = "20230501_tempeh_batch"

RECORDINGS: dict[str, KnownRecording] = {
    r.name: r
    for r in (
        # the five names of the first release (contracts), then the rest in UPSTREAM.sha256 order
        _k(
            "lid-2021",
            _LID_JAN,
            "lid_opening_experiment_jan_2021.csv",
            "b8cc1857a3830ba882175081bb6cc1c3f4f7fce6bc52680e7011ee5a277759e8",
            62223,
            "lid2021",
            "closed-loop run, lid opened twice (467 rows)",
            events="lid-2021-events",
        ),
        _k(
            "lid-2021-events",
            _LID_JAN,
            "events.csv",
            "a91c3213b6fcd69f060a102ef8ea7ace842f0d619035cf7afd97f28250a8d507",
            148,
            None,
            "lid open/close times of lid-2021 (4 events)",
            kind="events",
        ),
        _k(
            "calibration-2023",
            "20230501_calibration_empty_system",
            "20230501_calibration_empty_system.csv",
            "f9a0a4dcc71ba2b5636ab827f43ae6d94cd3d8b64bfb52c363ae48a81dbb14dc",
            313839,
            "cal2023",
            "heating/cooling for calibration, lid closed (2216 rows, 5 gaps)",
        ),
        _k(
            "tuning-2020",
            _TUNING,
            "exp2_ht20_hg30.csv",
            "42e96a99f6ee4b3fdd56d34faf14c0256fb2ad16afe341641f48d78ed0237bb4",
            144136,
            "y2020",
            "bang-bang run, desired 35, lower 30, heating time 30 s, gap 20 (1121 rows)",
        ),
        _k(
            "ramp-2020",
            _FAN12,
            "ramp_up_cool_down.csv",
            "670b262635fc8388c9431523cd8b3c4a75bbd4bc21fc4b55e56c38ebd6a9a477",
            252448,
            "y2020",
            "ramp up then cool down (1962 rows)",
        ),
        _k(
            "uniform-2020",
            _UNIFORM,
            "uniform_temperature.csv",
            "4b8bd793a612f1ac98c644b86af15e48b857b61800b735eddd2bae6626068f90",
            58300,
            "uniform2020",
            "temperature uniformity test, 12 V fan, step input; all sensors in the box (454 rows)",
        ),
        _k(
            "uniform-2020-better-fan",
            _UNIFORM,
            "uniform_temperature_better_fan.csv",
            "de55904ec049ca0eaad163dda36897432659be5bacaae5fe145250560513725f",
            31218,
            "uniform2020",
            "temperature uniformity test, 18 V fan, step input; all sensors in the box (243 rows)",
        ),
        _k(
            "random-2020",
            _FAN12,
            "random_on_off_sequences.csv",
            "e3818a4ed8f7f30f34369971f5202710111c846394b61dfd824cdda65b27b6e1",
            39542,
            "y2020",
            "heater switched on/off at random, main set (611 rows)",
        ),
        _k(
            "random-2020-1",
            _FAN12,
            "random_on_off_sequences_1.csv",
            "cd2606de8da7bf8f1bfe5c596a248cb0326343c56e7b297407855e3d223114c3",
            196058,
            "y2020",
            "heater switched on/off at random, extended set 1 (1529 rows)",
        ),
        _k(
            "random-2020-2",
            _FAN12,
            "random_on_off_sequences_2.csv",
            "feac7646265c35117b735568dd9a914f7f9968390379724571b512f1750a8b2a",
            65147,
            "y2020",
            "heater switched on/off at random, extended set 2 (506 rows)",
        ),
        _k(
            "semi-random-2020",
            "20200918_calibration_fan_24V",
            "semi_random_movement.csv",
            "5ed02f670a938b9b07a3b5ec0e776fdd0fee1f74849d1eb4c52c4d34dde4982e",
            301379,
            "y2020",
            "24 V fan, semi-random heater sequence (2348 rows)",
        ),
        _k(
            "tuning-2020-ht3",
            _TUNING,
            "exp1_ht3_hg2.csv",
            "2c629c44b3bf3b454a4a3ca7b9a92a310e5f2ff7777db3810228a8d8fddb42bf",
            126079,
            "y2020",
            "bang-bang run, desired 35, lower 30, heating time 3 s, gap 2 (979 rows)",
        ),
        _k(
            "lid-2021-mar",
            _LID_MAR,
            "lid_opening_experiment_mar_2021.csv",
            "d77e0dd13660c93b00ff0597962007f9e29263980bc6c8479058ffd73a9281d5",
            898903,
            "lid2021",
            "closed loop, lid opened 7 times, a cup of water added and removed",
            events="lid-2021-mar-events",
            upstream_only=True,
        ),
        _k(
            "lid-2021-mar-events",
            _LID_MAR,
            "events.csv",
            "5bd90a17ef631c29d3ee20687803678f0166ec64df2f11b262fcf3d1a01afd37",
            753,
            None,
            "lid and object events of lid-2021-mar (16 events, time,event,code)",
            kind="events",
            upstream_only=True,
        ),
        _k(
            "tempeh-2023",
            _TEMPEH,
            "rec_2023-05-01__08_09_06.csv",
            "1e8258286c3a7e7808809f15b68d9f3d0ab798c69e058d7f601da75dc93dcc8c",
            3743020,
            "cal2023",
            "tempeh batch, closed loop at 38 C then set to 30 C; gaps from network drops",
            events="tempeh-2023-events",
            upstream_only=True,
        ),
        _k(
            "tempeh-2023-events",
            _TEMPEH,
            "events.csv",
            "e5c536e25c69248d44e0cb336b877d0a7eb337a025f3f735ab6765eda45ffd15",
            83,
            None,
            "set-point change of tempeh-2023 (1 event, time,event,code)",
            kind="events",
            upstream_only=True,
        ),
        _k(
            "currents-2023",
            "20230605_measure_voltage_current",
            "currents.csv",
            "647c0537972afbc0c4938857606473e34c9405c169bfb70a387371d53cbd075e",
            311,
            None,
            "heater current under load, 12.16 V supply (11 rows; not a temperature recording)",
            kind="currents",
        ),
    )
}
"""Every CSV of the upstream repository at commit 2f08c4f6916258582715e6fc705b4c315d55baaa,
``software/incubator/datasets/`` (SHA-256 and sizes from ``UPSTREAM.sha256`` of the copies; the
copied ones are unchanged from that commit, their README states). Layouts: the copies' README for
the 2021 and 2023 runs; the upstream-only March 2021 and tempeh 2023 files have the 2021/2023
header, and their ``average_temperature`` column is (t2 + t3)/2 and (t1 + t2)/2 respectively, with
t1 (March 2021) and t3 (tempeh) steady near 21 and 23 °C (the first rows upstream); the
uniformity runs' README says all three sensors were placed in the box (t1 hottest, t3 coldest)."""


@dataclass(frozen=True)
class Recording:
    """One recorded run, sample axis first; every array has shape (n_samples,)."""

    name: str
    time_s: np.ndarray
    """Time since the first sample, s (float64)."""
    box_c: np.ndarray
    """Box air temperature (mean of the layout's box sensors), °C."""
    room_c: np.ndarray
    """Room temperature, °C (NaN when the layout has no room sensor)."""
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
        raise TwinbenchError(
            f"{path}: row {row}, column {TIME_COLUMN}: {t!r} is not a time stamp in 1970-2262 ({unit})"
        )
    return ns if unit == "ns" and ns is not None else int(round(value))


def _heater(path: Path, row: int, text: str) -> int:
    t = text.strip().lower()
    if t in ("true", "1", "1.0"):
        return 1
    if t in ("false", "0", "0.0"):
        return 0
    raise TwinbenchError(f"{path}: row {row}, column {HEATER_COLUMN}: {text!r} is not True/False")


def require_samples(rec: Recording, purpose: str) -> Recording:
    """``rec`` if it has at least :data:`MIN_SAMPLES` samples and a room sensor, else a one-line
    error naming it (the model is driven by the room temperature: calibrate and replay need it)."""
    if rec.layout.room_column is None:
        raise TwinbenchError(
            f"{rec.source}: layout {rec.layout.name} has no room sensor ({', '.join(rec.layout.box_columns)} are all "
            f"in the box); give --room-column (and --box-columns) to {purpose}"
        )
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
    if CURRENT_COLUMN in header and HEATER_COLUMN not in header:
        raise TwinbenchError(
            f"{path}: heater current measurements ({','.join(header)}), not a temperature recording; "
            "read them with twinbench.data.recordings.load_currents"
        )
    rows = [r for r in reader if r and any(c.strip() for c in r)]
    if not rows:
        raise TwinbenchError(f"{path}: no data rows after the header")
    chosen = _layout_for(path, layout)
    if (
        chosen is not None
        and chosen.room_column is None
        and room_column is not None
        and box_columns is None
        and room_column in chosen.box_columns
    ):
        # a room sensor named for a layout that has every sensor in the box: the others are the box
        box_columns = tuple(c for c in chosen.box_columns if c != room_column)
    needed = [TIME_COLUMN, HEATER_COLUMN]
    if chosen is None and (box_columns is None or room_column is None):
        needed += list(SENSOR_COLUMNS)
    else:
        assert chosen is not None or (box_columns is not None and room_column is not None)
        needed += list(box_columns if box_columns is not None else chosen.box_columns)  # type: ignore[union-attr]
        room_needed = room_column if room_column is not None else chosen.room_column  # type: ignore[union-attr]
        if room_needed is not None:
            needed.append(room_needed)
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
    room_c = values[chosen.room_column].copy() if chosen.room_column is not None else np.full(n, np.nan)
    return Recording(
        name=name if name is not None else path.stem,
        time_s=(t_ns - t_ns[0]).astype(np.float64) / 1e9,
        box_c=box_c,
        room_c=room_c,
        heater=heater,
        source=path,
        start_unix_ns=int(t_ns[0]),
        layout=chosen,
    )


LID, OBJECT, ANNOTATION = "lid", "object", "annotation"
LABELS = (LID, OBJECT)
"""Labels of the event windows: a lid opening (open → close) and an object in the box (add → remove)."""
CODES: dict[str, tuple[str, str]] = {
    "lid_open": (LID, "open"),
    "lid_close": (LID, "close"),
    "object_add": (OBJECT, "add"),
    "object_remove": (OBJECT, "remove"),
    "set_temperature_desired": (ANNOTATION, "note"),
}
"""Known event codes → (label, kind). Upstream's ``time,event,code`` files (20210321_lid_opening_7pmodel,
20230501_tempeh_batch at the pinned commit) use these five; any other code is kept as an annotation."""
_ALIASES = {"lid opened": "lid_open", "open": "lid_open", "lid closed": "lid_close", "close": "lid_close"}
"""Event texts of the ``time,event`` form (the 2021 file: "Lid Opened"/"Lid Closed") → code."""
_PAIRS = {LID: ("open", "close"), OBJECT: ("add", "remove")}


class Annotation(NamedTuple):
    """An event that opens no window (a set-point change, an unknown code), s on the recording's clock."""

    time_s: float
    code: str
    text: str


@dataclass(frozen=True)
class Events:
    """Events on a recording's clock (s from its first sample), in file order; every event of the
    file is kept. Each has a ``kind`` — 'open'/'close' (lid), 'add'/'remove' (object), 'note'
    (annotation) — and a ``code`` (``lid_open``, ..., or the file's own code), and ``text`` (the
    file's ``event`` column). ``code``/``text`` default from ``kind`` for lid-only tables."""

    time_s: np.ndarray
    """(n_events,) float64."""
    kind: tuple[str, ...]
    """'open', 'close', 'add', 'remove' or 'note' per event."""
    source: Path
    code: tuple[str, ...] = ()
    text: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = int(self.time_s.shape[0])
        default = {"open": "lid_open", "close": "lid_close", "add": "object_add", "remove": "object_remove"}
        if not self.code:
            object.__setattr__(self, "code", tuple(default.get(k, k) for k in self.kind))
        if not self.text:
            object.__setattr__(self, "text", self.code)
        if not len(self.kind) == len(self.code) == len(self.text) == n:
            raise TwinbenchError(f"{self.source}: {n} event times but {len(self.kind)} kinds, {len(self.code)} codes")

    @property
    def label(self) -> tuple[str, ...]:
        """'lid', 'object' or 'annotation' per event."""
        return tuple(LID if k in _PAIRS[LID] else OBJECT if k in _PAIRS[OBJECT] else ANNOTATION for k in self.kind)

    def windows(self, label: str) -> tuple[tuple[float, float], ...]:
        """(start, end) pairs of ``label`` (:data:`LABELS`), s; a window never closed lasts to +inf."""
        try:
            start, end = _PAIRS[label]
        except KeyError:
            raise TwinbenchError(f"unknown event label {label!r} (known: {', '.join(LABELS)})") from None
        out = []
        opened: float | None = None
        for t, k in zip(self.time_s.tolist(), self.kind):
            if k == start:
                opened = t
            elif k == end:
                assert opened is not None
                out.append((opened, t))
                opened = None
        if opened is not None:
            out.append((opened, math.inf))
        return tuple(out)

    @property
    def intervals(self) -> tuple[tuple[float, float], ...]:
        """Lid (open, close) pairs, s; an opening never closed lasts to +inf (replay, calibration)."""
        return self.windows(LID)

    @property
    def annotations(self) -> tuple[Annotation, ...]:
        """The events that open no window, in file order."""
        return tuple(
            Annotation(t, c, x)
            for t, k, c, x in zip(self.time_s.tolist(), self.kind, self.code, self.text)
            if k == "note"
        )


def _csv_with_header(path: Path) -> tuple[list[str], Iterator[list[str]]]:
    """The stripped header and a reader over the remaining rows; one-line errors naming the file."""
    reader = csv.reader(read_text(path).splitlines())
    header = next(reader, None)
    if header is None or not any(h.strip() for h in header):
        raise TwinbenchError(f"{path}: empty file (no header)")
    return [h.strip() for h in header], reader


def load_events(path: str | Path, recording: Recording) -> Events:
    """Read an events.csv onto ``recording``'s clock; both upstream forms:

    * ``time,event`` (20210122_lid_opening_kalman): ``event`` "Lid Opened"/"Lid Closed";
    * ``time,event,code`` (later runs): ``code`` one of :data:`CODES` or any other (an empty code
      falls back to the event text).

    ``time`` is ns since the epoch. Lid openings and object changes become windows
    (:meth:`Events.windows`); each label's starts and ends must alternate, starting with a start.
    A code never seen before is kept as an annotation with one ``warning:`` line per code; events
    outside the recording are kept with a warning; a text that names another known code than the
    row's code (``lid_open`` with "Lid Closed") gives one ``warning:`` line (the code is used). Errors name file and row.
    """
    path = Path(path)
    header, reader = _csv_with_header(path)
    for c in (TIME_COLUMN, "event" if "code" not in header else "code"):
        if c not in header:
            raise TwinbenchError(f"{path}: row 0 (header): missing column {c!r} (header: {','.join(header)})")
    it = header.index(TIME_COLUMN)
    ie = header.index("event") if "event" in header else None
    ic = header.index("code") if "code" in header else None
    times: list[float] = []
    kinds: list[str] = []
    codes: list[str] = []
    texts: list[str] = []
    last: dict[str, str] = {}
    unknown: dict[str, list[int]] = {}
    contradict: list[int] = []
    prev_ns: int | None = None
    for i, r in enumerate(r for r in reader if r and any(c.strip() for c in r)):
        row = i + 1
        if len(r) != len(header):
            raise TwinbenchError(f"{path}: row {row}: {len(r)} fields, the header has {len(header)}")
        t_ns = _time_ns(path, row, r[it], "ns")
        if prev_ns is not None and t_ns < prev_ns:
            raise TwinbenchError(f"{path}: row {row}: time goes backwards ({r[it].strip()})")
        prev_ns = t_ns
        text = r[ie].strip() if ie is not None else ""
        raw = r[ic].strip() if ic is not None and r[ic].strip() else text
        code = _ALIASES.get(raw.lower(), raw.lower())
        said = _ALIASES.get(text.lower(), text.lower()) if text and raw != text else ""
        if said in CODES and code in CODES and said != code:
            contradict.append(row)
        if code in CODES:
            label, kind = CODES[code]
        else:
            label, kind = ANNOTATION, "note"
            unknown.setdefault(raw, []).append(row)
        if label in _PAIRS:
            start, end = _PAIRS[label]
            expected = start if last.get(label, end) == end else end
            if kind != expected:
                what = "lid" if label == LID else "object"
                raise TwinbenchError(f"{path}: row {row}: {what} {kind} event, expected {expected}")
            last[label] = kind
        times.append((t_ns - recording.start_unix_ns) / 1e9)
        kinds.append(kind)
        codes.append(code)
        texts.append(text or raw)
    if not kinds:
        raise TwinbenchError(f"{path}: no events after the header")
    for raw, rows in unknown.items():
        warn(
            f"{path}: unknown event code {raw!r} (row{'s' if len(rows) > 1 else ''} "
            f"{', '.join(map(str, rows[:5]))}{', ...' if len(rows) > 5 else ''}): kept as an annotation "
            f"(known: {', '.join(CODES)})"
        )
    if contradict:
        rows = contradict
        warn(
            f"{path}: the event text contradicts the code in row{'s' if len(rows) > 1 else ''} "
            f"{', '.join(map(str, rows[:5]))}{', ...' if len(rows) > 5 else ''} (e.g. code lid_open, text "
            "'Lid Closed'): the code is used"
        )
    span = float(recording.time_s[-1])
    outside = [t for t in times if not 0.0 <= t <= span]
    if outside:
        warn(
            f"{path}: {len(outside)} of {len(times)} events lie outside the recording {recording.source} "
            f"(0 to {span:.0f} s; first at {outside[0]:.6g} s): they can never be detected "
            "(are the times in ns since the epoch, from the same run?)"
        )
    return Events(np.array(times, dtype=np.float64), tuple(kinds), path, tuple(codes), tuple(texts))


@dataclass(frozen=True)
class Currents:
    """Heater current measurements (20230605_measure_voltage_current/currents.csv), sample axis first."""

    time_s: np.ndarray
    """Time since the first measurement, s (float64), (n,)."""
    current_a: np.ndarray
    """Current through the heater under load, A, (n,)."""
    source: Path
    start_unix_ns: int


def load_currents(path: str | Path) -> Currents:
    """Read a ``time,current`` file (time in ns since the epoch, current in A; upstream README of
    20230605_measure_voltage_current). Errors name file and row."""
    path = Path(path)
    header, reader = _csv_with_header(path)
    for c in (TIME_COLUMN, CURRENT_COLUMN):
        if c not in header:
            raise TwinbenchError(f"{path}: row 0 (header): missing column {c!r} (header: {','.join(header)})")
    it, ia = header.index(TIME_COLUMN), header.index(CURRENT_COLUMN)
    t_ns: list[int] = []
    amps: list[float] = []
    for i, r in enumerate(r for r in reader if r and any(c.strip() for c in r)):
        row = i + 1
        if len(r) != len(header):
            raise TwinbenchError(f"{path}: row {row}: {len(r)} fields, the header has {len(header)}")
        t = _time_ns(path, row, r[it], "ns")
        if t_ns and t <= t_ns[-1]:
            raise TwinbenchError(f"{path}: row {row}: time goes backwards or repeats ({r[it].strip()})")
        t_ns.append(t)
        amps.append(_number(path, row, CURRENT_COLUMN, r[ia]))
    if not t_ns:
        raise TwinbenchError(f"{path}: no data rows after the header")
    t = np.array(t_ns, dtype=np.int64)
    return Currents((t - t[0]).astype(np.float64) / 1e9, np.array(amps), path, int(t[0]))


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
