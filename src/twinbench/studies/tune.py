"""``twinbench tune``: the Kalman baselines' noise and the detectors' thresholds chosen on training
seeds, then scored on evaluation seeds (issue 26, item 5).

Closed loop, the paper preset (:func:`twinbench.system.scenario.paper_scenario`). Two stages:

1. **Noise** of each Kalman approach (KF, BKF, EKF, UKF, BUKF): ``q_scale`` × ``r_scale`` on a grid
   (:class:`twinbench.baselines.model.KFConfig`: Q = q_scale (Q_param + Q_model), R = r_scale
   σ_reading²). Objective (default ``switch-error``): the mean |switch error| over every heater
   switch of the training runs, the quantity the paper study compares the approaches by; a
   consistent filter (NIS ≈ 1) need not be the accurate one, and the controller is driven by the
   estimate. ``--objective nis`` minimises |mean NIS − 1| instead. Both are reported at every point.
2. **Thresholds** of each detector (NIS gate, CUSUM h) watching each tuned approach: the smallest
   threshold whose false alarms per hour on the fault-free training runs are ≤
   ``--max-false-alarms-per-h`` (false alarms per hour as in ``reproduce failure``:
   :func:`twinbench.analysis.alarms.false_alarm_summary`, runs with an alarm over hours monitored
   until the alarm). A detector's alarms are replayed on the detector-free trace
   (:func:`twinbench.studies.failure.first_alarms`, exact for a latching detector).

**Grid edges.** A noise choice is tuned only if it is interior in every scale with more than one
value; a threshold only if the next smaller grid value fails the target (the choice is bracketed).
An edge is an error (exit 2) unless ``--extend-grid``: the grid is then extended geometrically (the
ratio of its two outermost values on that side) past the edge, at most :data:`MAX_EXTENSIONS`
times per side, until the choice is inside.

**Seeds.** Training runs 0 .. train_runs − 1 of the training entropy, evaluation runs
0 .. runs − 1 of ``--seed``. The training entropy defaults to the first 32-bit word of
``SeedSequence(seed).spawn(1)[0]`` — a child stream, never the evaluation seed (equal seeds are an
error). Every run's numbers depend on (entropy, run) only (:func:`twinbench.engines.harness.run_stream`).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinbench.analysis import alarms, metrics
from twinbench.core import limits
from twinbench.core.errors import TwinbenchError
from twinbench.detectors import base as detectors
from twinbench.detectors.base import Detector
from twinbench.engines import harness
from twinbench.engines.harness import Trace
from twinbench.estimators import approaches as approaches_mod
from twinbench.estimators.approaches import Approach
from twinbench.output import progress as console
from twinbench.output import results
from twinbench.studies import base
from twinbench.studies.failure import DEADLINE_S, first_alarms, small_fault
from twinbench.studies.paper import bootstrap_rng
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario

ProgressFn = Callable[[str], None]

OBJECTIVES = ("switch-error", "nis")
Q_SCALES: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
R_SCALES: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
THRESHOLDS: dict[str, tuple[str, tuple[float, ...]]] = {
    "nis": ("gate", (1.0, 1.5, 2.25, 3.375, 5.0625, 7.59375, 11.390625, 17.0859375)),
    "cusum": ("h", (1.0, 1.5, 2.25, 3.375, 5.0625, 7.59375, 11.390625, 17.0859375)),
}
"""Default threshold grids (geometric, ratio 1.5) of the tunable detectors."""
MAX_EXTENSIONS = 8
"""Extensions of a grid past one edge before the edge is an error even with ``--extend-grid``."""

CSV_COLUMNS = (
    "stage",
    "approach",
    "detector",
    "parameter",
    "setting",
    "q_scale",
    "r_scale",
    "threshold",
    "set",
    "seed_entropy",
    "runs",
    "mean_abs_switch_error_c",
    "nis_mean",
    "objective",
    "false_alarms_per_hour",
    "chosen",
)


@dataclass(frozen=True)
class TuneProtocol:
    """What ``twinbench tune`` runs (written to ``manifest.json``)."""

    scenario: Scenario
    approaches: tuple[str, ...]
    detectors: tuple[str, ...]
    runs: int
    train_runs: int
    seed: int
    train_seed: int
    objective: str = "switch-error"
    q_scales: tuple[float, ...] = Q_SCALES
    r_scales: tuple[float, ...] = R_SCALES
    thresholds: tuple[tuple[str, tuple[float, ...]], ...] = ()
    max_false_alarms_per_h: float = 1.0
    extend_grid: bool = False

    def __post_init__(self) -> None:
        if self.train_seed == self.seed:
            raise TwinbenchError(f"--train-seed {self.train_seed} equals --seed: training and evaluation must differ")
        if self.objective not in OBJECTIVES:
            raise TwinbenchError(f"--objective {self.objective!r}: expected one of {', '.join(OBJECTIVES)}")

    def grid(self, detector: str) -> tuple[float, ...]:
        given = dict(self.thresholds)
        return given[detector] if detector in given else THRESHOLDS[detector][1]


def training_seed(seed: int) -> int:
    """The default training entropy: the first word of ``SeedSequence(seed).spawn(1)[0]``."""
    child = np.random.SeedSequence(seed).spawn(1)[0]
    value = int(child.generate_state(1)[0])
    return value if value != seed else value + 1


# --- stage 1: noise ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class NoisePoint:
    """One (q_scale, r_scale) of one approach on one set of runs."""

    approach: str
    q_scale: float
    r_scale: float
    mean_abs_switch_error_c: float
    nis_mean: float

    def objective(self, which: str) -> float:
        v = self.mean_abs_switch_error_c if which == "switch-error" else abs(self.nis_mean - 1.0)
        return v if math.isfinite(v) else math.inf


def with_noise(a: Approach, q: float, r: float) -> Approach:
    """``a`` with its Q / R scales (no parameters at all for 1, 1: the registered approach)."""
    return a if (q, r) == (1.0, 1.0) else a.with_params((("q_scale", q), ("r_scale", r)), "tune")


def mean_abs_switch_error(trace: Trace) -> float:
    se = metrics.switch_errors(trace)
    return float(np.mean(np.abs(se.error))) if se.error.size else math.nan


def nis_mean(trace: Trace) -> float:
    c = metrics.nis(trace)
    return math.nan if c is None else float(c.mean)


def noise_point(sc: Scenario, a: Approach, q: float, r: float, runs: int, entropy: int) -> NoisePoint:
    tr = harness.run(sc, with_noise(a, q, r), runs, entropy)
    return NoisePoint(a.name, q, r, mean_abs_switch_error(tr), nis_mean(tr))


def extended(grid: tuple[float, ...], low: bool) -> tuple[float, ...]:
    """``grid`` with one more value past its low (or high) end, geometrically (a one-value grid: ×/÷ 2)."""
    if low:
        ratio = grid[1] / grid[0] if len(grid) > 1 else 2.0
        return (grid[0] / ratio, *grid)
    ratio = grid[-1] / grid[-2] if len(grid) > 1 else 2.0
    return (*grid, grid[-1] * ratio)


def _edge(grid: tuple[float, ...], value: float) -> str | None:
    """'low' / 'high' if ``value`` is at that end of a grid of several values, else None."""
    if len(grid) < 2:
        return None
    return "low" if value == grid[0] else ("high" if value == grid[-1] else None)


def tune_noise(
    protocol: TuneProtocol, a: Approach, progress: ProgressFn | None = None
) -> tuple[NoisePoint, list[NoisePoint], tuple[tuple[float, ...], tuple[float, ...]]]:
    """The chosen point, every evaluated point, and the final grids of approach ``a`` (see the module
    docstring: grid edges)."""
    qs, rs = protocol.q_scales, protocol.r_scales
    done: dict[tuple[float, float], NoisePoint] = {}
    extensions = {"q low": 0, "q high": 0, "r low": 0, "r high": 0}
    while True:
        for q in qs:
            for r in rs:
                if (q, r) not in done:
                    if progress is not None:
                        progress(f"{a.name}: q_scale {q:g}, r_scale {r:g}, {protocol.train_runs} training runs")
                    done[(q, r)] = noise_point(protocol.scenario, a, q, r, protocol.train_runs, protocol.train_seed)
        grid_points = [done[(q, r)] for q in qs for r in rs]
        best = min(grid_points, key=lambda p: p.objective(protocol.objective))
        edges = [(k, e) for k, g, v in (("q", qs, best.q_scale), ("r", rs, best.r_scale)) if (e := _edge(g, v))]
        if not edges:
            return best, list(done.values()), (qs, rs)
        k, side = edges[0]
        what = f"{a.name}: {protocol.objective} minimum at {k}_scale = {best.q_scale if k == 'q' else best.r_scale:g}"
        if not protocol.extend_grid:
            raise TwinbenchError(f"{what}, the {side} edge of its grid: not tuned (widen the grid or --extend-grid)")
        extensions[f"{k} {side}"] += 1
        if extensions[f"{k} {side}"] > MAX_EXTENSIONS:
            raise TwinbenchError(f"{what}, still the {side} edge after {MAX_EXTENSIONS} extensions: not tuned")
        if k == "q":
            qs = extended(qs, side == "low")
        else:
            rs = extended(rs, side == "low")


# --- stage 2: thresholds -----------------------------------------------------------------------------


def detector_at(kind: str, value: float) -> Detector:
    d = detectors.detector(kind)
    assert isinstance(d, Detector)
    return d.with_threshold(value)


def false_alarms_per_h(clean: Trace, det: Detector, sigma: float) -> float:
    tr = dataclasses.replace(clean, alarm_tick=first_alarms(clean, det, sigma, False), detector=det.name)
    v = alarms.false_alarm_summary(tr)["false_alarms_per_hour"]
    return math.inf if v is None else float(v)  # type: ignore[arg-type]


def tune_threshold(
    protocol: TuneProtocol, clean: Trace, kind: str
) -> tuple[float, dict[float, float], tuple[float, ...]]:
    """The smallest threshold with false alarms per hour ≤ the target on ``clean`` (training runs),
    every evaluated threshold's false alarms per hour, and the final grid."""
    grid = tuple(sorted(protocol.grid(kind)))
    sigma = float(protocol.scenario.sensor.sigma_c)
    fa: dict[float, float] = {}
    ext = {"low": 0, "high": 0}
    target = protocol.max_false_alarms_per_h
    while True:
        for v in grid:
            if v not in fa:
                fa[v] = false_alarms_per_h(clean, detector_at(kind, v), sigma)
        passing = [v for v in grid if fa[v] <= target]
        side = "high" if not passing else ("low" if passing[0] == grid[0] else None)
        if side is None:
            return passing[0], fa, grid
        pname = THRESHOLDS[kind][0]
        what = (
            f"{clean.approach}/{kind}: no {pname} on the grid keeps false alarms <= {target:g}/h"
            if side == "high"
            else f"{clean.approach}/{kind}: the smallest {pname} {grid[0]:g} already keeps false alarms <= {target:g}/h"
        )
        if not protocol.extend_grid:
            raise TwinbenchError(f"{what}, the {side} edge of its grid: not tuned (widen the grid or --extend-grid)")
        ext[side] += 1
        if ext[side] > MAX_EXTENSIONS:
            raise TwinbenchError(f"{what}, after {MAX_EXTENSIONS} extensions: not tuned")
        grid = extended(grid, side == "low")


