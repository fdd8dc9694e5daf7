"""``twinbench reproduce failure``: the paper's failure experiment (Sec. 5.2), with detectors compared.

The paper breaks the box at 600 s of a 2500 s run (:func:`twinbench.system.faults.reference_fault`) and
shows that MDTS, checking the consistency of its twins, notices and turns the heater off while the
classical PT keeps heating. Here every detector runs on the same faults and seeds:

* the reference fault, 100 runs: latency, misses, temperature and heater energy after the fault;
* 100 fault-free runs: false alarms per hour at each detector's default setting;
* a small fault (G_box × 1.5 at 600 s), where detectors differ;
* trade-off curves: each detector's threshold swept, latency on the small fault against false
  alarms per hour on fault-free runs (one curve per detector).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinbench.analysis import alarms
from twinbench.core import limits
from twinbench.core.errors import TwinbenchError
from twinbench.detectors import base as detectors
from twinbench.detectors.base import Detector
from twinbench.engines import harness
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import APPROACHES, approach
from twinbench.output import progress as console
from twinbench.output import results
from twinbench.studies import base
from twinbench.system import plants
from twinbench.system.faults import Fault, InsulationLoss, first_fault_time, reference_fault
from twinbench.system.scenario import Scenario, paper_scenario

ProgressFn = Callable[[str], None]

DEADLINE_S = 300.0
"""A detection later than this after the fault counts as missed."""


@dataclass(frozen=True)
class Config:
    """One approach with one detector (``none``: the classical system, no detector)."""

    approach: str
    detector: str


def default_configs() -> tuple[Config, ...]:
    """PT without detector; MDTS with every detector; the (batch) Kalman filter with every detector."""
    out = [Config("PT", "none")]
    for d in ("consistency", "consistency-authors", "nis", "cusum"):
        out.append(Config("MDTS", d))
    # BKF: the Kalman filter of baselines/kf.py vectorised over runs, equal to filterpy's to 1e-10
    # (tests/baselines/test_batch_kf.py) and ~30x faster, so 100-run tables take seconds.
    kf = "BKF" if "BKF" in APPROACHES else None
    if kf is not None:
        for d in ("consistency", "nis", "cusum"):
            out.append(Config(kf, d))
    return tuple(out)


def small_fault() -> InsulationLoss:
    """G_box × 1.5 from 600 s: a fault a detector has to work for."""
    return InsulationLoss(start_s=600.0, g_box_factor=1.5)


def run_config(scenario: Scenario, cfg: Config, runs: int, seed: int) -> Trace:
    det = None if cfg.detector == "none" else detectors.detector(cfg.detector)
    return harness.run(scenario, approach(cfg.approach), runs, seed, det)


def run_failure(
    base: Scenario, configs: tuple[Config, ...], runs: int, seed: int, progress: ProgressFn | None = None
) -> tuple[dict[str, object], list[tuple[Trace, float | None, str]], dict[str, Trace]]:
    """Every config on the reference fault, fault-free and the small fault (same seeds)."""
    cases: dict[str, tuple[Fault, ...]] = {"reference": (reference_fault(),), "none": (), "small": (small_fault(),)}
    summary: dict[str, object] = {}
    rows: list[tuple[Trace, float | None, str]] = []
    reference_traces: dict[str, Trace] = {}
    for case, faults in cases.items():
        sc = dataclasses.replace(base, faults=faults)
        block: dict[str, object] = {}
        for cfg in configs:
            if progress is not None:
                progress(f"{case} fault: {cfg.approach} with {cfg.detector}, {runs} runs")
            t0 = time.perf_counter()
            tr = run_config(sc, cfg, runs, seed)
            s = alarms.detection_summary(tr, sc, DEADLINE_S)
            s["wall_time_s"] = round(time.perf_counter() - t0, 3)
            block[f"{cfg.approach}/{cfg.detector}"] = s
            rows.append((tr, first_fault_time(faults), case))
            if case == "reference":
                reference_traces[f"{cfg.approach}/{cfg.detector}"] = tr
        summary[case] = block
    return summary, rows, reference_traces


SWEEPS: dict[str, tuple[str, tuple[float, ...]]] = {
    "consistency": ("r", (0.05, 0.2, 0.4, 0.6, 0.8, 0.9, 0.95)),
    "nis": ("gate", (1.0, 1.5, 2.0, 3.0, 4.0, 6.635)),
    "cusum": ("h", (0.5, 1.0, 2.0, 3.0, 5.0, 8.0)),
}
"""Threshold grids of the trade-off curves (parameter name, values)."""


def swept_detector(kind: str, value: float) -> Detector:
    """Built-in detector ``kind`` at its defaults with its threshold (:data:`SWEEPS`) set to ``value``."""
    d = detectors.detector(kind)
    if not isinstance(d, Detector):
        raise TwinbenchError(f"detector {kind} is a plug-in: the failure study sweeps built-in thresholds only")
    return d.with_threshold(value)


def first_alarms(trace: Trace, det: Detector, sigma_reading: float, lockstep_signals: bool) -> np.ndarray:
    """(n_runs,) tick of ``det``'s first alarm replayed on a detector-free trace, -1: none.

    A latching detector changes nothing in the closed loop before its first alarm, so the loop
    with the detector equals the detector-free one up to that tick and the detector's first alarm
    is found by stepping it over the detector-free trace's signals (reading, model T ± σ,
    innovation variance) — the alarm tick of the run with the detector, exactly: the same
    compiled detector on the same numbers. ``lockstep_signals``: the trace is of the compiled
    paper-semantics kernel, whose detector gets σ_T·σ_T + σ′·σ′ as the innovation variance.
    """
    state = det.init(trace.n_runs)
    first = np.full(trace.n_runs, -1, dtype=np.int64)
    period = float(trace.time_s[1] - trace.time_s[0]) if len(trace.time_s) > 1 else 0.0
    for k in range(trace.time_s.shape[0]):
        sm = trace.sigma_model[:, k]
        inn = sm * sm + sigma_reading * sigma_reading if lockstep_signals else trace.innovation_var[:, k]
        sig = detectors.DetectorSignals(
            tick=k,
            time_s=float(k * period),
            reading=trace.reading[:, k],
            sigma_reading=sigma_reading,
            prior_x=trace.model_t[:, k],
            prior_sigma=sm,
            innovation_var=inn,
        )
        state, alarm = det.step(state, sig)
        first = np.where((first < 0) & alarm, k, first)
    return first


def _sweep_row(
    app: str, kind: str, pname: str, v: float, fa: dict[str, object], ds: dict[str, object], runs: int
) -> dict[str, object]:
    """One row of ``tradeoff.csv``: a threshold's false alarms (``fa``) and detections (``ds``)."""
    return {
        "approach": app,
        "detector": kind,
        "parameter": pname,
        "value": v,
        "false_alarms_per_hour": fa["false_alarms_per_hour"],
        "latency_median_s": ds["latency_median_s"],
        "detected": ds["detected_within_deadline"],
        "missed": ds["missed"],
        "alarms_before_fault": ds["alarms_before_fault"],
        "runs": runs,
    }


