"""``twinbench reproduce realdata``: every recorded incubator run replayed with every approach and detector.

The recordings are those ``twinbench data list`` finds (:data:`twinbench.data.recordings.RECORDINGS`
of kind ``recording`` whose file is present in the search folders, the upstream-only ones too
when a copy is there). Each is replayed open loop by :func:`twinbench.studies.replay.replay` on
its era's preset (:func:`era_preset`: ``incubator-2021`` for the 2020–2021 hardware, ``incubator``
for the 2023 hardware; ``docs/data.md`` shows each era needs its own) with every approach of
:func:`twinbench.studies.replay.all_approaches` and every built-in detector at its default, with
replay's re-arm rule. A recording with an events file (lid openings, objects in the box) is scored
for detection and latency per window; every recording for false alarms per hour outside the
windows (a lid-closed one: over its whole length). The scoring is replay's
:func:`~twinbench.studies.replay.window_metrics` (the numbers of replay's ``metrics.csv``).

Recordings without a room sensor (the 2020 uniformity runs) cannot be replayed (the model needs
the room temperature) and are skipped with a note; named in ``--recordings`` they are an error.
An (approach, detector) pair replay does not run (a Python detector on the compiled UADT/MDTS
twins or triggered KFs, :func:`twinbench.studies.replay.runs_detector`) keeps its row with the
metrics blank.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinbench.core.errors import TwinbenchError
from twinbench.data import recordings as data
from twinbench.detectors import base as det_mod
from twinbench.output import progress as console
from twinbench.output import results
from twinbench.studies import base, replay

COLUMNS = (
    "recording",
    "approach",
    "detector",
    "events",
    "detected",
    "mean_latency_s",
    "false_alarms_per_h",
    "resets_per_h",
)
"""Columns of ``realdata.csv`` (one row per recording × approach × detector; blank: not defined)."""

PRESET_2021 = "incubator-2021"
"""The 2020–2021 hardware: upstream's calibration on one of the December 2020 tuning runs."""
PRESET_2023 = "incubator"
"""The 2023 hardware (125 W heater): upstream's 2023 calibration."""


def era_preset(known: data.KnownRecording) -> str:
    """The preset of a recording's hardware, from the year of its upstream folder (YYYYMMDD_...)."""
    return PRESET_2023 if known.folder[:4] >= "2023" else PRESET_2021


def temperature_recordings() -> tuple[data.KnownRecording, ...]:
    """Every known temperature recording, in ``data list`` order."""
    known = sorted(data.RECORDINGS.values(), key=lambda r: (r.folder, r.file))
    return tuple(r for r in known if r.kind == "recording")


def present(known: data.KnownRecording) -> bool:
    return data.known_path(known.name).is_file()


@dataclass(frozen=True)
class Item:
    """One recording to replay: its name, loaded samples, events (None: lid closed) and preset name."""

    name: str
    rec: data.Recording
    events: data.Events | None
    preset: str


def _load(known: data.KnownRecording) -> Item:
    """Load a present recording and its events file; one-line errors (no room sensor, events absent)."""
    rec = data.load(data.known_path(known.name), name=known.name)
    if rec.layout.room_column is None:
        raise TwinbenchError(
            f"{known.name}: no room sensor ({', '.join(rec.layout.box_columns)} all in the box, layout "
            f"{rec.layout.name}); the model needs the room temperature, so it cannot be replayed"
        )
    rec = data.require_samples(rec, "replay it")
    events = None
    if known.events is not None:
        path = data.known_path(known.events)
        if not path.is_file():
            raise TwinbenchError(
                f"{known.name}: its events file {known.events} is absent ({path}); 'twinbench data fetch {known.events}'"
            )
        events = data.load_events(path, rec)
    return Item(known.name, rec, events, era_preset(known))