# --- evaluation ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Tuned:
    """The choice for one approach: its noise point and its detectors' thresholds."""

    approach: str
    noise: NoisePoint
    thresholds: tuple[tuple[str, float], ...]


def _ci_row(trace: Trace, seed: int) -> tuple[float, float, float]:
    se = metrics.switch_errors(trace)
    return metrics.bootstrap_mean_ci(np.abs(se.error), se.run, bootstrap_rng(seed))


def _detection(faulty: Trace, det: Detector, sc: Scenario) -> dict[str, object]:
    tr = dataclasses.replace(
        faulty, alarm_tick=first_alarms(faulty, det, float(sc.sensor.sigma_c), False), detector=det.name
    )
    return alarms.detection_summary(tr, sc, DEADLINE_S)


def evaluate(protocol: TuneProtocol, a: Approach, tuned: Tuned, progress: ProgressFn | None) -> list[dict[str, object]]:
    """Default against tuned on the evaluation seeds: switch error (95 % CI), NIS, the paired
    difference; per detector false alarms per hour (fault-free) and detection of the small fault."""
    sc, runs, seed = protocol.scenario, protocol.runs, protocol.seed
    faulty_sc = dataclasses.replace(sc, faults=(small_fault(),)) if tuned.thresholds else sc
    rows: list[dict[str, object]] = []
    traces: dict[str, tuple[Trace, Trace]] = {}
    for setting, (q, r) in (("default", (1.0, 1.0)), ("tuned", (tuned.noise.q_scale, tuned.noise.r_scale))):
        if progress is not None:
            progress(f"evaluating {a.name} ({setting}): {runs} evaluation runs, fault-free and faulty")
        ap = with_noise(a, q, r)
        clean = harness.run(sc, ap, runs, seed)
        traces[setting] = (clean, harness.run(faulty_sc, ap, runs, seed) if tuned.thresholds else clean)
        mean, lo, hi = _ci_row(clean, seed)
        rows.append(
            {"approach": a.name, "detector": "", "setting": setting, "q_scale": q, "r_scale": r, "threshold": None,
             "mean_abs_switch_error_c": mean, "ci_lo": lo, "ci_hi": hi, "nis_mean": nis_mean(clean)}
        )  # fmt: skip
    d, dlo, dhi = metrics.paired_difference(traces["tuned"][0], traces["default"][0], bootstrap_rng(seed))
    rows[-1].update({"paired_diff_c": d, "paired_ci_lo": dlo, "paired_ci_hi": dhi})
    sigma = float(sc.sensor.sigma_c)
    for kind, thr in tuned.thresholds:
        default = detector_at(kind, detectors.detector(kind).threshold)  # type: ignore[union-attr]
        for setting, det in (("default", default), ("tuned", detector_at(kind, thr))):
            clean, faulty = traces[setting]
            ds = _detection(faulty, det, faulty_sc)
            rows.append(
                {"approach": a.name, "detector": kind, "setting": setting, "q_scale": rows[0 if setting == "default" else 1]["q_scale"],
                 "r_scale": rows[0 if setting == "default" else 1]["r_scale"], "threshold": det.threshold,
                 "false_alarms_per_hour": false_alarms_per_h(clean, det, sigma),
                 "detected": ds["detected_within_deadline"], "alarms_before_fault": ds["alarms_before_fault"],
                 "latency_median_s": ds["latency_median_s"]}
            )  # fmt: skip
    return rows