def tradeoff(
    base: Scenario, pairs: tuple[tuple[str, str], ...], runs: int, seed: int, progress: ProgressFn | None = None
) -> list[dict[str, object]]:
    """Latency on the small fault vs false alarms per hour, per (approach, detector kind) and threshold.

    Each approach runs once fault-free and once with the small fault, without a detector; every
    threshold's alarms are then replayed on those traces (:func:`first_alarms`), which gives the
    figures of one closed-loop run per threshold (alarm ticks identical, tested) at the cost of one.
    """
    clean = dataclasses.replace(base, faults=())
    faulty = dataclasses.replace(base, faults=(small_fault(),))
    sigma = float(base.sensor.sigma_c)
    free: dict[tuple[str, str], Trace] = {}
    out: list[dict[str, object]] = []
    for app, kind in pairs:
        lockstep_signals = approach(app).code is not None
        pname, grid = SWEEPS[kind]
        for v in grid:
            if progress is not None:
                progress(f"trade-off: {app} {kind} {pname}={v:g}")
            for case, sc in (("clean", clean), ("faulty", faulty)):
                if (app, case) not in free:  # once per approach: the detector-free runs
                    free[(app, case)] = harness.run(sc, approach(app), runs, seed)
            det = swept_detector(kind, v)
            tr_c, tr_f = free[(app, "clean")], free[(app, "faulty")]
            fa = alarms.false_alarm_summary(
                dataclasses.replace(
                    tr_c, alarm_tick=first_alarms(tr_c, det, sigma, lockstep_signals), detector=det.name
                )
            )
            ds = alarms.detection_summary(
                dataclasses.replace(
                    tr_f, alarm_tick=first_alarms(tr_f, det, sigma, lockstep_signals), detector=det.name
                ),
                faulty,
                DEADLINE_S,
            )
            out.append(_sweep_row(app, kind, pname, v, fa, ds, runs))
    return out


