"""``twinbench compare DIR [DIR ...]``: a table per metric with honest statistics.

Reads ``runs.csv`` of each results folder (``twinbench run``), or the per-run ``detections.csv``
of a ``reproduce failure`` folder (labels ``approach/detector@case=CASE``, metrics
:data:`DETECTION_METRICS`), or the per-recording rows of a ``reproduce realdata`` folder's
``realdata.csv`` or a ``replay`` folder's ``metrics.csv`` (labels ``approach/detector``, metrics
:data:`RECORDING_METRICS`, one "run" per recording, paired by recording). For every label
(``folder:approach[/detector][@point]``) and metric: the mean over runs with a 95 % percentile bootstrap CI, and the
paired difference against a reference label on the runs both share (same seed entropy and run
index, i.e. the same sensor errors: common random numbers), with its bootstrap CI.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from twinbench.core.errors import TwinbenchError
from twinbench.core.textfiles import cell_number, read_csv_rows, read_json

METRICS = (
    "mean_abs_switch_error_c",
    "rmse_c",
    "coverage_2sigma",
    "syncs",
    "alarm_time_s",
    "reliable_share",
    "reliable_share_hidden",
)
"""Metrics compared (columns of ``runs.csv``)."""
DETECTION_METRICS = ("latency_s", "alarm_time_s")
"""Metrics of a ``reproduce failure`` folder (columns of its ``detections.csv``)."""
RECORDING_METRICS = ("mean_latency_s", "false_alarms_per_h", "resets_per_h")
"""Metrics of a ``reproduce realdata`` or ``replay`` folder, per recording (``realdata.csv``'s columns)."""
ALL_METRICS = (*METRICS, *(m for m in DETECTION_METRICS if m not in METRICS), *RECORDING_METRICS)
"""Every metric ``--metrics`` may name, in the order tables show them."""


BOOTSTRAP_TAG = 0xB0075
"""Spawn key word of the analysis stream (bootstrap resampling), apart from every run's streams."""


def bootstrap_rng(entropy: int) -> np.random.Generator:
    """The bootstrap stream of one CI: a fresh generator from the experiment seed alone, made anew
    for every label and quantity, so a label's CI depends on its own runs and the seed only — not
    on which other labels share its table, nor their order."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(entropy), BOOTSTRAP_TAG])))


class Quantity(NamedTuple):
    """What a results folder's ``_c`` metrics measure, for their labels: the incubator's box
    temperature in °C (:data:`INCUBATOR`), or a plant model's measured state in its unit
    (:func:`quantity_of`)."""

    unit: str
    """The unit of the metrics (°C, m, …)."""
    name: str
    """The measured quantity, as in "|perceived − true NAME|"."""
    short: str
    """Its short name, as in "the true SHORT inside perceived ± 2σ"."""
    switches: str
    """What switches ("heater switches")."""
    symbol: str
    """Its symbol in figure labels ("T")."""
    actuator: str
    """What the command switches ("heater")."""


INCUBATOR = Quantity("°C", "box temperature", "temperature", "heater switches", "T", "heater")
"""The incubator's: the box temperature."""


def metric_info(q: Quantity) -> dict[str, tuple[str, str]]:
    """Per metric: (short heading, what one run's value is), in ``q``'s words and unit."""
    return {
        "mean_abs_switch_error_c": (
            f"mean |switch error| ({q.unit})",
            f"mean over the run's {q.switches} of |perceived − true {q.name}| ({q.unit})",
        ),
        "rmse_c": (
            f"RMSE ({q.unit})",
            f"root mean square of perceived − true {q.name} over every control tick ({q.unit})",
        ),
        "coverage_2sigma": ("coverage ±2σ", f"fraction of control ticks with the true {q.short} inside perceived ± 2σ"),
        "syncs": (
            "syncs per run",
            "control ticks at which the estimator used the reading (MDTS: resets; a KF: every tick)",
        ),
        "alarm_time_s": (
            "first alarm (s)",
            "time of the run's first detector alarm (s); runs without an alarm are left out",
        ),
        "latency_s": (
            "latency (s)",
            "alarm time − fault time (s), negative for an alarm before the fault; runs without an alarm "
            "or without a fault are left out",
        ),
        "reliable_share_hidden": (
            "reliable share (hidden state)",
            "fraction of control ticks at which the twin's σ of its unmeasured state is at most that state's "
            "own limit (system.plants.HEATER_RELIABILITY_LIMIT_C, twinbench's choice): the verdict per state; "
            "blank where not recorded (per-tick estimators, plant models)",
        ),
        "mean_latency_s": (
            "mean latency (s)",
            "a recording's mean over its detected event windows of first alarm − window start (s); "
            "recordings without a detected window are left out",
        ),
        "false_alarms_per_h": (
            "false alarms per hour",
            "a recording's alarms outside every lid and object window, per hour outside them",
        ),
        "resets_per_h": (
            "syncs per hour",
            "a recording's samples at which the approach took the reading by its own rule, per hour",
        ),
        "reliable_share": (
            "reliable share",
            f"fraction of control ticks at which the model's σ of the {q.short} (before the reading) is at "
            "most the run's reliability limit: the paper's reliability verdict (Sec. 4.1); approaches "
            "without a model are left out",
        ),
    }


METRIC_INFO: dict[str, tuple[str, str]] = metric_info(INCUBATOR)
"""Per metric: (short heading, what one run's value is) — for tables, reports and the docs (the
incubator's words; a plant model's folder: :func:`metric_info` of :func:`quantity_of`)."""


def quantity_of(folders: list[Path]) -> Quantity:
    """The quantity the folders' metrics measure, from each ``manifest.json``'s resolved scenarios:
    a plant model's (its ``plant`` name and ``unit``: "the measured state of water-tank", m) or the
    incubator's (no ``unit``; also for a folder without a manifest). Folders of different plants
    are refused: their metrics are in different units."""
    seen: dict[tuple[str, str], Path] = {}
    for f in folders:
        path = Path(f) / "manifest.json"
        m = read_json(path) if path.is_file() else None
        resolved = m.get("resolved") if isinstance(m, dict) else None
        for point in resolved if isinstance(resolved, list) else []:
            sc = point.get("scenario") if isinstance(point, dict) else None
            if isinstance(sc, dict) and isinstance(sc.get("unit"), str) and isinstance(sc.get("plant"), str):
                seen.setdefault((sc["plant"], sc["unit"]), Path(f))
            else:
                seen.setdefault(("incubator", INCUBATOR.unit), Path(f))
    if len(seen) > 1:
        (a, fa), (b, fb) = list(seen.items())[:2]
        raise TwinbenchError(
            f"{fb} is plant {b[0]} ({b[1]}), {fa} is plant {a[0]} ({a[1]}): their metrics are in different "
            "units; compare folders of one plant"
        )
    if not seen or next(iter(seen))[0] == "incubator":
        return INCUBATOR
    plant, unit = next(iter(seen))
    return Quantity(
        unit, f"measured state of {plant}", "measured state", "controller switches", _state_name(plant), "command"
    )


def _state_name(plant: str) -> str:
    """The name of a plant model's measured state (``h1``, ``level``) for axis labels; ``y`` if the
    plant cannot be loaded here (a plug-in not installed)."""
    from twinbench.system import plants
    from twinbench.system.model import PlantModel

    try:
        model = plants.REGISTRY.get(plant)
    except TwinbenchError:
        return "y"
    return model.state_names[model.measured] if isinstance(model, PlantModel) else "y"


FORMATS = ("text", "markdown", "latex", "csv", "json")
"""Output formats of ``twinbench compare --format``."""

CSV_COLUMNS = (
    "metric",
    "label",
    "mean",
    "ci95_lo",
    "ci95_hi",
    "n",
    "diff",
    "diff_ci95_lo",
    "diff_ci95_hi",
    "n_paired",
    "reference",
    "same_as",
)
"""Columns of ``compare --format csv`` (one row per metric and label; blank where undefined)."""


@dataclass(frozen=True)
class Column:
    """One label's per-run values of one metric, keyed by (seed, run)."""

    label: str
    keys: tuple[tuple[int, int], ...]
    values: np.ndarray


STUDY_FOLDERS: tuple[tuple[str, str, str], ...] = (
    ("plants.csv", "reproduce plants", "it has no folder per plant (written by an older twinbench): rerun it"),
    ("tradeoff.csv", "reproduce failure", "tradeoff.csv holds a point per detector threshold, not runs"),
    ("alarms.csv", "replay", "it has no metrics.csv (written by an older twinbench): rerun 'twinbench replay'"),
    ("front.csv", "reproduce tradeoff", "front.csv holds a point per setting, not runs"),
    ("ablation.csv", "reproduce uncertainty", "ablation.csv holds a row per approach, not runs"),
    ("captions.md", "reproduce figures", "it holds figures, not runs"),
)
"""Study folders ``compare`` refuses (marker file, command, why): they hold no per-run ``runs.csv``."""


def missing_runs(folder: Path) -> str:
    """Why ``folder`` cannot be compared: the kind of study folder it is and what it lacks."""
    per_plant = sorted(r.parent.name for r in folder.glob("*/runs.csv"))
    if (folder / "plants.csv").is_file() and per_plant:
        return (
            f"a 'reproduce plants' folder keeps each plant's runs in a folder of its own: compare one plant, "
            f"e.g. 'twinbench compare {folder / per_plant[0]}' (plants: {', '.join(per_plant)})"
        )
    for marker, command, why in STUDY_FOLDERS:
        if (folder / marker).is_file():
            return (
                f"a '{command}' folder has no runs.csv, the per-run metrics compare pairs ({why}); "
                f"use 'twinbench report {folder}'"
            )
    return "no runs.csv (is it a 'twinbench run' results folder?)"


def read_detections(folder: Path) -> dict[str, dict[str, dict[tuple[int, int], float]]]:
    """label → metric → {(seed, run): value} from a ``reproduce failure`` folder's
    ``detections.csv`` (label ``approach[/detector]@case=CASE``; the seed from ``manifest.json``)."""
    path = Path(folder) / "detections.csv"
    rows = read_csv_rows(path, ("approach", "detector", "run", "alarm_time_s", "latency_s"))
    if rows and "case" not in rows[0]:
        raise TwinbenchError(
            f"{path}: no case column (written by an older twinbench): rerun 'twinbench reproduce failure'"
        )
    manifest = Path(folder) / "manifest.json"
    meta = read_json(manifest) if manifest.is_file() else {}
    seed = meta["seed_entropy"] if isinstance(meta, dict) and isinstance(meta.get("seed_entropy"), int) else 0
    out: dict[str, dict[str, dict[tuple[int, int], float]]] = {}
    for i, row in enumerate(rows, start=2):
        label = row["approach"] + ("" if row["detector"] == "none" else f"/{row['detector']}") + f"@case={row['case']}"
        try:
            key = (int(seed), int(row["run"]))
        except ValueError:
            raise TwinbenchError(f"{path}: row {i}: run must be a whole number") from None
        for m in DETECTION_METRICS:
            out.setdefault(label, {}).setdefault(m, {})[key] = cell_number(path, i, m, row[m])
    if not out:
        raise TwinbenchError(f"{path}: no runs after the header")
    return out


def _recording_metric(path: Path, i: int, row: dict[str, str], column: str) -> float:
    """A per-recording cell; blank (not run, nothing detected) is NaN."""
    return math.nan if row[column] == "" else cell_number(path, i, column, row[column])


def read_recordings(folder: Path) -> dict[str, dict[str, dict[tuple[int, int], float]]]:
    """label → metric → {(0, recording index): value} (:data:`RECORDING_METRICS`) from a ``reproduce
    realdata`` folder's ``realdata.csv`` (recordings in their first order) or a ``replay`` folder's
    ``metrics.csv`` (one recording: index 0; the latency the mean over its detected lid and object
    windows). Pairs that did not run (blank rows) have no values."""
    out: dict[str, dict[str, dict[tuple[int, int], float]]] = {}
    real = Path(folder) / "realdata.csv"
    if real.is_file():
        rows = read_csv_rows(real, ("recording", "approach", "detector", *RECORDING_METRICS))
        index: dict[str, int] = {}
        for i, row in enumerate(rows, start=2):
            key = (0, index.setdefault(row["recording"], len(index)))
            label = f"{row['approach']}/{row['detector']}"
            if all(row[m] == "" for m in RECORDING_METRICS):
                continue  # a pair replay does not run
            for m in RECORDING_METRICS:
                out.setdefault(label, {}).setdefault(m, {})[key] = _recording_metric(real, i, row, m)
    else:
        path = Path(folder) / "metrics.csv"
        cols = (
            "approach",
            "detector",
            "lid_detected",
            "lid_latency_mean_s",
            "object_detected",
            "object_latency_mean_s",
        )
        for i, row in enumerate(read_csv_rows(path, (*cols, "false_alarms_per_hour", "syncs_per_hour")), start=2):
            n_det, lat_sum = 0, 0.0
            for kind in ("lid", "object"):
                col = f"{kind}_detected"
                n = int(cell_number(path, i, col, row[col])) if row[col] else 0
                if n:
                    n_det += n
                    lat_sum += n * _recording_metric(path, i, row, f"{kind}_latency_mean_s")
            values = {
                "mean_latency_s": lat_sum / n_det if n_det else math.nan,
                "false_alarms_per_h": _recording_metric(path, i, row, "false_alarms_per_hour"),
                "resets_per_h": _recording_metric(path, i, row, "syncs_per_hour"),
            }
            for m, v in values.items():
                out.setdefault(f"{row['approach']}/{row['detector']}", {}).setdefault(m, {})[(0, 0)] = v
    if not out:
        raise TwinbenchError(f"{folder}: no (approach, detector) rows with values")
    return out


def read_runs(folder: Path) -> dict[str, dict[str, dict[tuple[int, int], float]]]:
    """label → metric → {(seed, run): value} from ``folder/runs.csv`` (a ``reproduce failure``
    folder: :func:`read_detections`; a ``reproduce realdata`` or ``replay`` folder:
    :func:`read_recordings`)."""
    path = Path(folder) / "runs.csv"
    if not Path(folder).is_dir():
        raise TwinbenchError(f"{folder}: no such results folder")
    if not path.is_file() and (Path(folder) / "detections.csv").is_file():
        return read_detections(Path(folder))
    if not path.is_file() and any((Path(folder) / f).is_file() for f in ("realdata.csv", "metrics.csv")):
        return read_recordings(Path(folder))
    if not path.is_file():
        raise TwinbenchError(f"{folder}: {missing_runs(Path(folder))}")
    rows = read_csv_rows(path, ("approach", "detector", "run", "seed"))
    out: dict[str, dict[str, dict[tuple[int, int], float]]] = {}
    fixed = {"approach", "detector", "run", "seed", *METRICS, "switches"}
    extra = [c for c in (rows[0] if rows else {}) if c not in fixed]
    for i, row in enumerate(rows, start=2):
        label = row["approach"] + ("" if row["detector"] == "none" else f"/{row['detector']}")
        if extra:
            label += "@" + ",".join(f"{c}={row[c]}" for c in extra)
        try:
            key = (int(row["seed"]), int(row["run"]))
        except ValueError:
            raise TwinbenchError(f"{path}: row {i}: seed and run must be whole numbers") from None
        for m in METRICS:
            if m in row:
                out.setdefault(label, {}).setdefault(m, {})[key] = cell_number(path, i, m, row[m])
    if not out:
        raise TwinbenchError(f"{path}: no runs after the header")
    return out


def pairing_warnings(folders: list[Path]) -> list[str]:
    """Why runs of different folders may not be paired: different seeds or different experiments
    (read from each folder's ``manifest.json``; a folder without one is not checked)."""
    seen: list[tuple[Path, object, object]] = []
    for f in folders:
        path = Path(f) / "manifest.json"
        if path.is_file():
            m = read_json(path)
            if isinstance(m, dict) and "seed_entropy" in m and "resolved" in m:
                seen.append((Path(f), m["seed_entropy"], m["resolved"]))
    out = []
    for f, seed, resolved in seen[1:]:
        f0, seed0, resolved0 = seen[0]
        if seed != seed0:
            out.append(f"{f} has seed {seed}, {f0} has seed {seed0}: their runs share no sensor errors")
        elif resolved != resolved0:
            out.append(f"{f} and {f0} are different experiments: paired differences compare unlike set-ups")
    return out


def _boot(values: np.ndarray, rng: np.random.Generator, n_boot: int = 2000) -> tuple[float, float, float]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return float("nan"), float("nan"), float("nan")
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    boot = v[idx].mean(axis=1)
    lo, hi = np.quantile(boot, [0.025, 0.975])
    m = float(v.mean())
    return m, min(float(lo), m), max(float(hi), m)


def _label_seed(keys: object, fallback: int) -> int:
    """The seed entropy of a label's runs (the ``seed`` column of ``runs.csv``): its CIs' stream
    (:func:`bootstrap_rng`) — as the ``run`` that wrote the folder used; ``fallback`` if mixed."""
    seeds = {k[0] for k in keys}  # type: ignore[attr-defined]
    return next(iter(seeds)) if len(seeds) == 1 else int(fallback)


def _same_key(vals: dict[tuple[int, int], float]) -> tuple[tuple[tuple[int, int], str], ...]:
    return tuple((k, float(vals[k]).hex()) for k in sorted(vals))


def compare(
    folders: list[Path],
    reference: str | None,
    seed: int = 0,
    labels: list[str] | None = None,
    metrics: list[str] | None = None,
) -> dict[str, object]:
    """The comparison as a dict: metric → label → {mean, ci95, n, diff, diff_ci95, n_paired[, same_as]}.

    Every CI is the percentile bootstrap (2000 replicates) of a stream made afresh for that label
    and quantity from the seed of its runs (:func:`bootstrap_rng`): a label's CI is the same in
    every table it appears in, whatever else is compared, and equals the CI of the ``twinbench
    run`` that wrote it when each run has as many switches. A row whose runs are identical to an
    earlier row's (the same values on the same seeds and runs, e.g. MDTS and MDTS/nis without a
    fault) gets ``same_as``: that row's label (the text, Markdown and LaTeX tables print them as
    one row). ``labels`` / ``metrics``: only these, in this order (the reference is still
    compared against if left out); unknown ones give a one-line error. ``seed``: the stream of a
    label whose runs have several seeds.
    """
    data: dict[str, dict[str, dict[tuple[int, int], float]]] = {}
    multi = len(folders) > 1
    names = [Path(f).name for f in folders]
    if len(set(names)) < len(names):  # same basename twice: label by the path as given
        names = [str(f) for f in folders]
    if len(set(names)) < len(names):
        raise TwinbenchError("the same results folder is listed twice")
    for f, name in zip(folders, names):
        for label, d in read_runs(f).items():
            data[f"{name}:{label}" if multi else label] = d
    if not data:
        raise TwinbenchError("nothing to compare: the folders hold no runs")
    all_labels = list(data)
    if labels is not None:
        unknown = [x for x in labels if x not in data]
        if unknown:
            raise TwinbenchError(f"--labels: {', '.join(map(repr, unknown))} not among: {', '.join(all_labels)}")
    shown = all_labels if labels is None else list(dict.fromkeys(labels))
    if metrics is not None:
        unknown = [x for x in metrics if x not in ALL_METRICS]
        if unknown:
            raise TwinbenchError(f"--metrics: {', '.join(map(repr, unknown))} not among: {', '.join(ALL_METRICS)}")
    shown_metrics = ALL_METRICS if metrics is None else tuple(dict.fromkeys(metrics))
    if reference is None:  # the first label with a value to compare (a failure folder's PT detects nothing)
        has_value = lambda x: any(math.isfinite(v) for m in shown_metrics for v in data[x].get(m, {}).values())
        ref = next((x for x in shown if has_value(x)), shown[0])
    else:
        ref = reference
    if ref not in data:
        raise TwinbenchError(f"--reference {ref!r} is not one of: {', '.join(all_labels)}")
    out: dict[str, object] = {"reference": ref}
    for m in shown_metrics:
        block: dict[str, object] = {}
        first_of: dict[tuple[tuple[tuple[int, int], str], ...], str] = {}
        for label in shown:
            if m not in data[label]:
                continue
            vals = data[label][m]
            keys = sorted(vals)
            arr = np.array([vals[k] for k in keys])
            if label != ref and not np.isfinite(arr).any():
                continue  # no value in any run (PT's model σ, a run set without alarms): no row
            mean, lo, hi = _boot(arr, bootstrap_rng(_label_seed(keys, seed)))
            row: dict[str, object] = {"mean": mean, "ci95": [lo, hi], "n": int(np.isfinite(arr).sum())}
            if label != ref and m in data[ref]:
                common = sorted(set(vals) & set(data[ref][m]))
                if not common:
                    raise TwinbenchError(
                        f"{label} and the reference {ref} have no run in common (same seed and run index): "
                        "nothing to pair; compare folders run with the same seed"
                    )
                d = np.array([vals[k] - data[ref][m][k] for k in common])
                dm, dlo, dhi = _boot(d, bootstrap_rng(_label_seed(common, seed)))
                row.update({"diff": dm, "diff_ci95": [dlo, dhi], "n_paired": int(np.isfinite(d).sum())})
            key = _same_key(vals)
            if key in first_of and label != ref:
                row["same_as"] = first_of[key]
            elif key not in first_of or label == ref:
                first_of[key] = label
            block[label] = row
        if any(np.isfinite(r["mean"]) for r in block.values()):  # type: ignore[index]
            out[m] = block
    return out


def shown_rows(block: dict[str, object]) -> list[tuple[str, dict[str, object]]]:
    """The rows a printed table shows: a row with ``same_as`` folded into that row's label
    ("MDTS = MDTS/nis": identical runs, one row)."""
    names: dict[str, list[str]] = {}
    for label, r in block.items():
        assert isinstance(r, dict)
        names.setdefault(str(r["same_as"]) if "same_as" in r else label, []).append(label)
    return [(" = ".join(names[label]), r) for label, r in block.items() if isinstance(r, dict) and "same_as" not in r]


def _column_decimals(block: dict[str, object]) -> tuple[int, int]:
    """Decimals of a metric's mean column and its difference column: the finest that any row's CI
    needs to show its width to two significant figures (:func:`decimals_for`), so a column keeps
    one number of decimals; a column of zero-width CIs only (a constant) gets 4, or 0 for whole
    numbers."""
    rows = [r for r in block.values() if isinstance(r, dict)]
    means = [r["mean"] for r in rows if isinstance(r["mean"], (int, float)) and math.isfinite(r["mean"])]
    whole = bool(means) and all(float(v).is_integer() for v in means)
    default = 0 if whole else 4
    nd = [decimals_for(float(r["ci95"][0]), float(r["ci95"][1]), -1) for r in rows]
    nd_diff = [decimals_for(float(r["diff_ci95"][0]), float(r["diff_ci95"][1]), -1) for r in rows if "diff_ci95" in r]
    mean_nd = max(nd, default=-1)
    diff_nd = max(nd_diff, default=-1)
    return (default if mean_nd < 0 else mean_nd), (default if diff_nd < 0 else diff_nd)


def table(result: dict[str, object]) -> str:
    """Printed tables, one per metric; each column's decimals from its CI widths
    (:func:`_column_decimals`), each column as wide as its widest cell."""
    ref = str(result["reference"])
    lines = [f"reference: {ref} (paired differences on common seeds and runs)"]
    for m, block in _blocks(result):
        decimals = _column_decimals(block)
        rows, same = [], []
        for label, r in shown_rows(block):
            names = label.split(" = ")
            short = names[0] if len(names) == 1 else f"{names[0]} (+{len(names) - 1} same)"
            rows.append([short, *_number_cells(r, label, ref, decimals, "(ref)"), str(r["n"])])
            if len(names) > 1:
                same.append(f"  identical runs: {label}")
        head = ["label", "mean", "95% CI", "diff vs ref", "95% CI", "n"]
        width = [max(len(c) for c in col) for col in zip(head, *rows)]
        lines.append(f"\n{m}")
        for cells in (head, *rows):
            lines.append(
                "  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, width)))
            )
        lines += same
    return "\n".join(lines)


def decimals_for(lo: float, hi: float, default: int = 4) -> int:
    """Decimal places that show a CI of width ``hi - lo`` to two significant figures (the usual
    rule for reporting an uncertainty: JCGM 100:2008 (GUM) 7.2.6); ``default`` for a zero or
    undefined width (a CI narrower than 1e-9 relative is zero: a constant over runs), at most 8."""
    width = hi - lo
    if not (math.isfinite(width) and width > 1e-9 * max(1.0, abs(hi))):  # zero up to rounding: a constant
        return default
    return int(min(8, max(0, 1 - math.floor(math.log10(width)))))


def _blocks(result: dict[str, object]) -> Iterator[tuple[str, dict[str, dict[str, object]]]]:
    """(metric, its rows by label) of a comparison in order, the reference's name left out."""
    for m, block in result.items():
        if m == "reference":
            continue
        assert isinstance(block, dict)
        yield m, block


def _rows(result: dict[str, object]) -> list[tuple[str, str, dict[str, object]]]:
    """(metric, label, row) of a comparison in order."""
    out = []
    for m, block in _blocks(result):
        for label, r in block.items():
            out.append((m, label, r))
    return out


def _f(x: object, nd: int) -> str:
    return "–" if not isinstance(x, (int, float)) or not math.isfinite(x) else f"{x:.{nd}f}"


def _number_cells(
    r: dict[str, object], label: str, ref: str, decimals: tuple[int, int], ref_mark: str
) -> tuple[str, str, str, str]:
    """A row's mean, 95 % CI, paired difference against ``ref`` and its CI, formatted with
    ``decimals`` (the means', the differences'); ``ref_mark`` as the difference of the reference's row."""
    nd, dnd = decimals
    ci = f"[{_f(r['ci95'][0], nd)}, {_f(r['ci95'][1], nd)}]"  # type: ignore[index]
    if "diff" in r:
        diff, dci = _f(r["diff"], dnd), f"[{_f(r['diff_ci95'][0], dnd)}, {_f(r['diff_ci95'][1], dnd)}]"  # type: ignore[index]
    else:
        diff, dci = (ref_mark if ref in label.split(" = ") else ""), ""
    return _f(r["mean"], nd), ci, diff, dci


def markdown(result: dict[str, object], quantity: Quantity = INCUBATOR) -> str:
    """GitHub-flavoured Markdown: one table per metric, each column's decimals from its CI widths (:func:`_column_decimals`); headings
    in ``quantity``'s unit (:func:`quantity_of`)."""
    info = metric_info(quantity)
    ref = result["reference"]
    lines = [f"Reference: **{ref}** (paired differences on common seeds and runs).", ""]
    for m, block in _blocks(result):
        lines += [
            f"**{info.get(m, (m, ''))[0]}** (`{m}`)",
            "",
            "| label | mean | 95% CI | diff vs ref | diff 95% CI | n |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        nd, dnd = _column_decimals(block)
        for label, r in shown_rows(block):
            mean, ci, diff, dci = _number_cells(r, label, str(ref), (nd, dnd), "(ref)")
            name = label.replace("|", "\\|")
            lines.append(f"| {name} | {mean} | {ci} | {diff} | {dci} | {r['n']} |")
        lines.append("")
    return "\n".join(lines)


_TEX = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


def tex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped."""
    return "".join(_TEX.get(c, c) for c in text)


def _tex_unit(text: str) -> str:
    return tex_escape(text).replace("°C", r"\si{\degreeCelsius}").replace("±2σ", r"$\pm 2\sigma$").replace("|", r"$|$")


def latex(result: dict[str, object], quantity: Quantity = INCUBATOR) -> str:
    """A LaTeX ``table`` with booktabs rules (``\\usepackage{booktabs,siunitx}``): per metric a block
    of rows label, mean, 95 % CI, paired difference against the reference and its CI, n. Decimals
    per column from its CI widths (:func:`_column_decimals`); identical rows as one; headings in ``quantity``'s unit."""
    info = metric_info(quantity)
    ref = str(result["reference"])
    out = [
        "% twinbench compare --format latex; needs \\usepackage{booktabs} and \\usepackage{siunitx}",
        "\\begin{table}[t]",
        "  \\centering",
        "  \\small",
        "  \\begin{tabular}{lrrrrr}",
        "    \\toprule",
        f"    label & mean & 95\\,\\% CI & $\\Delta$ vs {tex_escape(ref)} & 95\\,\\% CI of $\\Delta$ & $n$ \\\\",
    ]
    for m, block in _blocks(result):
        out.append("    \\midrule")
        out.append(f"    \\multicolumn{{6}}{{l}}{{\\textit{{{_tex_unit(info.get(m, (m, ''))[0])}}}}} \\\\")
        nd, dnd = _column_decimals(block)
        for label, r in shown_rows(block):
            cells = [tex_escape(label), *_number_cells(r, label, ref, (nd, dnd), "(ref.)"), str(r["n"])]
            cells[1:5] = [c.replace("-", "$-$") for c in cells[1:5]]  # a minus sign, not a hyphen
            out.append("    " + " & ".join(c.replace("–", "--") for c in cells) + " \\\\")
    out += [
        "    \\bottomrule",
        "  \\end{tabular}",
        f"  \\caption{{Mean over runs with 95\\,\\% bootstrap CI; $\\Delta$: paired difference against "
        f"{tex_escape(ref)} on common seeds and runs, with its 95\\,\\% bootstrap CI.}}",
        "  \\label{tab:twinbench-compare}",
        "\\end{table}",
    ]
    return "\n".join(out)


def csv_text(result: dict[str, object]) -> str:
    """One row per metric and label (:data:`CSV_COLUMNS`), full precision, blank where undefined."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)

    def num(x: object) -> str:
        return "" if not isinstance(x, (int, float)) or not math.isfinite(x) else repr(x)

    ref = str(result["reference"])
    for m, label, r in _rows(result):
        d_ci = r.get("diff_ci95", [None, None])
        w.writerow(
            [
                m,
                label,
                num(r["mean"]),
                num(r["ci95"][0]),
                num(r["ci95"][1]),
                r["n"],  # type: ignore[index]
                num(r.get("diff")),
                num(d_ci[0]),
                num(d_ci[1]),
                r.get("n_paired", ""),
                ref,
                r.get("same_as", ""),
            ]
        )  # type: ignore[index]
    return buf.getvalue()


def render(result: dict[str, object], fmt: str, quantity: Quantity = INCUBATOR) -> str:
    """The comparison in one of :data:`FORMATS` (``json``: the dict as JSON); Markdown and LaTeX
    headings in ``quantity``'s unit (:func:`quantity_of`)."""
    if fmt == "text":
        return table(result)
    if fmt == "markdown":
        return markdown(result, quantity)
    if fmt == "latex":
        return latex(result, quantity)
    if fmt == "csv":
        return csv_text(result).rstrip("\n")
    if fmt == "json":
        import json

        def clean(o: object) -> object:
            if isinstance(o, dict):
                return {k: clean(v) for k, v in o.items()}
            if isinstance(o, list):
                return [clean(v) for v in o]
            return None if isinstance(o, float) and not math.isfinite(o) else o

        return json.dumps(clean(result), indent=2, allow_nan=False)
    raise TwinbenchError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