# --- the whole tuning ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    tuned: tuple[Tuned, ...]
    csv_rows: tuple[dict[str, object], ...]
    eval_rows: tuple[dict[str, object], ...]
    grids: dict[str, object]


def run_tune(protocol: TuneProtocol, progress: ProgressFn | None = None) -> Outcome:
    """Stage 1 and 2 on the training seeds for every approach, then the evaluation."""
    csv_rows: list[dict[str, object]] = []
    eval_rows: list[dict[str, object]] = []
    tuned: list[Tuned] = []
    grids: dict[str, object] = {}
    train = {"set": "train", "seed_entropy": protocol.train_seed, "runs": protocol.train_runs}
    for name in protocol.approaches:
        a = approaches_mod.approach(name, "--approaches")
        best, points, (qs, rs) = tune_noise(protocol, a, progress)
        grids[a.name] = {"q_scale": list(qs), "r_scale": list(rs)}
        for p in points:
            csv_rows.append(
                {"stage": "noise", "approach": a.name, "detector": "", "parameter": "q_scale r_scale", "setting": "grid",
                 "q_scale": p.q_scale, "r_scale": p.r_scale, **train,
                 "mean_abs_switch_error_c": p.mean_abs_switch_error_c, "nis_mean": p.nis_mean,
                 "objective": p.objective(protocol.objective), "chosen": p == best}
            )  # fmt: skip
        thresholds: list[tuple[str, float]] = []
        if protocol.detectors:
            clean = harness.run(
                protocol.scenario, with_noise(a, best.q_scale, best.r_scale), protocol.train_runs, protocol.train_seed
            )
            for kind in protocol.detectors:
                if progress is not None:
                    progress(f"{a.name}/{kind}: thresholds on {protocol.train_runs} fault-free training runs")
                thr, fa, grid = tune_threshold(protocol, clean, kind)
                grids[f"{a.name}/{kind}"] = {THRESHOLDS[kind][0]: list(grid)}
                thresholds.append((kind, thr))
                for v in grid:
                    csv_rows.append(
                        {"stage": "threshold", "approach": a.name, "detector": kind, "parameter": THRESHOLDS[kind][0], "setting": "grid",
                         "q_scale": best.q_scale, "r_scale": best.r_scale, "threshold": v, **train,
                         "false_alarms_per_hour": fa[v], "objective": fa[v], "chosen": v == thr}
                    )  # fmt: skip
        t = Tuned(a.name, best, tuple(thresholds))
        tuned.append(t)
        rows = evaluate(protocol, a, t, progress)
        eval_rows += rows
        for r in rows:
            csv_rows.append(
                {"stage": "noise" if not r["detector"] else "threshold", "approach": a.name, "detector": r["detector"],
                 "parameter": "q_scale r_scale" if not r["detector"] else THRESHOLDS[str(r["detector"])][0],
                "setting": r["setting"], "q_scale": r["q_scale"], "r_scale": r["r_scale"],
                 "threshold": r["threshold"], "set": "eval", "seed_entropy": protocol.seed, "runs": protocol.runs,
                 "mean_abs_switch_error_c": r.get("mean_abs_switch_error_c"), "nis_mean": r.get("nis_mean"),
                 "false_alarms_per_hour": r.get("false_alarms_per_hour"), "chosen": r["setting"] == "tuned"}
            )  # fmt: skip
    return Outcome(tuple(tuned), tuple(csv_rows), tuple(eval_rows), grids)