def tradeoff_full(base: Scenario, pairs: tuple[tuple[str, str], ...], runs: int, seed: int) -> list[dict[str, object]]:
    """Reference for :func:`tradeoff`: one closed-loop run per threshold with the detector in the loop."""
    clean = dataclasses.replace(base, faults=())
    faulty = dataclasses.replace(base, faults=(small_fault(),))
    out: list[dict[str, object]] = []
    for app, kind in pairs:
        pname, grid = SWEEPS[kind]
        for v in grid:
            det = swept_detector(kind, v)
            fa = alarms.false_alarm_summary(harness.run(clean, approach(app), runs, seed, det))
            ds = alarms.detection_summary(harness.run(faulty, approach(app), runs, seed, det), faulty, DEADLINE_S)
            out.append(_sweep_row(app, kind, pname, v, fa, ds, runs))
    return out


TRADEOFF_COLUMNS = (
    "approach",
    "detector",
    "parameter",
    "value",
    "false_alarms_per_hour",
    "latency_median_s",
    "detected",
    "missed",
    "alarms_before_fault",
    "runs",
)


def tradeoff_csv(rows: list[dict[str, object]]) -> str:
    buf = io.StringIO()
    buf.write(",".join(TRADEOFF_COLUMNS) + "\n")
    for r in rows:
        buf.write(",".join("" if r[c] is None else str(r[c]) for c in TRADEOFF_COLUMNS) + "\n")
    return buf.getvalue()


def table(summary: dict[str, object]) -> str:
    """The printed table: one line per approach/detector and fault case."""
    lines = [
        f"{'fault':<10} {'approach/detector':<26} {'detected':>8} {'missed':>6} {'early':>5} "
        f"{'lat med':>7} {'FA/h':>7} {'maxT':>6} {'E kJ':>7}"
    ]
    lines.append("-" * len(lines[0]))
    for case, block in summary.items():
        if not isinstance(block, dict) or case not in ("reference", "none", "small"):
            continue
        for key, s in block.items():
            if case == "none":
                fa = s["false_alarms_per_hour"]
                lines.append(f"{case:<10} {key:<26} {'':>8} {'':>6} {'':>5} {'':>7} {fa:7.4f}")
                continue
            lat = s["latency_median_s"]
            lines.append(
                f"{case:<10} {key:<26} {s['detected_within_deadline']:>8} {s['missed']:>6} "
                f"{s['alarms_before_fault']:>5} {'-' if lat is None else f'{lat:.0f}':>7} {'':>7} "
                f"{s['max_true_t_after_fault_c']:6.1f} {s['heater_energy_after_fault_kj_mean']:7.1f}"
            )
    return "\n".join(lines)


# --- the `twinbench reproduce failure` subcommand -------------------------------------------------

