"""``twinbench report DIR``: the tables and figures of a results folder, in a Markdown report.

Every kind of results folder is handled (:func:`kind_of`): a ``reproduce paper`` folder
(``nominal``), a ``twinbench run`` folder (``run``), ``reproduce failure`` (``failure``),
``reproduce uncertainty`` (``uncertainty``), ``reproduce tradeoff`` (``tradeoff``), ``replay``
(``replay``) and ``reproduce plants`` (``plants``). The report has the folder's tables, each followed by what every column means
(:data:`COLUMN_DOCS`, also in the docs' results page), and its figures: those that can be drawn
from the data files are redrawn into ``figures/`` (PNG and SVG, or with ``style="paper"`` PDF, SVG
and PNG sized for a two-column paper); those a study drew from data it does not store (the
failure runs' traces, the replay bands, the Monte Carlo flow pipes) are shown from the folder.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from twinbench.analysis import compare
from twinbench.analysis.compare import Quantity
from twinbench.core import writes
from twinbench.core.errors import TwinbenchError
from twinbench.core.textfiles import cell_number, read_csv_rows, read_json

if TYPE_CHECKING:
    from twinbench.output.figures import Style

KINDS = ("nominal", "run", "failure", "uncertainty", "tradeoff", "replay", "realdata", "plants")
"""The results-folder kinds a report knows (anything else gets its figures only)."""

FRONT_INTERPOLATED = (
    "value",
    "mean_abs_switch_error_c",
    "ci_lo",
    "ci_hi",
    "rmse_c",
    "rmse_ci_lo",
    "rmse_ci_hi",
    "coverage_2sigma",
)
"""The figures of a point of a communication-accuracy front (``reproduce tradeoff``'s ``front.csv``)
that its ``matched.csv`` interpolates at a sync rate."""
FRONT_COLUMNS = ("semantics", "approach", "parameter", "value", "syncs_per_hour", *FRONT_INTERPOLATED[1:], "runs")
"""The columns of ``reproduce tradeoff``'s ``front.csv`` (written by :mod:`twinbench.studies.tradeoff`)."""


FILES: dict[str, tuple[str, ...]] = {
    "switch_errors.csv": ("approach", "error"),
    "uncertainty.csv": ("approach", "sigma_reading", "sigma_model", "sigma_fused"),
    "trace_run0.csv": ("approach", "time_s", "true_t", "perceived_t", "perceived_sigma", "command"),
    "tradeoff.csv": ("approach", "detector", "parameter", "value", "false_alarms_per_hour", "latency_median_s"),
    "runs.csv": ("approach", "detector", "run"),
    "ablation.csv": (
        "table",
        "approach",
        "reliability_limit_c",
        "mean_abs_switch_error_c",
        "ci95_lo",
        "ci95_hi",
        "syncs_per_run",
        "coverage_2sigma",
    ),
    "front.csv": FRONT_COLUMNS,
    "events.csv": ("event", "kind", "time_s"),
}
"""The data files a report reads (when present) and the columns each must have."""

STUDY_FIGURES = (
    ("failure.png", "Failure of the box: true temperature and heater of run 0"),
    ("flow_pipes.png", "Open-loop flow pipes of the three propagation rules"),
    ("replay.png", "Replay of the recording: prior T ± 2σ and alarms"),
    ("realdata.png", "Every recording: windows detected and false alarms per hour, pooled"),
)
"""Figures a study draws from data its folder does not keep: shown from the folder as they are."""

COLUMN_DOCS: dict[str, tuple[tuple[str, str], ...]] = {
    "nominal": (),  # nominal_docs(compare.INCUBATOR), below
    "failure-detection": (
        (
            "fault",
            "the fault case: reference (G_box 0.74 → 6 W/K and C_heater 243.46 → 153.46 J/K at 600 s) or small (G_box × 1.5 at 600 s)",
        ),
        ("approach/detector", "the approach and the detector watching it (PT/none: no detector)"),
        ("runs", "Monte Carlo runs of the case"),
        (
            "detected",
            "runs whose first alarm came after the fault and within the deadline (300 s); CLI column `detected`",
        ),
        ("missed", "runs with no alarm within the deadline after the fault; CLI column `missed`"),
        ("early", "runs that alarmed before the fault (false alarms: safe mode from then on); CLI column `early`"),
        ("latency median (s)", "median over the detected runs of alarm time − fault time; CLI column `lat med`"),
        ("latency range (s)", "smallest and largest latency of the detected runs"),
        ("max T after fault (°C)", "highest true box temperature of any run from the fault on; CLI column `maxT`"),
        (
            "heater energy after fault (kJ)",
            "mean over runs of the heater energy spent from the fault on, Σ command × P_on × control period; CLI column `E kJ`",
        ),
    ),
    "failure-false-alarms": (
        ("approach/detector", "the approach and its detector, on fault-free runs"),
        ("false alarms", "runs that alarmed (an alarm latches: at most one per run)"),
        ("hours monitored", "hours of run time until each run's alarm, or to its end"),
        ("false alarms per hour", "false alarms / hours monitored; CLI column `FA/h` (rows `none`)"),
        ("mean run length (h)", "hours monitored / false alarms; with no alarm the hours monitored, a lower bound (≥)"),
    ),
    "failure-sweep": (
        ("approach/detector", "one trade-off curve"),
        (
            "parameter = value",
            "the detector's threshold (r: consistency degree, gate: NIS χ² gate, h: CUSUM threshold)",
        ),
        ("false alarms per hour", "on fault-free runs at that threshold"),
        ("latency median (s)", "on the small fault; – : no run detected it (all early or missed)"),
        ("detected / missed / early", "runs of the small fault, as in the detection table"),
    ),
    "run": (
        ("label", "`approach[/detector][@swept key=value]` of the experiment"),
        ("mean", "mean of the metric over the label's runs"),
        ("95% CI", "95 % percentile bootstrap interval of that mean (2000 resamples of the runs)"),
        ("diff vs ref", "mean over common runs (same seed and run index: the same sensor errors) of label − reference"),
        ("diff 95% CI", "95 % bootstrap interval of the paired difference; one excluding 0 is a difference"),
        ("n", "runs with a finite value of the metric"),
    ),
    "uncertainty-sigma": (
        (
            "rule",
            "how the twin's σ is propagated: paper (the authors' rules, with the dt² term), paper without dt², linear (first order with correlations), Monte Carlo (parameter draws)",
        ),
        ("σ_T at end (°C)", "σ of the twin's T after the last step of the schedule"),
        ("max σ_T (°C)", "largest σ of T over the schedule"),
        ("coverage vs MC", "fraction of time steps where mean ± 2σ covers the Monte Carlo spread's nominal 95.4 %"),
        ("coverage vs truth", "fraction of time steps with the true plant inside mean ± 2σ"),
    ),
    "uncertainty-ablation": (
        ("approach", "approach in the closed loop (-L: the linear twin)"),
        ("limit (°C)", "MDTS's reliability limit on the twin's σ_T (– : not MDTS)"),
        ("mean |switch error| (°C)", "as in the nominal table"),
        ("95% CI", "bootstrap interval of that mean over runs"),
        ("syncs/run", "resets (MDTS) or updates (KF) per run"),
        ("coverage ±2σ", "fraction of ticks with the true temperature inside perceived ± 2σ"),
    ),
    "tradeoff": (
        ("semantics", "paper or linear: which twin MDTS uses (the Kalman filters do not depend on it)"),
        ("approach", "MDTS / MDTS-L, the triggered Kalman filters VKF, IKF, PKF and the end points BKF, UADT"),
        ("parameter = value", "the swept threshold (none: an end point)"),
        ("syncs/h", "mean syncs per run / run duration in hours (1200/h: every 3 s tick)"),
        ("mean |switch error| (°C)", "with its 95 % run-bootstrap CI"),
        ("RMSE (°C)", "root mean square of perceived − true over all ticks, with its CI"),
        ("coverage ±2σ", "fraction of ticks with the true temperature inside perceived ± 2σ"),
        ("runs", "Monte Carlo runs of the point"),
    ),
    "realdata": (
        ("approach / detector", "the approach replayed over every recording and the detector watching it"),
        ("detected", "labelled event windows (lid opened, object placed) with an alarm, of all windows"),
        ("latency (s)", "mean over the detected windows of the first alarm in the window minus its start"),
        ("false alarms/h", "alarms outside every window per hour outside them, over every recording"),
        ("resets/h", "syncs per hour (MDTS resets, a KF's updates)"),
    ),
    "replay": (
        ("approach / detector", "the approach replayed over the recording and the detector watching it"),
        ("threshold", "the detector's threshold (! : no clean setting on the tuning run)"),
        ("latency opening k (s)", "first alarm after lid opening k minus its opening time; miss: none in the window"),
        ("false alarms", "alarms outside the lid-open windows (each with its margin)"),
        ("false alarms per hour", "false alarms / hours of recording outside the windows"),
        (
            "resets",
            "samples at which the approach took the reading into its state by its own rule (MDTS/MDTS-L resets, the KFs' and plug-ins' updates; UADT none), as syncs in metrics.csv",
        ),
    ),
}
"""What each column of each report table means (the docs' results page lists the same)."""


def nominal_docs(q: Quantity) -> tuple[tuple[str, str], ...]:
    """The columns of the errors table in ``q``'s words and unit (a plant model's ``run`` folder:
    its measured state; :func:`twinbench.analysis.compare.quantity_of`)."""
    sigma = "σ_T" if q == compare.INCUBATOR else "σ"
    of = "T" if q == compare.INCUBATOR else "the measured state"
    return (
        ("approach", 'the approach (PT, UAPT, UADT, MDTS, KF, …; README "Approaches")'),
        (
            f"mean |switch error| ({q.unit})",
            f"mean over runs and {q.switches} of |perceived − true {q.name}| at the switch",
        ),
        ("95% CI", "95 % percentile bootstrap interval of that mean over runs"),
        (f"median ({q.unit})", "median of |perceived − true| over all switches"),
        ("coverage ±2σ", f"fraction of control ticks with the true {q.short} inside perceived ± 2σ (– : no σ)"),
        ("syncs/run", "times per run the twin took information from the plant (MDTS resets; a KF: every tick)"),
        (f"{sigma} end ({q.unit})", f"the twin's σ of {of} after the last step (– : no twin)"),
    )


COLUMN_DOCS["nominal"] = nominal_docs(compare.INCUBATOR)
COLUMN_DOCS["plants"] = (
    ("plant", "the plant (incubator: °C; water-tank, three-tank: m)"),
    ("approach", "the approach (on the incubator EKF is the KF, BKF, and UKF is BUKF)"),
    (
        "mean_abs_switch_error",
        "mean |perceived − true| of the measured state at controller switches, in the plant's unit",
    ),
    ("ci95_lo, ci95_hi", "its 95 % run-bootstrap CI"),
    ("switches_per_h, syncs_per_h", "controller switches and syncs (twin resets, Kalman updates) per hour of run"),
    ("coverage_2sigma", "fraction of ticks with the true value inside perceived ± 2σ (ideal 0.95)"),
    ("nees_mean, nis_mean", "mean NEES and NIS of the approach's model (ideal 1)"),
    ("wall_s", "wall time of the approach's runs on this machine (not a result)"),
)
COLUMN_DOCS["plants_other"] = (
    (
        "paired.csv",
        "difference of per-run mean |switch error| (first − second) with its bootstrap CI; negative: the first is better",
    ),
    (
        "faults.csv",
        "per approach, detector and fault: runs, detected (alarm at or after the fault), early_alarms (before it), latency mean/max (s), false_alarms_per_h on fault-free runs",
    ),
    (
        "front.csv",
        "syncs per hour against mean |switch error| (with CI): MDTS at reliability limits × limit_factor, MDTS-L, UADT, the EKF and the triggered EKFs",
    ),
    (
        "coverage.csv",
        "open loop, Monte Carlo over the twin's parameter and initial-state belief: fraction inside the linear twin's and the paper twin's ±2σ; σ_linear / σ_MC at the end",
    ),
)

PLANT_FILES: dict[str, tuple[str, ...]] = {
    "plants.csv": ("plant", "approach", "mean_abs_switch_error", "ci95_lo", "ci95_hi", "syncs_per_h"),
    "paired.csv": ("plant", "difference", "mean", "ci95_lo", "ci95_hi"),
    "faults.csv": ("plant", "approach", "detector", "fault", "detected"),
    "front.csv": ("plant", "approach", "limit_factor", "syncs_per_h", "mean_abs_switch_error"),
    "coverage.csv": ("plant", "coverage_linear_2sigma", "coverage_paper_2sigma"),
}
"""The data files of a ``reproduce plants`` folder and the columns each must have."""


def _label(row: dict[str, str]) -> str:
    det = row["detector"] if "detector" in row else "none"
    return row["approach"] if det == "none" else f"{row['approach']}/{det}"


def read_summary(folder: Path) -> dict[str, object]:
    """The ``summary.json`` of a results folder, checked (one-line errors naming the folder or file)."""
    if not folder.is_dir():
        raise TwinbenchError(f"{folder}: no such results folder")
    if not (folder / "summary.json").is_file() and (folder / "realdata.csv").is_file():
        raise TwinbenchError(
            f"{folder}: no summary.json (written by an older twinbench): rerun 'twinbench reproduce realdata'"
        )
    if not (folder / "summary.json").is_file():
        raise TwinbenchError(f"{folder}: no summary.json (not a complete results folder)")
    summary = read_json(folder / "summary.json")
    if not isinstance(summary, dict):
        raise TwinbenchError(f"{folder / 'summary.json'}: expected a JSON object")
    return summary


def _load(folder: Path) -> tuple[dict[str, list[dict[str, str]]], dict[str, object]]:
    """Every data file of ``folder`` and its summary, read and checked before anything is written."""
    summary = read_summary(folder)
    plants = (folder / "plants.csv").is_file()
    files = PLANT_FILES if plants else FILES

    def present(path: Path) -> bool:  # reproduce plants writes an empty file for a part it skipped
        return path.is_file() and not (plants and path.stat().st_size == 0)

    tables = {name: read_csv_rows(folder / name, cols) for name, cols in files.items() if present(folder / name)}
    return tables, summary


def kind_of(folder: Path, summary: dict[str, object]) -> str:
    """Which command made the folder: one of :data:`KINDS`, or ``other``."""
    if (folder / "plants.csv").is_file():
        return "plants"
    if (folder / "front.csv").is_file():
        return "tradeoff"
    if (folder / "realdata.csv").is_file() and isinstance(summary.get("realdata"), dict):
        return "realdata"
    if "recording" in summary and "results" in summary:
        return "replay"
    if "calibration" in summary and "ablation" in summary:
        return "uncertainty"
    if isinstance(summary.get("reference"), dict) and "none" in summary:
        return "failure"
    if (folder / "runs.csv").is_file():
        return "run"
    if "approaches" in summary:
        return "nominal"
    return "other"


def _num(path: Path, i: int, column: str, row: dict[str, str]) -> float:
    return cell_number(path, i, column, row[column])


def _opt(path: Path, i: int, column: str, row: dict[str, str]) -> float:
    return math.nan if row.get(column, "") == "" else cell_number(path, i, column, row[column])


def _g(x: object, digits: int = 4) -> str:
    """A table cell: ints as they are, floats to ``digits`` significant figures, – for none."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x).replace("|", "\\|")


def _ci(lo: object, hi: object) -> str:
    """[lo, hi] with decimals from the CI width (:func:`twinbench.analysis.compare.decimals_for`)."""
    if not isinstance(lo, (int, float)) or not isinstance(hi, (int, float)) or not math.isfinite(lo + hi):
        return "–"
    nd = compare.decimals_for(float(lo), float(hi))
    return f"[{lo:.{nd}f}, {hi:.{nd}f}]"


def _mean(v: object, lo: object, hi: object) -> str:
    """A mean shown to the decimals of its CI (:func:`_ci`)."""
    if not isinstance(v, (int, float)) or not math.isfinite(v):
        return "–"
    if not isinstance(lo, (int, float)) or not isinstance(hi, (int, float)) or not math.isfinite(lo + hi):
        return _g(v)
    return f"{v:.{compare.decimals_for(float(lo), float(hi))}f}"


def _table(headers: list[str], rows: list[list[str]]) -> list[str]:
    heads = [h.replace("|", "\\|") for h in headers]
    return ["| " + " | ".join(heads) + " |", "|" + "---|" * len(headers), *("| " + " | ".join(r) + " |" for r in rows)]


def _columns(key: str, docs: tuple[tuple[str, str], ...] | None = None) -> list[str]:
    """The "Columns:" list of table ``key`` (or of ``docs``, its columns in a plant's words)."""
    return ["", "Columns:", "", *(f"- **{name}**: {what}" for name, what in (docs or COLUMN_DOCS[key])), ""]


def _metrics_of(summary: dict[str, object]) -> dict[str, dict[str, object]]:
    if isinstance(summary.get("metrics"), dict):
        return summary["metrics"]  # type: ignore[return-value]
    m: dict[str, dict[str, object]] = {}
    if isinstance(summary.get("approaches"), dict):
        for app, s in summary["approaches"].items():  # type: ignore[union-attr]
            for k, v in s.items():
                m.setdefault(k, {})[app] = v
    return m


def _nominal_section(summary: dict[str, object], q: Quantity) -> list[str]:
    m = _metrics_of(summary)
    if "mean_abs_switch_error_c" not in m:
        return []
    rows = []
    for label, v in m["mean_abs_switch_error_c"].items():

        def get(key: str, label: str = label) -> object:
            return m.get(key, {}).get(label)

        rows.append(
            [
                label,
                _mean(v["value"], *v["ci95"]),  # type: ignore[index]
                _ci(*v["ci95"]),
                _g(get("median_abs_switch_error_c")),  # type: ignore[index]
                _g(get("coverage_2sigma"), 3),
                _g(get("syncs_per_run")),
                _g(get("final_twin_sigma_t_c")),
            ]
        )
    docs = nominal_docs(q)
    title = "## Errors at heater switches" if q == compare.INCUBATOR else "## Errors at controller switches"
    return [title, "", *_table([h for h, _ in docs], rows), *_columns("nominal", docs)]


def _run_section(folder: Path, q: Quantity) -> list[str]:
    labels = list(compare.read_runs(folder))
    ref = "MDTS" if "MDTS" in labels else labels[0]
    result = compare.compare([folder], ref)
    return [
        "## Comparison on common seeds",
        "",
        f"`twinbench compare {folder.name} --reference {ref} --format markdown`:",
        "",
        compare.markdown(result, q),
        *_columns("run"),
        "Metrics: " + "; ".join(f"`{k}`: {v[1]}" for k, v in compare.metric_info(q).items()) + ".",
        "",
    ]


def _failure_section(summary: dict[str, object], tables: dict[str, list[dict[str, str]]]) -> list[str]:
    out = ["## Detection of the fault", ""]
    rows = []
    for case in ("reference", "small"):
        block = summary.get(case)
        if not isinstance(block, dict):
            continue
        for key, s in block.items():
            lr = s.get("latency_range_s")
            rows.append(
                [
                    case,
                    key,
                    _g(s.get("runs")),
                    _g(s.get("detected_within_deadline")),
                    _g(s.get("missed")),
                    _g(s.get("alarms_before_fault")),
                    _g(s.get("latency_median_s")),
                    "–" if not lr else f"{lr[0]:g}–{lr[1]:g}",
                    _g(s.get("max_true_t_after_fault_c"), 3),
                    _g(s.get("heater_energy_after_fault_kj_mean"), 3),
                ]
            )
    out += [*_table([h for h, _ in COLUMN_DOCS["failure-detection"]], rows), *_columns("failure-detection")]
    block = summary.get("none")
    if isinstance(block, dict):
        rows = []
        for key, s in block.items():
            mrl = s.get("mean_run_length_h")
            lb = s.get("mean_run_length_lower_bound_h")
            rows.append(
                [
                    key,
                    _g(s.get("false_alarms")),
                    _g(s.get("hours_monitored"), 3),
                    _g(s.get("false_alarms_per_hour"), 3),
                    _g(mrl, 3) if mrl is not None else f"≥ {_g(lb, 3)}",
                ]
            )
        out += [
            "## False alarms on fault-free runs",
            "",
            *_table([h for h, _ in COLUMN_DOCS["failure-false-alarms"]], rows),
            *_columns("failure-false-alarms"),
        ]
    if "tradeoff.csv" in tables:
        rows = [
            [
                f"{r['approach']}/{r['detector']}",
                f"{r['parameter']} = {r['value']}",
                _g(_float(r["false_alarms_per_hour"]), 3),
                _g(_float(r["latency_median_s"])),
                f"{r.get('detected', '')} / {r.get('missed', '')} / {r.get('alarms_before_fault', '')}",
            ]
            for r in tables["tradeoff.csv"]
        ]
        out += [
            "## Threshold sweep (trade-off curves)",
            "",
            *_table([h for h, _ in COLUMN_DOCS["failure-sweep"]], rows),
            *_columns("failure-sweep"),
        ]
    return out


def _float(text: str) -> float:
    try:
        return float(text) if text != "" else math.nan
    except ValueError:
        return math.nan


def _uncertainty_section(summary: dict[str, object], tables: dict[str, list[dict[str, str]]]) -> list[str]:
    cal = summary["calibration"]
    assert isinstance(cal, dict)
    end, mx = cal.get("sigma_at_end_c", {}), cal.get("sigma_max_c", {})
    cov_mc, cov_t = cal.get("coverage_vs_mc", {}), cal.get("coverage_vs_truth", {})
    rows = [
        [name, _g(end.get(k)), _g(mx.get(k)), _g(cov_mc.get(k), 3), _g(cov_t.get(k), 3)]
        for name, k in (
            ("paper", "paper"),
            ("paper without dt²", "paper_without_dt2"),
            ("linear", "linear"),
            ("Monte Carlo", "mc"),
        )
    ]
    out = [
        "## The twin's σ under each propagation rule",
        "",
        *_table([h for h, _ in COLUMN_DOCS["uncertainty-sigma"]], rows),
        *_columns("uncertainty-sigma"),
    ]
    if "ablation.csv" in tables:
        rows = []
        for r in tables["ablation.csv"]:
            rows.append(
                [
                    r["approach"] + (" (sweep)" if r["table"] == "sweep" else ""),
                    _g(_float(r["reliability_limit_c"]), 3),
                    _mean(_float(r["mean_abs_switch_error_c"]), _float(r["ci95_lo"]), _float(r["ci95_hi"])),
                    _ci(_float(r["ci95_lo"]), _float(r["ci95_hi"])),
                    _g(_float(r["syncs_per_run"])),
                    _g(_float(r["coverage_2sigma"]), 3),
                ]
            )
        out += [
            "## Closed loop with each twin, and MDTS-L's limit swept",
            "",
            *_table([h for h, _ in COLUMN_DOCS["uncertainty-ablation"]], rows),
            *_columns("uncertainty-ablation"),
        ]
    findings = summary.get("findings")
    if isinstance(findings, list) and findings:
        out += ["## Findings", "", *(f"- {f}" for f in findings), ""]
    return out


def _tradeoff_section(tables: dict[str, list[dict[str, str]]]) -> list[str]:
    rows = []
    for r in tables["front.csv"]:
        par = "none" if r["parameter"] == "none" else f"{r['parameter']} = {r['value']}"
        rows.append(
            [
                r["semantics"],
                r["approach"],
                par,
                _g(_float(r["syncs_per_hour"])),
                f"{_mean(_float(r['mean_abs_switch_error_c']), _float(r['ci_lo']), _float(r['ci_hi']))} "
                f"{_ci(_float(r['ci_lo']), _float(r['ci_hi']))}",
                f"{_mean(_float(r['rmse_c']), _float(r['rmse_ci_lo']), _float(r['rmse_ci_hi']))} "
                f"{_ci(_float(r['rmse_ci_lo']), _float(r['rmse_ci_hi']))}",
                _g(_float(r["coverage_2sigma"]), 3),
                r["runs"],
            ]
        )
    return [
        "## Communication against accuracy (front.csv)",
        "",
        *_table([h for h, _ in COLUMN_DOCS["tradeoff"]], rows),
        *_columns("tradeoff"),
        "`matched.csv` has every curve interpolated at common sync rates (same columns).",
        "",
    ]


def _replay_section(summary: dict[str, object]) -> list[str]:
    results = summary["results"]
    assert isinstance(results, list)
    n_open = max((len(r.get("openings", [])) for r in results), default=0)
    heads = [
        "approach / detector",
        "threshold",
        *(f"latency opening {k + 1} (s)" for k in range(n_open)),
        "false alarms",
        "false alarms per hour",
        "resets",
    ]
    rows = []
    for r in results:
        lat = [("miss" if o.get("latency_s") is None else f"{o['latency_s']:.1f}") for o in r.get("openings", [])]
        lat += [""] * (n_open - len(lat))
        thr = f"{r.get('threshold_name', '')}={_g(r.get('threshold'))}" + ("" if r.get("setting_clean", True) else " !")
        rows.append(
            [
                f"{r['approach']} / {r['detector']}",
                thr,
                *lat,
                _g(r.get("false_alarms")),
                _g(r.get("false_alarms_per_hour"), 3),
                _g(r.get("resets")),
            ]
        )
    head = [
        f"Recording `{Path(str(summary.get('recording', ''))).name}`, {summary.get('n_samples', '?')} samples, "
        f"preset `{summary.get('preset', '?')}`.",
        "",
    ]
    return ["## Detections on the recording", "", *head, *_table(heads, rows), *_columns("replay")]


def _fixed(x: object, decimals: int) -> str:
    """A number to ``decimals`` decimals (as the study's printed table), – for none."""
    return f"{x:.{decimals}f}" if isinstance(x, int | float) and math.isfinite(x) else "–"


def _realdata_section(summary: dict[str, object]) -> list[str]:
    """The pooled table of a ``reproduce realdata`` folder (``summary.json``'s ``realdata.pooled``)."""
    block = summary["realdata"]
    assert isinstance(block, dict)
    pool = block.get("pooled")
    keys = ("approach", "detector", "events", "detected", "mean_latency_s", "false_alarms_per_h", "resets_per_h")
    if not isinstance(pool, list) or not all(isinstance(r, dict) and all(k in r for k in keys) for r in pool):
        raise TwinbenchError(f"summary.json: realdata.pooled must be a list of objects with {', '.join(keys)}")
    rows = [
        [
            f"{r['approach']}/{r['detector']}",
            f"{r['detected']}/{r['events']}" if r["events"] else "–",
            _fixed(r["mean_latency_s"], 0),
            _fixed(r["false_alarms_per_h"], 2),
            _fixed(r["resets_per_h"], 0),
        ]
        for r in pool
    ]
    names = ", ".join(f"`{n}`" for n in block.get("recordings", []))  # type: ignore[union-attr]
    return [
        "## Every recording, pooled",
        "",
        f"Recordings: {names}. Per recording: `realdata.csv`; paired per recording: `twinbench compare`.",
        "",
        *_table(["approach / detector", "detected", "latency (s)", "false alarms/h", "resets/h"], rows),
        *_columns("realdata"),
    ]


def _plants_section(tables: dict[str, list[dict[str, str]]]) -> list[str]:
    """The cross-plant table, then the other tables of a ``reproduce plants`` folder as they are."""
    rows = [
        [
            r["plant"],
            r["approach"],
            f"{_g(_float(r['mean_abs_switch_error']))} {_ci(_float(r['ci95_lo']), _float(r['ci95_hi']))}",
            _g(_float(r["syncs_per_h"])),
            r.get("coverage_2sigma", "") or "–",
        ]
        for r in tables["plants.csv"]
    ]
    out = [
        "## Every approach on every plant (plants.csv)",
        "",
        *_table(["plant", "approach", "mean |switch error| [95 % CI]", "syncs/h", "coverage ±2σ"], rows),
        *_columns("plants"),
    ]
    for name in ("paired.csv", "faults.csv", "front.csv", "coverage.csv"):
        if tables.get(name):
            cols = list(tables[name][0])
            out += [f"## {name}", "", *_table(cols, [[r[c] or "–" for c in cols] for r in tables[name]]), ""]
    return [*out, *_columns("plants_other")]


def fault_onset(folder: Path) -> float | None:
    """The earliest fault onset (s) of the folder's experiment (``manifest.json``'s resolved
    scenarios' faults, their ``start_s``), None without a fault or a manifest."""
    path = folder / "manifest.json"
    m = read_json(path) if path.is_file() else None
    points = m.get("resolved") if isinstance(m, dict) else None
    starts = []
    for point in points if isinstance(points, list) else []:
        sc = point.get("scenario") if isinstance(point, dict) else None
        faults = sc.get("faults") if isinstance(sc, dict) else None
        for f in faults if isinstance(faults, list) else []:
            if isinstance(f, dict) and isinstance(f.get("start_s"), int | float):
                starts.append(float(f["start_s"]))
    return min(starts) if starts else None


def first_alarm(folder: Path, label: str, run: int = 0) -> float | None:
    """Run ``run``'s first alarm time (s) of ``label`` (``runs.csv``'s ``alarm_time_s``; the first
    seed's row), None without one."""
    path = folder / "runs.csv"
    if not path.is_file():
        return None
    for i, r in enumerate(read_csv_rows(path, ("approach", "detector", "run")), start=2):
        if _label(r) == label and r["run"] == str(run) and r.get("alarm_time_s", ""):
            return cell_number(path, i, "alarm_time_s", r["alarm_time_s"])
    return None


def _only(
    tables: dict[str, list[dict[str, str]]], approaches: tuple[str, ...] | None, folder: Path
) -> dict[str, list[dict[str, str]]]:
    """The rows of ``approaches`` only (``--approaches``; None: all), for the figures; an approach
    the folder's tables do not hold gives a one-line error naming those they do."""
    if approaches is None:
        return tables
    known = [*tables.values()]
    for name in ("detections.csv", "alarms.csv", "realdata.csv"):  # a study's approaches without a redrawn figure
        if (folder / name).is_file():
            known.append(read_csv_rows(folder / name, ("approach",)))
    present = list(dict.fromkeys(r["approach"] for rows in known for r in rows if "approach" in r))
    by = {a.casefold(): a for a in present}
    missing = [a for a in approaches if a.casefold() not in by]
    if missing:
        raise TwinbenchError(
            f"--approaches: {', '.join(missing)} not in {folder} (it has: {', '.join(present) or 'no approach'})"
        )
    keep = {by[a.casefold()] for a in approaches}
    return {name: [r for r in rows if "approach" not in r or r["approach"] in keep] for name, rows in tables.items()}


def _series(folder: Path, tables: dict[str, list[dict[str, str]]], kind: str) -> dict[str, object]:
    """The data each redrawn figure draws, read from the folder's tables."""
    series: dict[str, object] = {}
    if "switch_errors.csv" in tables:
        path = folder / "switch_errors.csv"
        errs: dict[str, list[float]] = {}
        for i, r in enumerate(tables["switch_errors.csv"], start=2):
            errs.setdefault(_label(r), []).append(_num(path, i, "error", r))
        series["switch"] = {k: np.array(v) for k, v in errs.items()}
    if "uncertainty.csv" in tables:
        path = folder / "uncertainty.csv"
        apps = {r["approach"] for r in tables["uncertainty.csv"]}
        twin = next((a for a in ("MDTS", "MDTS-L") if a in apps), None)
        sig: dict[str, list[float]] = {"U′ (reading)": [], "U (twin)": [], "μ (fused)": []}
        for i, r in enumerate(tables["uncertainty.csv"], start=2):
            if r["approach"] == "UAPT" and r["sigma_reading"]:
                sig["U′ (reading)"].append(_num(path, i, "sigma_reading", r))
            if r["approach"] == twin:
                if r["sigma_model"]:
                    sig["U (twin)"].append(_num(path, i, "sigma_model", r))
                if r["sigma_fused"]:
                    sig["μ (fused)"].append(_num(path, i, "sigma_fused", r))
        if any(sig.values()):
            series["uncertainty"] = (twin or "UAPT", {k: np.array(v) for k, v in sig.items()})
    if "trace_run0.csv" in tables:
        path = folder / "trace_run0.csv"
        per: dict[str, list[tuple[int, dict[str, str]]]] = {}
        for i, r in enumerate(tables["trace_run0.csv"], start=2):
            per.setdefault(_label(r), []).append((i, r))
        pick = next(
            (k for a in ("MDTS", "MDTS-L", "KF", "UADT") for k in per if k.split("/", 1)[0] == a), next(iter(per), None)
        )
        if pick is not None:
            cols = ("time_s", "true_t", "perceived_t", "perceived_sigma", "command")
            series["flow"] = (pick, {k: np.array([_num(path, i, k, r) for i, r in per[pick]]) for k in cols})
    if "tradeoff.csv" in tables:
        path = folder / "tradeoff.csv"
        text_cols = ("approach", "detector", "parameter")
        series["tradeoff"] = [
            {k: (None if v == "" else (v if k in text_cols else cell_number(path, i, k, v))) for k, v in r.items()}
            for i, r in enumerate(tables["tradeoff.csv"], start=2)
        ]
    if "front.csv" in tables and kind == "tradeoff":
        path = folder / "front.csv"
        text_cols = ("semantics", "approach", "parameter")
        series["front"] = [
            {k: (v if k in text_cols else _opt(path, i, k, r)) for k, v in r.items()}
            for i, r in enumerate(tables["front.csv"], start=2)
        ]
    return series


def _drawn(
    folder: Path,
    kind: str,
    series: dict[str, object],
    scratch: Path,
    sty: Style,
    q: Quantity,
    approaches: tuple[str, ...] | None,
) -> list[tuple[str, str]]:
    """Every redrawn figure into ``scratch``: (title, path relative to the folder)."""
    from twinbench.output import figures

    made: list[tuple[str, str]] = []
    if "switch" in series:
        made.append(
            (
                f"|Error| at {q.switches} (◆: mean |error| of the tables)",
                "figures/" + figures.switch_error_violins(series["switch"], scratch, style=sty, quantity=q).name,
            )
        )  # type: ignore[arg-type]
    if kind == "run":  # the paired differences, compare's headline, against MDTS (or the first label)
        labels = list(compare.read_runs(folder))
        if approaches is not None:
            keep = {a.casefold() for a in approaches}
            labels = [k for k in labels if figures.approach_of(k).casefold() in keep]
        ref = "MDTS" if "MDTS" in labels else (labels[0] if labels else "")
        res = compare.compare([folder], ref, metrics=["mean_abs_switch_error_c"], labels=labels) if labels else {}
        block = res["mean_abs_switch_error_c"] if "mean_abs_switch_error_c" in res else {}
        if isinstance(block, dict) and any(isinstance(r, dict) and "diff" in r for r in block.values()):
            made.append(
                (
                    f"Paired differences in mean |switch error| against {ref} (95 % CI)",
                    "figures/" + figures.paired_forest(block, ref, scratch, style=sty, quantity=q).name,
                )
            )
    if "uncertainty" in series:
        twin_name, sig_series = series["uncertainty"]  # type: ignore[misc]
        made.append(
            (
                f"Uncertainties U′ (reading), U and μ of {twin_name}",
                "figures/"
                + figures.uncertainty_violins(sig_series, scratch, approach=twin_name, style=sty, quantity=q).name,
            )
        )
    if "flow" in series:
        pick, col = series["flow"]  # type: ignore[misc]
        made.append(
            (
                f"Flow pipe of run 0 ({pick})",
                "figures/"
                + figures.flow_pipe(
                    col["time_s"],
                    col["true_t"],
                    col["perceived_t"],
                    col["perceived_sigma"],
                    col["command"],
                    pick,
                    scratch,
                    style=sty,
                    quantity=q,
                    fault_s=fault_onset(folder),
                    alarm_s=first_alarm(folder, pick),
                ).name,
            )
        )
    if "tradeoff" in series:
        made.append(
            (
                "Detector trade-off (small fault)",
                "figures/" + figures.tradeoff_figure(series["tradeoff"], scratch, style=sty).name,
            )
        )  # type: ignore[arg-type]
    if "front" in series:
        made.append(
            (
                "Communication against accuracy",
                "figures/" + figures.tradeoff_front_figure(series["front"], scratch, style=sty).name,
            )
        )  # type: ignore[arg-type]
    return made


def build(folder: Path, style: str = "screen", approaches: tuple[str, ...] | None = None) -> Path:
    """Write ``figures/`` and ``report.md`` into ``folder``; returns the report path.

    ``approaches``: only these are drawn in the redrawn figures (None: all; one the folder does not
    hold: a one-line error); the tables of ``report.md`` keep every approach.

    ``style``: ``screen`` (PNG and SVG) or ``paper`` (PDF, SVG and PNG for a two-column paper;
    :data:`twinbench.output.figures.PAPER`). Every input is read and checked first; the figures are
    drawn into a hidden scratch folder that replaces ``figures/`` only when all are drawn, and
    ``report.md`` is written last, atomically: a failure leaves the folder as it was.
    """
    from twinbench.output import figures

    if style not in figures.STYLES:
        raise TwinbenchError(f"--style {style!r}: expected one of {', '.join(figures.STYLES)}")
    sty = figures.STYLES[style]
    folder = Path(folder)
    tables, summary = _load(folder)
    kind = kind_of(folder, summary)
    check_replaceable(folder)
    writes.clean_leftovers(folder)  # scratch of a killed earlier report
    series = _series(folder, _only(tables, approaches, folder), kind)
    sections: list[str] = []
    q = compare.quantity_of([folder]) if kind == "run" else compare.INCUBATOR
    if kind == "nominal":
        sections = _nominal_section(summary, q)
    elif kind == "run":
        sections = _run_section(folder, q) + _nominal_section(summary, q)
    elif kind == "failure":
        sections = _failure_section(summary, tables)
    elif kind == "uncertainty":
        sections = _uncertainty_section(summary, tables)
    elif kind == "tradeoff":
        sections = _tradeoff_section(tables)
    elif kind == "replay":
        sections = _replay_section(summary)
    elif kind == "realdata":
        sections = _realdata_section(summary)
    elif kind == "plants":
        sections = _plants_section(tables)

    fig_dir = folder / "figures"
    scratch = writes.scratch_dir(fig_dir)
    made: list[tuple[str, str]] = []
    try:
        made = _drawn(folder, kind, series, scratch, sty, q, approaches)
        if approaches is not None and not made:
            raise TwinbenchError(
                f"--approaches: report redraws no figure of a '{kind}' folder ({folder}); its figures are "
                "the study's own: choose them with the study's --approaches"
            )
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    made += [(title, name) for name, title in STUDY_FIGURES if (folder / name).is_file()]
    made += [
        (f"Plant {p.stem[len('plant_') :]}: error at switches and MDTS ± 2σ", p.name)
        for p in sorted(folder.glob("plant_*.png"))
    ]
    if kind == "plants":
        made += [
            (f"Plant {p.stem[len('fault_') :]}: its first fault, onset and first alarms marked", p.name)
            for p in sorted(folder.glob("fault_*.png"))
        ]
    lines = [
        f"# Results: {folder.name}",
        "",
        f"Kind: `{kind}` (twinbench report; columns explained under each table).",
        "",
    ]
    lines += sections
    lines += ["## Figures", ""]
    if style == "paper":
        lines += ["Redrawn figures are in `figures/` as PDF and SVG (vector, 3.5 in wide, 8 pt) and PNG.", ""]
    for title, png in made:
        lines += [f"### {title}", "", f"![{title}]({png})", ""]
    old = writes.partial_name(folder / "figures.old")
    if fig_dir.exists():
        os.rename(fig_dir, old)  # the figures report itself drew last time (check_replaceable)
        (old / writes.SCRATCH_MARKER).write_text("twinbench scratch folder\n")
    (scratch / FIGURES_MARKER).write_text("figures drawn by twinbench report; it replaces this folder\n")
    writes.commit_dir(scratch, fig_dir)
    shutil.rmtree(old, ignore_errors=True)
    out = folder / "report.md"
    tmp = writes.partial_name(out)
    tmp.write_text("\n".join([*lines, REPORT_MARKER, ""]), encoding="utf-8")
    os.replace(tmp, out)
    return out


REPORT_MARKER = "<!-- written by twinbench report: it replaces this file only while this line is last -->"
"""The last line of every ``report.md`` twinbench writes; a ``report.md`` without it is the user's."""
FIGURES_MARKER = ".twinbench-report"
"""The marker file inside the ``figures/`` folder ``report`` draws; a ``figures/`` without it is the user's."""


def _ours(report_md: Path) -> bool:
    """True if ``report_md`` was written by ``twinbench report``: its last line is
    :data:`REPORT_MARKER`, or (a report of an earlier version, before the marker) its first and third
    lines are ``# Results: NAME`` and ``Kind: `KIND` (twinbench report; ...``."""
    try:
        text = report_md.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    lines = text.splitlines()
    if lines and lines[-1] == REPORT_MARKER:
        return True
    head = [*lines[:3], "", "", ""][:3]
    return head[0].startswith("# Results: ") and head[2].startswith("Kind: `") and "(twinbench report;" in head[2]


def check_replaceable(folder: Path) -> None:
    """Refuse (one line) to build a report into ``folder`` if its ``report.md`` or ``figures/`` is
    not one ``twinbench report`` wrote (:func:`_ours`, :data:`FIGURES_MARKER`): never replace the
    user's files."""
    report_md = folder / "report.md"
    if report_md.is_symlink() or (report_md.exists() and not (report_md.is_file() and _ours(report_md))):
        raise TwinbenchError(
            f"{report_md} exists and was not written by twinbench report; move it away to write a report here"
        )
    fig_dir = folder / "figures"
    if fig_dir.is_symlink() or (fig_dir.exists() and not fig_dir.is_dir()):
        raise TwinbenchError(f"{fig_dir} exists and is not a folder twinbench report drew; move it away")
    if fig_dir.is_dir() and not (fig_dir / FIGURES_MARKER).is_file() and not (report_md.is_file() and _ours(report_md)):
        raise TwinbenchError(
            f"{fig_dir} exists and was not drawn by twinbench report; move it away to write a report here"
        )