# --- files and tables ---------------------------------------------------------------------------------


def _cell(v: object) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if math.isnan(v) else ("inf" if math.isinf(v) else f"{v:.6g}")
    return str(v)


def tuning_csv(rows: tuple[dict[str, object], ...]) -> str:
    buf = io.StringIO()
    buf.write(",".join(CSV_COLUMNS) + "\n")
    for r in rows:
        buf.write(",".join(_cell(r.get(c)) for c in CSV_COLUMNS) + "\n")
    return buf.getvalue()


def objective_text(protocol: TuneProtocol) -> str:
    noise = (
        "mean |switch error| over every heater switch of the training runs"
        if protocol.objective == "switch-error"
        else "|mean NIS - 1| over the training runs"
    )
    return (
        f"noise: minimise {noise} (grid q_scale x r_scale, an interior minimum); thresholds: the smallest with "
        f"false alarms per hour <= {protocol.max_false_alarms_per_h:g} on the fault-free training runs"
    )


def tuned_toml(protocol: TuneProtocol, outcome: Outcome) -> str:
    """``[approach_params.NAME]`` blocks an experiment file takes as they are, and the thresholds."""
    lines = [
        "# twinbench tune: closed loop, paper preset, "
        f"{protocol.scenario.duration_s:g} s runs; training runs 0..{protocol.train_runs - 1} of seed entropy "
        f"{protocol.train_seed}, evaluation runs 0..{protocol.runs - 1} of seed {protocol.seed}",
        f"# objective: {objective_text(protocol)}",
        "# [approach_params.NAME]: paste into an experiment file (twinbench run) to use the tuned noise.",
        "",
    ]
    for t in outcome.tuned:
        fixed = [k for k, g in (("q_scale", protocol.q_scales), ("r_scale", protocol.r_scales)) if len(g) == 1]
        if fixed:
            lines.append(f"# {t.approach}: {', '.join(fixed)} fixed (a one-value grid), not tuned")
        lines += [
            f"[approach_params.{t.approach}]",
            f"q_scale = {t.noise.q_scale!r}",
            f"r_scale = {t.noise.r_scale!r}",
            "",
        ]
    if any(t.thresholds for t in outcome.tuned):
        lines.append("# detector thresholds (not read by experiment files; twinbench.detectors.base, with_threshold)")
        for t in outcome.tuned:
            for kind, thr in t.thresholds:
                lines += [f'[thresholds."{t.approach}".{kind}]', f"{THRESHOLDS[kind][0]} = {thr!r}", ""]
    return "\n".join(lines)