def select(names: str | None, flag: str = "--recordings") -> tuple[list[Item], list[str]]:
    """The recordings to replay and the notes on those skipped. ``names`` None: every present one
    (skipping, with a note, those that cannot be replayed); else the comma-separated names, each
    of which must be a present, replayable temperature recording."""
    allowed = {r.name: r for r in temperature_recordings()}
    if names is None:
        items, notes = [], []
        for r in allowed.values():
            if not present(r):
                notes.append(f"{r.name}: absent ({'upstream only, ' if r.upstream_only else ''}'twinbench data fetch')")
                continue
            try:
                items.append(_load(r))
            except TwinbenchError as exc:
                notes.append(f"{r.name}: skipped ({exc})")
        if not items:
            raise TwinbenchError("no replayable recording found (see 'twinbench data list')")
        return items, notes
    picked: list[str] = []
    for n in (t.strip() for t in names.split(",") if t.strip()):
        if n not in allowed:
            what = "not a temperature recording" if n in data.RECORDINGS else "unknown recording"
            raise TwinbenchError(f"{flag}: {what} {n!r} (known: {', '.join(allowed)})")
        if n in picked:
            raise TwinbenchError(f"{flag}: {n} listed twice")
        if not present(allowed[n]):
            raise TwinbenchError(f"{flag}: {n} is absent ({data.known_path(n)}); 'twinbench data fetch {n}'")
        picked.append(n)
    if not picked:
        raise TwinbenchError(f"{flag} is empty")
    return [_load(allowed[n]) for n in picked], []


def default_detectors() -> tuple[str, ...]:
    """Every built-in detector (the compiled ones first, then the per-tick Python ones)."""
    return tuple(e.name for e in det_mod.REGISTRY.entries() if e.builtin)


@dataclass(frozen=True)
class Row:
    """One line of ``realdata.csv`` plus the counts the pooled table and figure need."""

    recording: str
    approach: str
    detector: str
    events: int
    detected: int | None
    mean_latency_s: float | None
    false_alarms_per_h: float | None
    resets_per_h: float | None
    false_alarms: int | None
    outside_h: float
    duration_h: float
    syncs: int | None


def _row(item: Item, approach: str, detector: str, sig: replay.Signals | None) -> Row:
    """The metrics of one replayed (approach, detector) pair, or a blank row if it was not run."""
    n_events = 0 if item.events is None else sum(len(item.events.windows(lab)) for lab in data.LABELS)
    duration_h = float(item.rec.time_s[-1] - item.rec.time_s[0]) / 3600.0
    if sig is None:
        return Row(item.name, approach, detector, n_events, None, None, None, None, None, 0.0, duration_h, None)
    m = replay.window_metrics(sig, item.events)
    # lid and object windows: a set-point change is scored in replay's files but is no fault
    scored = [w for w in m.windows if w.label in data.LABELS]
    lat = [w.latency_s for w in scored if w.latency_s is not None]
    return Row(
        item.name,
        approach,
        detector,
        len(scored),
        len(lat) if scored else None,
        float(np.mean(lat)) if lat else None,
        m.false_alarms_per_hour,
        m.syncs_per_hour,
        m.false_alarms,
        m.outside_h,
        m.duration_h,
        m.syncs,
    )


def replay_item(
    item: Item,
    approaches: tuple[str, ...],
    detectors: tuple[str, ...],
    settings: dict[tuple[str, str], replay.Setting] | None = None,
) -> list[Row]:
    """Every approach × detector over one recording (replay's re-arm rule) with ``settings``
    (None: every detector at its default); a pair ``settings`` leaves out gets a blank row."""
    preset = replay.resolve_preset(item.preset)
    config = replay.ReplayConfig()
    settings = replay.default_settings(approaches, detectors) if settings is None else settings
    caches = replay.model_caches(preset, approaches, config)
    done = {(s.approach, s.detector): s for s in replay.replay(item.rec, preset, settings, config, caches)}
    return [_row(item, a, d, done.get((a, d))) for a in approaches for d in detectors]