DESCRIPTION = (
    "Run the paper's failure experiment (box broken at 600 s of 2500 s runs) for PT, MDTS and "
    "the Kalman filter with each detector, plus fault-free runs (false alarms) and a small "
    "fault (G_box x 1.5); sweep each detector's threshold for the trade-off curves. Writes "
    "detections.csv, tradeoff.csv, summary.json, manifest.json and the figures to --out."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``reproduce failure``."""
    base.add_run_options(p, 100, "Monte Carlo runs per case (default 100)")
    p.add_argument(
        "--sweep-runs", type=base.count("--sweep-runs"), default=None, help="runs per trade-off point (default: --runs)"
    )
    p.add_argument("--no-sweep", action="store_true", help="skip the trade-off curves")
    base.add_style(p)
    base.add_no_figures(p)
    base.add_approaches(p, tuple(dict.fromkeys(c.approach for c in default_configs())))
    base.add_quiet(p)


def draw_figures(folder: Path, ref: dict[str, Trace], sweep: list[dict[str, object]], style: str) -> None:
    """The figures of a ``reproduce failure`` folder: the sweep's trade-off (if swept) and run 0 of
    the reference fault under PT and MDTS/consistency (else each approach's first detector)."""
    from twinbench.output import figures  # matplotlib: imported only when the figures are drawn

    if sweep:
        figures.tradeoff_figure(sweep, folder, style=figures.STYLES[style])
    shown = {k: v for k, v in ref.items() if k in ("PT/none", "MDTS/consistency")}
    if not shown:  # --approaches without PT and MDTS: each one's first detector
        firsts: dict[str, str] = {}
        for k in ref:
            firsts.setdefault(k.split("/")[0], k)
        shown = {k: ref[k] for k in firsts.values()}
    figures.failure_figure(shown, 0, 600.0, folder, style=figures.STYLES[style])


def run_command(args: argparse.Namespace, argv: list[str]) -> int:
    """``reproduce failure``: every case and the threshold sweeps, the folder written, the table printed."""
    scenario = paper_scenario(plants.paper())
    out = results.output_dir(args.out, "failure")
    configs = default_configs()
    if args.approaches is not None:  # only these run, are written and drawn
        configs = tuple(c for c in configs if c.approach in args.approaches)
    limits.check(base.closed_loop_work("reproduce failure", scenario, args.runs, 3 * len(configs)))  # type: ignore[arg-type]
    display = console.progress(args.quiet)
    t0 = time.perf_counter()
    summary, rows, ref = run_failure(scenario, configs, args.runs, args.seed, display)
    sweep: list[dict[str, object]] = []
    if not args.no_sweep:
        kf = "BKF" if "BKF" in APPROACHES else None
        pairs = [("MDTS", "consistency"), ("MDTS", "nis"), ("MDTS", "cusum")]
        if kf is not None:
            pairs += [(kf, "consistency"), (kf, "nis"), (kf, "cusum")]
        pairs = [pr for pr in pairs if args.approaches is None or pr[0] in args.approaches]
        sweep = tradeoff(scenario, tuple(pairs), args.sweep_runs or args.runs, args.seed, display)
        summary["tradeoff"] = sweep
    console.done(display)
    protocol = {
        "scenario": scenario,
        "configs": configs,
        "runs": args.runs,
        "seed": args.seed,
        "deadline_s": DEADLINE_S,
    }
    with results.atomic_dir(out) as tmp:
        results.write_text(
            tmp,
            "detections.csv",
            alarms.detections_csv([(t, f) for t, f, _ in rows], ("case",), [(c,) for *_, c in rows]),
        )
        if sweep:
            results.write_text(tmp, "tradeoff.csv", tradeoff_csv(sweep))
        style = base.figure_style(args)
        if style is not None:
            draw_figures(tmp, ref, sweep, style)
        results.write_text(tmp, "summary.json", results.dumps(summary))
        results.write_manifest(tmp, protocol, args.seed, ["twinbench", *argv])
    print(table(summary))
    print(base.closing_line(f"{args.runs} runs per case, seed {args.seed}", t0, out))
    return 0


def study() -> base.Study:
    """The paper's failure experiment (Sec. 5.2) with the detectors compared."""
    return base.builtin("failure", DESCRIPTION, add_arguments, run_command)