def _f(v: object, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def table(protocol: TuneProtocol, rows: tuple[dict[str, object], ...]) -> str:
    """Default against tuned on the evaluation seeds."""
    out = [
        f"evaluation: runs 0..{protocol.runs - 1} of seed {protocol.seed} (training: {protocol.train_runs} runs of "
        f"seed entropy {protocol.train_seed}); {protocol.scenario.duration_s:g} s, paper preset",
        f"{'approach':<8} {'detector':<8} {'setting':<8} {'q_scale':>8} {'r_scale':>8} {'thresh':>8} "
        f"{'|sw err| C [95% CI]':>26} {'NIS':>6} {'FA/h':>7} {'detected':>9} {'lat med s':>9}",
    ]
    for r in rows:
        ci = f"{_f(r['mean_abs_switch_error_c'])} [{_f(r['ci_lo'])}, {_f(r['ci_hi'])}]" if "ci_lo" in r else ""
        det = f"{r['detected']}/{protocol.runs}" if "detected" in r else ""
        out.append(
            f"{r['approach']:<8} {r['detector'] or '-':<8} {r['setting']:<8} {_f(r['q_scale'], 3):>8} "
            f"{_f(r['r_scale'], 3):>8} {_f(r['threshold'], 3):>8} {ci:>26} {_f(r.get('nis_mean'), 2):>6} "
            f"{_f(r.get('false_alarms_per_hour'), 2):>7} {det:>9} {_f(r.get('latency_median_s'), 0):>9}"
        )
        if "paired_diff_c" in r:
            out.append(
                f"{'':<26} tuned - default (paired, runs): {r['paired_diff_c']:+.4f} C "
                f"[{r['paired_ci_lo']:+.4f}, {r['paired_ci_hi']:+.4f}]"
            )
    return "\n".join(out)


def write_folder(out: Path, protocol: TuneProtocol, outcome: Outcome, command: list[str]) -> None:
    """tuned.toml, tuning.csv, summary.json and manifest.json, atomically."""
    man = results.manifest(protocol, protocol.seed, command)
    man["training"] = {
        "seed_entropy": protocol.train_seed,
        "runs": list(range(protocol.train_runs)),
        "derived": "SeedSequence(seed).spawn(1)[0] first word"
        if protocol.train_seed == training_seed(protocol.seed)
        else "--train-seed",
    }
    man["evaluation"] = {"seed_entropy": protocol.seed, "runs": list(range(protocol.runs))}
    man["objective"] = objective_text(protocol)
    man["grids"] = outcome.grids
    summary = {
        "objective": objective_text(protocol),
        "tuned": [
            {"approach": t.approach, "q_scale": t.noise.q_scale, "r_scale": t.noise.r_scale,
             "train_mean_abs_switch_error_c": t.noise.mean_abs_switch_error_c, "train_nis_mean": t.noise.nis_mean,
             "thresholds": dict(t.thresholds)}
            for t in outcome.tuned
        ],
        "evaluation": list(outcome.eval_rows),
    }  # fmt: skip
    with results.atomic_dir(Path(out)) as tmp:
        results.write_text(tmp, "tuned.toml", tuned_toml(protocol, outcome))
        results.write_text(tmp, "tuning.csv", tuning_csv(outcome.csv_rows))
        results.write_text(tmp, "summary.json", results.dumps(summary))
        results.write_text(tmp, "manifest.json", results.dumps(man))


# --- the command --------------------------------------------------------------------------------------

DESCRIPTION = (
    "Choose the Kalman baselines' noise (q_scale, r_scale: Q and R multiplied) by the mean |switch error| "
    "(or NIS closest to 1) on training seeds, then each detector's threshold as the smallest with false alarms "
    "per hour <= --max-false-alarms-per-h on fault-free training runs; evaluate default against tuned on the "
    "evaluation seeds (closed loop, paper preset). A choice at a grid edge is an error unless --extend-grid. "
    "Writes tuned.toml ([approach_params.NAME] blocks), tuning.csv, summary.json and manifest.json to --out."
)


def _scales(option: str) -> Callable[[str], tuple[float, ...]]:
    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(t) for t in text.split(",") if t.strip())
        except ValueError:
            vals = ()
        if not vals or not all(0 < v < math.inf for v in vals):
            raise argparse.ArgumentTypeError(f"{option}: expected comma-separated numbers > 0, got {text!r}")
        if len(set(vals)) != len(vals):
            raise argparse.ArgumentTypeError(f"{option}: a value listed twice in {text!r}")
        return tuple(sorted(vals))

    return parse