@dataclass(frozen=True)
class Tuned:
    """Detector thresholds chosen on training recordings (:func:`tune_on`)."""

    settings: dict[tuple[str, str], replay.Setting]
    """The pairs replayed: tuned thresholds, and the detectors without a grid at their defaults."""
    untuned: dict[tuple[str, str], str]
    """The pairs left out of the evaluation, and why (a grid edge: no bracketed threshold)."""
    training: tuple[str, ...]


def tune_on(training: list[Item], approaches: tuple[str, ...], detectors: tuple[str, ...]) -> Tuned:
    """Per (approach, detector) with a threshold grid (:data:`twinbench.studies.replay.SWEEP_GRIDS`),
    the most sensitive threshold with no alarm on *every* training recording (each on its era's
    preset; replay's :func:`~twinbench.studies.replay.choose_settings` per recording, the least
    sensitive of their choices). Tuned only if bracketed — the next more sensitive grid value
    alarms on a training recording; at a grid edge (every value alarms, or none does) the pair is
    not tuned and left out. Detectors without a grid keep their defaults."""
    config = replay.ReplayConfig()
    per_rec = [
        replay.choose_settings(it.rec, replay.resolve_preset(it.preset), approaches, config, detectors)
        for it in training
    ]
    names = ", ".join(it.name for it in training)
    settings: dict[tuple[str, str], replay.Setting] = {}
    untuned: dict[tuple[str, str], str] = {}
    for a in approaches:
        for d in detectors:
            if (a, d) not in per_rec[0]:
                continue  # a pair replay does not run
            if d not in replay.SWEEP_GRIDS:
                settings[(a, d)] = per_rec[0][(a, d)]
                continue
            key, grid = replay.SWEEP_GRIDS[d]
            if not all(r[(a, d)].clean for r in per_rec):
                untuned[(a, d)] = f"every {key} on the grid alarms on a training recording ({names})"
                continue
            i = min(grid.index(r[(a, d)].threshold) for r in per_rec)
            if i == len(grid) - 1:
                untuned[(a, d)] = f"no {key} on the grid alarms on {names}: the most sensitive ({grid[i]:g}) is an edge"
                continue
            how = f"most sensitive {key} with no alarm on {names} (the next, {grid[i + 1]:g}, alarms)"
            settings[(a, d)] = replay.Setting(a, replay.with_threshold(d, grid[i]), key, float(grid[i]), True, how)
    return Tuned(settings, untuned, tuple(it.name for it in training))


def _g(v: float | None) -> str:
    return "" if v is None or not math.isfinite(v) else f"{v:.15g}"


def realdata_csv(rows: list[Row]) -> str:
    """``realdata.csv`` (columns :data:`COLUMNS`)."""
    lines = [",".join(COLUMNS)]
    for r in rows:
        det = "" if r.detected is None else str(r.detected)
        cells = [r.recording, r.approach, r.detector, str(r.events), det, _g(r.mean_latency_s)]
        lines.append(",".join([*cells, _g(r.false_alarms_per_h), _g(r.resets_per_h)]))
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Pooled:
    """One (approach, detector) over every recording: windows detected, false alarms per hour outside
    the windows and syncs per hour, each a ratio of totals (None: nothing to pool)."""

    approach: str
    detector: str
    events: int
    detected: int
    mean_latency_s: float | None
    false_alarms: int
    outside_h: float
    resets_per_h: float | None

    @property
    def detected_share(self) -> float | None:
        return self.detected / self.events if self.events else None

    @property
    def false_alarms_per_h(self) -> float | None:
        return self.false_alarms / self.outside_h if self.outside_h > 0 else None


def pooled(rows: list[Row]) -> list[Pooled]:
    """:class:`Pooled` per (approach, detector) that ran, in row order; the mean latency weights
    each detected window equally."""
    keys = list(dict.fromkeys((r.approach, r.detector) for r in rows if r.false_alarms is not None))
    out = []
    for a, d in keys:
        rs = [r for r in rows if (r.approach, r.detector) == (a, d) and r.false_alarms is not None]
        det = sum(r.detected or 0 for r in rs)
        lat = sum((r.mean_latency_s or 0.0) * (r.detected or 0) for r in rs)
        hours = sum(r.duration_h for r in rs)
        syncs = sum(r.syncs or 0 for r in rs)
        out.append(
            Pooled(
                a,
                d,
                sum(r.events for r in rs),
                det,
                lat / det if det else None,
                sum(r.false_alarms or 0 for r in rs),
                sum(r.outside_h for r in rs),
                syncs / hours if hours > 0 else None,
            )
        )
    return out


def summary(items: list[Item], pool: list[Pooled]) -> dict[str, object]:
    """``summary.json`` of a ``reproduce realdata`` folder: the recordings evaluated and the pooled
    figures per approach and detector (:class:`Pooled`, with its two ratios), what ``report`` tables."""
    return {
        "realdata": {
            "recordings": [it.name for it in items],
            "pooled": [
                {
                    **dataclasses.asdict(p),
                    "detected_share": p.detected_share,
                    "false_alarms_per_h": p.false_alarms_per_h,
                }
                for p in pool
            ],
        }
    }


def table(pool: list[Pooled]) -> str:
    """The printed table: per approach and detector, over every recording."""
    lines = [f"{'approach':<8} {'detector':<20} {'detected':>9} {'lat (s)':>8} {'FA/h':>7} {'resets/h':>9}"]
    for p in pool:
        det = f"{p.detected}/{p.events}" if p.events else "-"
        lat = "-" if p.mean_latency_s is None else f"{p.mean_latency_s:.0f}"
        fah = "-" if p.false_alarms_per_h is None else f"{p.false_alarms_per_h:.2f}"
        rph = "-" if p.resets_per_h is None else f"{p.resets_per_h:.0f}"
        lines.append(f"{p.approach:<8} {p.detector:<20} {det:>9} {lat:>8} {fah:>7} {rph:>9}")
    return "\n".join(lines)


# --- the `twinbench reproduce realdata` subcommand ------------------------------------------------