def _rate(text: str) -> float:
    return base.number(text, "a number >= 0", lambda v: 0 <= v < math.inf, "a number >= 0")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``twinbench tune``."""
    p.add_argument(
        "--approaches",
        default="KF,UKF",
        help="comma-separated Kalman approaches: KF, BKF, EKF, UKF, BUKF (default KF,UKF)",
    )
    p.add_argument(
        "--detectors", default="nis,cusum", help="comma-separated: nis, cusum, or 'none' (default nis,cusum)"
    )
    p.add_argument("--runs", type=base.runs, default=20, help="evaluation runs (default 20)")
    p.add_argument("--train-runs", type=base.count("--train-runs"), default=20, help="training runs (default 20)")
    base.add_seed(p, "evaluation seed (default 0)")
    p.add_argument("--train-seed", type=base.whole("--train-seed", 0), default=None,
                   help="training seed entropy (default: a SeedSequence child of --seed; never equal to it)")  # fmt: skip
    base.add_duration(p, "seconds per run (default: the preset's, 2500)")
    p.add_argument(
        "--objective", choices=OBJECTIVES, default="switch-error", help="noise objective (default switch-error)"
    )
    p.add_argument(
        "--q-scales", type=_scales("--q-scales"), default=Q_SCALES, help="grid of q_scale (default 0.25,0.5,1,2,4)"
    )
    p.add_argument(
        "--r-scales", type=_scales("--r-scales"), default=R_SCALES, help="grid of r_scale (default 0.25,0.5,1,2,4)"
    )
    p.add_argument(
        "--gates", type=_scales("--gates"), default=None, help="grid of the NIS gate (default 1 .. 17, ratio 1.5)"
    )
    p.add_argument(
        "--cusum-h", type=_scales("--cusum-h"), default=None, help="grid of CUSUM h (default 1 .. 17, ratio 1.5)"
    )
    p.add_argument("--max-false-alarms-per-h", type=_rate, default=1.0,
                   help="target false alarms per hour on fault-free training runs (default 1.0)")  # fmt: skip
    p.add_argument("--extend-grid", action="store_true",
                   help=f"extend a grid geometrically past an edge choice (at most {MAX_EXTENSIONS} times per side)")  # fmt: skip
    base.add_out(p)
    base.add_quiet(p)


def parse_names(approaches: str, dets: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The approach and detector names, checked: Kalman approaches that take q_scale / r_scale,
    the tunable built-in detectors."""
    names: list[str] = []
    for a in approaches_mod.parse_approaches(approaches):
        if not approaches_mod.builtin_params(a) or not a.builtin:
            raise TwinbenchError(
                f"--approaches: {a.name} has no noise scales to tune (tunable: {', '.join(sorted(approaches_mod.NOISE_SCALED))})"
            )
        names.append(a.name)
    kinds = [t.strip().lower() for t in dets.split(",") if t.strip()]
    if kinds == ["none"]:
        return tuple(names), ()
    if not kinds:
        raise TwinbenchError("--detectors is empty (use 'none' for no detector)")
    for k in kinds:
        if k not in THRESHOLDS:
            raise TwinbenchError(f"--detectors: {k!r} is not tunable here (tunable: {', '.join(THRESHOLDS)}, or none)")
    if len(set(kinds)) != len(kinds):
        raise TwinbenchError("--detectors: a detector listed twice")
    return tuple(names), tuple(kinds)


def chosen_line(protocol: TuneProtocol, t: Tuned) -> str:
    """One line per approach: each scale tuned (interior of its grid) or fixed (a one-value grid)."""
    scales = [
        f"{name} = {v:g} ({'fixed' if len(grid) == 1 else 'tuned'})"
        for name, v, grid in (
            ("q_scale", t.noise.q_scale, protocol.q_scales),
            ("r_scale", t.noise.r_scale, protocol.r_scales),
        )
    ]
    thr = "".join(f"; {k} {THRESHOLDS[k][0]} = {v:g} (tuned)" for k, v in t.thresholds)
    return (
        f"{t.approach}: {', '.join(scales)}; training |switch error| {t.noise.mean_abs_switch_error_c:.4f} C, "
        f"NIS {t.noise.nis_mean:.2f}{thr}"
    )


def run_command(args: argparse.Namespace, argv: list[str]) -> int:
    """``twinbench tune``: tune on training seeds, evaluate, write the folder, print the table."""
    names, kinds = parse_names(args.approaches, args.detectors)
    scenario = paper_scenario(plants.paper(), args.duration)
    fault_s = small_fault().start_s
    if kinds and not scenario.duration_s > fault_s + DEADLINE_S:
        raise TwinbenchError(
            f"--duration {scenario.duration_s:g}: the detectors are scored on a fault at {fault_s:g} s with a "
            f"{DEADLINE_S:g} s deadline, so runs need more than {fault_s + DEADLINE_S:g} s (or --detectors none)"
        )
    thresholds = tuple((k, g) for k, g in (("nis", args.gates), ("cusum", args.cusum_h)) if g is not None)
    protocol = TuneProtocol(
        scenario=scenario, approaches=names, detectors=kinds, runs=args.runs, train_runs=args.train_runs,
        seed=args.seed, train_seed=training_seed(args.seed) if args.train_seed is None else args.train_seed,
        objective=args.objective, q_scales=args.q_scales, r_scales=args.r_scales, thresholds=thresholds,
        max_false_alarms_per_h=args.max_false_alarms_per_h, extend_grid=args.extend_grid,
    )  # fmt: skip
    out = results.output_dir(args.out, "tune")
    series = len(names) * (len(args.q_scales) * len(args.r_scales) + 1)
    limits.check(base.closed_loop_work("tune", scenario, max(args.runs, args.train_runs), series))  # type: ignore[arg-type]
    display = console.progress(args.quiet)
    t0 = time.perf_counter()
    outcome = run_tune(protocol, display)
    console.done(display)
    write_folder(out, protocol, outcome, ["twinbench", *argv])
    print(f"objective: {objective_text(protocol)}")
    for t in outcome.tuned:
        print(chosen_line(protocol, t))
    print("\n" + table(protocol, outcome.eval_rows))
    print(f"\n{time.perf_counter() - t0:.1f} s wall; results in {out}")
    return 0