DESCRIPTION = (
    "Replay every recording 'twinbench data list' finds (each on its era's preset: incubator-2021 for "
    "2020-2021, incubator for 2023) with every replay approach and every built-in detector at its "
    "default: recordings with events scored for windows detected and latency, every recording for false "
    "alarms per hour outside the windows. Writes realdata.csv (recording,approach,detector,events,detected,"
    "mean_latency_s,false_alarms_per_h,resets_per_h), the pooled table (summary.json), realdata.png/svg and "
    "manifest.json to --out."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``reproduce realdata``."""
    p.add_argument(
        "--recordings",
        default=None,
        help="comma-separated 'data list' names (default: every present temperature recording with a room sensor)",
    )
    p.add_argument(
        "--approaches",
        default=None,
        help="comma-separated replay approaches (default: " + ",".join(replay.all_approaches()) + ")",
    )
    p.add_argument("--detectors", default=None, help="comma-separated detectors (default: every built-in)")
    p.add_argument(
        "--tune-on",
        default=None,
        metavar="RECORDINGS",
        help="comma-separated lid-closed 'data list' names to choose each detector's threshold on (the most "
        "sensitive with no alarm on any of them, bracketed on its grid; pairs at a grid edge are left out); "
        "they are then left out of the evaluation (default: every detector at its default)",
    )
    base.add_out(p)
    base.add_style(p)
    base.add_no_figures(p)
    base.add_quiet(p)


def _manifest_inputs(
    items: list[Item], notes: list[str], approaches: tuple[str, ...], detectors: tuple[str, ...], tuned: Tuned | None
) -> dict[str, object]:
    from twinbench.data import fetch

    return {
        "recordings": [
            {
                "name": it.name,
                "path": str(it.rec.source),
                "sha256": fetch.sha256_file(Path(it.rec.source)),
                "n_samples": it.rec.n_samples,
                "preset": it.preset,
                "events": None if it.events is None else str(it.events.source),
            }
            for it in items
        ],
        "skipped": notes,
        "approaches": approaches,
        "detectors": detectors,
        "config": replay.ReplayConfig(),
        "event_margin_s": replay.EVENT_MARGIN_S,
        "settings": "every detector at its default (replay.default_settings)"
        if tuned is None
        else {
            "tuned_on": list(tuned.training),
            "thresholds": {
                f"{a}/{d}": {"threshold": s.threshold, "how": s.how} for (a, d), s in tuned.settings.items()
            },
            "not_tuned": {f"{a}/{d}": why for (a, d), why in tuned.untuned.items()},
        },
    }


def run_command(args: argparse.Namespace, argv: list[str]) -> int:
    """``reproduce realdata``: every recording replayed, realdata.csv, the figure and the manifest written."""
    approaches = replay.all_approaches() if args.approaches is None else replay.parse_approaches(args.approaches)
    detectors = default_detectors() if args.detectors is None else replay.parse_detectors(args.detectors)
    items, notes = select(args.recordings)
    tuned: Tuned | None = None
    if args.tune_on is not None:
        training, _ = select(args.tune_on, "--tune-on")
        train = {it.name for it in training}
        if args.recordings is not None and train & {it.name for it in items}:
            both = ", ".join(sorted(train & {it.name for it in items}))
            raise TwinbenchError(
                f"--tune-on and --recordings both name {both}: tune and evaluate on disjoint recordings"
            )
        items = [it for it in items if it.name not in train]
        if not items:
            raise TwinbenchError("--tune-on leaves no recording to evaluate on")
        if any(it.events is not None for it in training):
            named = ", ".join(it.name for it in training if it.events is not None)
            raise TwinbenchError(f"--tune-on: {named} has events; tune on lid-closed recordings (every alarm false)")
    out = results.output_dir(args.out, "realdata")
    display = console.progress(args.quiet)
    t0 = time.perf_counter()
    rows: list[Row] = []
    if args.tune_on is not None:
        if display:
            display(f"choosing thresholds on {args.tune_on} ...")
        tuned = tune_on(training, approaches, detectors)
    for it in items:
        if display:
            display(f"replaying {it.name} ({it.rec.n_samples} samples, preset {it.preset}) ...")
        rows += replay_item(it, approaches, detectors, None if tuned is None else tuned.settings)
    console.done(display)
    pool = pooled(rows)
    with results.atomic_dir(out) as tmp:
        results.write_text(tmp, "realdata.csv", realdata_csv(rows))
        results.write_text(tmp, "summary.json", results.dumps(summary(items, pool)))
        style = base.figure_style(args)
        if style is not None:
            from twinbench.output import figures  # matplotlib: imported only when the figures are drawn

            figures.realdata_figure(
                [(p.approach, p.detector, p.detected_share, p.false_alarms_per_h) for p in pool],
                approaches,
                detectors,
                tmp,
                style=figures.STYLES[style],
            )
        resolved = _manifest_inputs(items, notes, approaches, detectors, tuned)
        results.write_manifest(tmp, resolved, 0, ["twinbench", *argv])
    print(table(pool))
    for n in notes:
        print(f"note: {n}")
    if tuned is not None:
        print(
            f"note: thresholds tuned on {', '.join(tuned.training)} (left out of the table); "
            f"{len(tuned.untuned)} pairs at a grid edge not tuned and left out (manifest.json: not_tuned)"
        )
    hours = sum(float(it.rec.time_s[-1] - it.rec.time_s[0]) for it in items) / 3600.0
    ran = f"{len(items)} recordings ({hours:.1f} h) x {len(approaches)} approaches x {len(detectors)} detectors"
    print(base.closing_line(f"{ran}, pooled over the recordings", t0, out, sep="; "))
    return 0


def study() -> base.Study:
    """Every recording replayed with every approach and detector (issue 26, item 6)."""
    return base.builtin("realdata", DESCRIPTION, add_arguments, run_command)
