"""``twinbench reproduce uncertainty``: is the twin's σ trustworthy, and what changes if it is?

Calibration (open loop). One heater schedule for everything: the command sequence of the
closed-loop paper UADT (which never reads the plant, so it is the same in every run), held over
each control period (the final partial period up to the duration included). Under it:

* ``paper``: the lock-step twin's σ_T (UReal root-sum-square, Euler 1 ms, + h² per step), with
  and without the authors' h² term, by the kernel's own step function
  (:func:`twinbench.engines.lockstep.twin_step_paper`); the paper schedule lags ours by the kernel's one
  solver step (its tick-n state has n·Δ/h + 1 steps, 1 ms), negligible here;
* ``linear``: :mod:`twinbench.estimators.linear_twin` (exact ZOH, first order in the parameters);
* ``mc``: :mod:`twinbench.engines.montecarlo` (exact ZOH, nothing linearised), the ground truth;
* ``truth``: the true plant (preset ``truth``, Euler at the solver step) under the same schedule.

Coverage of ±2σ of a rule: per time, the fraction of MC samples within (rule mean ± 2 σ_rule),
then averaged over time (0.954 if the rule is right and the spread Gaussian); and the fraction of
times at which the truth lies within the rule's mean ± 2σ.

Ablation (closed loop): the paper's comparison with the linear twin in place of the paper's
(UADT-L, MDTS-L), next to the paper-semantics approaches and the KF, same seeds; then MDTS-L's
reliability limit swept.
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
from numba import njit

from twinbench.analysis import metrics, solver_error
from twinbench.core import limits
from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness, lockstep, montecarlo
from twinbench.engines.harness import Trace
from twinbench.estimators import linear_twin as lt
from twinbench.estimators.approaches import APPROACHES
from twinbench.output import progress as console
from twinbench.output import results
from twinbench.studies import base
from twinbench.studies.paper import bootstrap_rng
from twinbench.system import plants
from twinbench.system.plants import PlantPreset
from twinbench.system.scenario import Scenario, paper_scenario

ProgressFn = Callable[[str], None]

ABLATION_APPROACHES: tuple[str, ...] = ("PT", "UAPT", "UADT", "MDTS", "UADT-L", "MDTS-L", "KF")
"""The paper's comparison (PT, UAPT, UADT, MDTS) + the KF, and the linear twin's UADT-L, MDTS-L."""
LIMITS_C: tuple[float, ...] = (0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6)
"""Reliability limits swept for MDTS-L, °C (paper: 0.3)."""


@dataclass(frozen=True)
class UncertaintyProtocol:
    """What ``reproduce uncertainty`` runs (written to ``manifest.json``)."""

    scenario: Scenario
    samples: int = 10_000
    """Monte Carlo samples of the twin's belief."""
    runs: int = 100
    """Closed-loop runs per approach in the ablation."""
    sweep_runs: int = 100
    """Runs per reliability limit in the MDTS-L sweep."""
    seed: int = 0
    approaches: tuple[str, ...] = ABLATION_APPROACHES
    limits_c: tuple[float, ...] = LIMITS_C
    k_sigma: float = 2.0
    """Coverage of ± k σ."""


# ---------------------------------------------------------------------------------------------
# the shared heater schedule and the paper twin under it


@dataclass(frozen=True)
class Schedule:
    """A heater schedule: command (K,) held over intervals (K,) s; grid times (K+1,)."""

    heater: np.ndarray
    intervals_s: np.ndarray
    source: str

    @property
    def time_s(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(self.intervals_s)])


def uadt_schedule(scenario: Scenario, seed: int) -> tuple[Schedule, Trace]:
    """The paper UADT's closed-loop command sequence (one run) as an open-loop schedule."""
    tr = harness.run(scenario, APPROACHES["UADT"], 1, seed)
    cmd = tr.command[0].astype(float)
    period = scenario.plant.control_period_s
    last = scenario.duration_s - (cmd.size - 1) * period
    intervals = np.full(cmd.size, period)
    if last > 1e-9:
        intervals[-1] = last
    else:
        cmd, intervals = cmd[:-1], intervals[:-1]
    return Schedule(cmd, intervals, "paper UADT closed loop, run 0"), tr


@njit(cache=True, error_model="numpy")
def _paper_open_loop(
    commands: np.ndarray,
    n_steps: int,
    steps_per_tick: int,
    twin: np.ndarray,
    twin_sigma: np.ndarray,
    x0: np.ndarray,
    s0: np.ndarray,
    t_room: float,
    dt: float,
    numerical_error: float,
    shared_initial: bool,
    out: np.ndarray,
) -> None:
    """The kernel's twin (UADT) alone: step k uses the command of the last tick before it."""
    tp = lockstep.twin_params(twin, twin_sigma)
    mt, st, mth, sth = x0[0], s0[0], x0[1], s0[1]
    heat = 0.0
    n_ticks = commands.shape[0]
    for k in range(n_steps):
        mt, st, mth, sth = lockstep.twin_step_paper(
            heat, mt, st, mth, sth, tp, t_room, dt, numerical_error, shared_initial and k == 0
        )
        if k % steps_per_tick == 0:
            n = k // steps_per_tick
            if n < n_ticks:
                out[n, 0] = mt
                out[n, 1] = st
                heat = commands[n]
    out[n_ticks, 0] = mt
    out[n_ticks, 1] = st


def paper_open_loop(
    preset: PlantPreset, schedule: Schedule, numerical_error: bool = True, step_s: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and σ of T (K+1,) of the paper's twin under the schedule, as the kernel computes them.

    Grid point k < K is the kernel's tick k (k·Δ/h + 1 steps); the last one is after
    duration/h + 1 steps (the kernel's final state). ``step_s`` changes the Euler step (default
    the preset's); ``numerical_error`` adds h² per step as the reference does.
    """
    h = preset.solver_step_s if step_s is None else float(step_s)
    spt = lt.euler_steps(preset.control_period_s, h)
    duration = float(np.sum(schedule.intervals_s))
    n_steps = int(round(duration / h)) + 1
    out = np.empty((schedule.heater.size + 1, 2))
    tw = preset.twin_initial
    _paper_open_loop(
        np.ascontiguousarray(schedule.heater, dtype=float),
        n_steps,
        spt,
        preset.twin.as_array(),
        preset.twin_sigma.as_array(),
        np.array([tw.t_c, tw.th_c]),
        np.array([tw.t_sigma_c, tw.th_sigma_c]),
        float(preset.t_room_c),
        h,
        h * h if numerical_error else 0.0,
        bool(preset.shared_initial_object),
        out,
    )
    return out[:, 0], out[:, 1]


# ---------------------------------------------------------------------------------------------
# calibration


@dataclass(frozen=True)
class Calibration:
    """σ(t), means and coverage of the three rules on one grid (K+1,); see the module docstring."""

    time_s: np.ndarray
    true_t: np.ndarray
    mean_paper: np.ndarray
    sigma_paper: np.ndarray
    sigma_paper_nodt2: np.ndarray
    sigma_paper_nodt2_10ms: np.ndarray
    """Paper rules without the h² term at h = 10 ms (the independence artefact scales as √h)."""
    mean_linear: np.ndarray
    sigma_linear: np.ndarray
    mean_mc: np.ndarray
    sigma_mc: np.ndarray
    sigma_mc_se: np.ndarray
    sigma_mc_euler: np.ndarray
    """MC σ with Euler at the solver step instead of the exact solution."""
    coverage_mc_paper: np.ndarray
    coverage_mc_linear: np.ndarray
    truth_in_paper: np.ndarray
    truth_in_linear: np.ndarray
    truth_in_mc: np.ndarray
    budget: solver_error.ErrorBudget
    samples: int
    k_sigma: float
    schedule: Schedule


def calibrate(scenario: Scenario, samples: int, seed: int, k_sigma: float = 2.0) -> Calibration:
    """Run the calibration study (see the module docstring)."""
    p = scenario.plant
    sched, _ = uadt_schedule(scenario, seed)
    mean_p, sig_p = paper_open_loop(p, sched, True)
    _, sig_p0 = paper_open_loop(p, sched, False)
    sig_p10 = (
        paper_open_loop(p, sched, False, step_s=0.01)[1]
        if _divides(p.control_period_s, 0.01)
        else np.full_like(sig_p, np.nan)
    )
    ol = lt.open_loop(lt.linear_twin(p), sched.heater, sched.intervals_s)
    mc = montecarlo.run_mc(p, sched.heater, sched.intervals_s, samples, montecarlo.mc_seed(seed))
    mc_e = montecarlo.run_mc(
        p, sched.heater, sched.intervals_s, samples, montecarlo.mc_seed(seed), "euler", p.solver_step_s
    )
    truth = montecarlo.simulate(
        p.truth.as_array()[None, :],
        np.array([[p.truth_initial.t_c, p.truth_initial.th_c]]),
        sched.heater,
        sched.intervals_s,
        p.t_room_c,
        "euler",
        p.solver_step_s,
    )[0, :, 0]
    m_lin, s_lin = ol.t_mean[0], ol.t_sigma[0]
    m_mc, s_mc = mc.mean[:, 0], mc.sigma[:, 0]
    k = k_sigma
    return Calibration(
        time_s=sched.time_s,
        true_t=truth,
        mean_paper=mean_p,
        sigma_paper=sig_p,
        sigma_paper_nodt2=sig_p0,
        sigma_paper_nodt2_10ms=sig_p10,
        mean_linear=m_lin,
        sigma_linear=s_lin,
        mean_mc=m_mc,
        sigma_mc=s_mc,
        sigma_mc_se=mc.sigma_se[:, 0],
        sigma_mc_euler=mc_e.sigma[:, 0],
        coverage_mc_paper=mc.coverage(mean_p, sig_p, k),
        coverage_mc_linear=mc.coverage(m_lin, s_lin, k),
        truth_in_paper=np.abs(truth - mean_p) <= k * sig_p,
        truth_in_linear=np.abs(truth - m_lin) <= k * s_lin,
        truth_in_mc=np.abs(truth - m_mc) <= k * s_mc,
        budget=solver_error.error_budget(p, sched.heater, sched.intervals_s),
        samples=int(samples),
        k_sigma=float(k),
        schedule=sched,
    )


def _divides(period: float, step: float) -> bool:
    r = period / step
    return abs(r - round(r)) <= 1e-9 * r


def _at(t: np.ndarray, v: np.ndarray, when: float) -> float:
    return float(v[int(np.argmin(np.abs(t - when)))])


def calibration_summary(cal: Calibration) -> dict[str, object]:
    """The calibration figures of ``summary.json``."""
    t_end = float(cal.time_s[-1])
    late = cal.time_s > 0  # σ_MC(0) is the initial 0.006 °C; relative deviation everywhere else too
    rel = np.abs(cal.sigma_linear - cal.sigma_mc) / cal.sigma_mc
    b = cal.budget
    return {
        "schedule": {
            "source": cal.schedule.source,
            "intervals": int(cal.schedule.heater.size),
            "heater_on_fraction": float(np.sum(cal.schedule.heater * cal.schedule.intervals_s) / t_end),
        },
        "mc_samples": cal.samples,
        "k_sigma": cal.k_sigma,
        "sigma_at_end_c": {
            "time_s": t_end,
            "paper": float(cal.sigma_paper[-1]),
            "paper_without_dt2": float(cal.sigma_paper_nodt2[-1]),
            "paper_without_dt2_at_10ms": float(cal.sigma_paper_nodt2_10ms[-1]),
            "linear": float(cal.sigma_linear[-1]),
            "mc": float(cal.sigma_mc[-1]),
            "mc_standard_error": float(cal.sigma_mc_se[-1]),
            "mc_euler_1ms": float(cal.sigma_mc_euler[-1]),
        },
        "sigma_max_c": {
            "paper": float(cal.sigma_paper.max()),
            "linear": float(cal.sigma_linear.max()),
            "mc": float(cal.sigma_mc.max()),
        },
        "linear_vs_mc": {
            "max_relative_deviation_sigma": float(rel.max()),
            "max_relative_deviation_sigma_t_gt_0": float(rel[late].max()),
            "time_of_max_s": float(cal.time_s[int(np.argmax(rel))]),
            "mean_relative_deviation_sigma": float(rel.mean()),
            "max_abs_mean_difference_c": float(np.max(np.abs(cal.mean_linear - cal.mean_mc))),
            "within_5_percent": bool(rel.max() <= 0.05),
        },
        "paper_vs_mc_sigma_ratio": {
            "at_end": float(cal.sigma_paper[-1] / cal.sigma_mc[-1]),
            "median": float(np.median(cal.sigma_paper[late] / cal.sigma_mc[late])),
        },
        "coverage_vs_mc": {
            "paper": float(cal.coverage_mc_paper.mean()),
            "linear": float(cal.coverage_mc_linear.mean()),
            "linear_min_over_time": float(cal.coverage_mc_linear.min()),
            "nominal": float(math.erf(cal.k_sigma / math.sqrt(2.0))),
        },
        "coverage_vs_truth": {
            "paper": float(cal.truth_in_paper.mean()),
            "linear": float(cal.truth_in_linear.mean()),
            "mc": float(cal.truth_in_mc.mean()),
            "max_abs_truth_minus_linear_mean_c": float(np.max(np.abs(cal.true_t - cal.mean_linear))),
        },
        "error_budget_at_end_c": {
            "parameter_sigma_linear_exact": float(b.sigma_params[-1]),
            "initial_state_sigma": float(b.sigma_initial[-1]),
            "process_noise_sigma": float(b.sigma_process[-1]),
            "linear_total": float(b.sigma_linear[-1]),
            "linear_total_euler_1ms": float(b.sigma_linear_euler[-1]),
            "solver_error_euler_vs_exact": float(b.solver_error[-1]),
            "solver_error_richardson_estimate": float(b.solver_error_richardson[-1]),
            "paper_dt2_term": float(b.paper_dt2[-1]),
            "paper_rules_without_dt2": float(cal.sigma_paper_nodt2[-1]),
            "paper_total": float(cal.sigma_paper[-1]),
        },
        "error_budget_max_over_time_c": {
            "parameter_sigma_linear_exact": float(b.sigma_params.max()),
            "solver_error_euler_vs_exact": float(b.solver_error.max()),
            "solver_error_richardson_estimate": float(b.solver_error_richardson.max()),
            "paper_dt2_term": float(b.paper_dt2.max()),
        },
        "sigma_at_c": {
            f"{w:g}s": {
                "paper": _at(cal.time_s, cal.sigma_paper, w),
                "linear": _at(cal.time_s, cal.sigma_linear, w),
                "mc": _at(cal.time_s, cal.sigma_mc, w),
            }
            for w in (300.0, 1000.0, t_end)
        },
    }


SIGMA_COLUMNS = (
    "time_s",
    "sigma_paper",
    "sigma_linear",
    "sigma_mc",
    "sigma_mc_se",
    "sigma_paper_nodt2",
    "paper_dt2_term",
    "mean_paper",
    "mean_linear",
    "mean_mc",
    "true_t",
    "coverage_mc_paper",
    "coverage_mc_linear",
    "truth_in_paper",
    "truth_in_linear",
    "truth_in_mc",
    "solver_error",
    "solver_error_richardson",
    "heater",
)
"""Columns of ``sigma_t.csv`` (coverage_*: fraction of MC samples within the rule's ±kσ at that
time; truth_in_*: 1 if the true plant is within it; heater: the command held *after* the time)."""


def sigma_csv(cal: Calibration) -> str:
    """The text of ``sigma_t.csv``, one row per grid time."""
    heater = np.concatenate([cal.schedule.heater, [np.nan]])
    cols = [
        cal.time_s,
        cal.sigma_paper,
        cal.sigma_linear,
        cal.sigma_mc,
        cal.sigma_mc_se,
        cal.sigma_paper_nodt2,
        cal.budget.paper_dt2,
        cal.mean_paper,
        cal.mean_linear,
        cal.mean_mc,
        cal.true_t,
        cal.coverage_mc_paper,
        cal.coverage_mc_linear,
        cal.truth_in_paper.astype(float),
        cal.truth_in_linear.astype(float),
        cal.truth_in_mc.astype(float),
        cal.budget.solver_error,
        cal.budget.solver_error_richardson,
        heater,
    ]
    text = [[f"{v:.15g}" if math.isfinite(v) else "" for v in np.asarray(c, dtype=float).tolist()] for c in cols]
    buf = io.StringIO()
    buf.write(",".join(SIGMA_COLUMNS) + "\n")
    for i in range(cal.time_s.size):
        buf.write(",".join(c[i] for c in text) + "\n")
    return buf.getvalue()


# ---------------------------------------------------------------------------------------------
# ablation


def _row(name: str, tr: Trace, seed: int, limit: float | None) -> dict[str, object]:
    s = metrics.approach_summary(tr, bootstrap_rng(seed))
    m = s["mean_abs_switch_error_c"]
    assert isinstance(m, dict)
    return {
        "approach": name,
        "reliability_limit_c": limit,
        "runs": tr.n_runs,
        "mean_abs_switch_error_c": m["value"],
        "ci95_lo": m["ci95"][0],
        "ci95_hi": m["ci95"][1],
        "median_abs_switch_error_c": s["median_abs_switch_error_c"],
        "switches_per_run": s["switches_per_run"],
        "syncs_per_run": s["syncs_per_run"],
        "coverage_2sigma": s["coverage_2sigma"],
        "nis_mean": s["nis_mean"],
        "sigma_model_max_c": None if s["sigma_model_range_c"] is None else s["sigma_model_range_c"][1],  # type: ignore[index]
        "fused_sigma_below_both": s["fused_sigma_below_both"],
    }


def ablation(
    scenario: Scenario, approaches: tuple[str, ...], runs: int, seed: int, progress: ProgressFn | None = None
) -> tuple[dict[str, Trace], list[dict[str, object]], dict[str, float]]:
    """Every approach on the same seeds: traces, one row each, wall time each."""
    traces: dict[str, Trace] = {}
    rows: list[dict[str, object]] = []
    timings: dict[str, float] = {}
    for name in approaches:
        if progress is not None:
            progress(f"ablation: {name}, {runs} runs x {scenario.duration_s:g} s")
        t0 = time.perf_counter()
        traces[name] = harness.run(scenario, APPROACHES[name], runs, seed)
        timings[name] = time.perf_counter() - t0
        limit = scenario.reliability_limit_c if name in ("MDTS", "MDTS-L") else None
        rows.append(_row(name, traces[name], seed, limit))
    return traces, rows, timings


def limit_sweep(
    scenario: Scenario, limits_c: tuple[float, ...], runs: int, seed: int, progress: ProgressFn | None = None
) -> list[dict[str, object]]:
    """MDTS-L at each reliability limit, same seeds: one row each."""
    rows = []
    for lim in limits_c:
        if progress is not None:
            progress(f"sweep: MDTS-L at limit {lim:g} °C, {runs} runs")
        sc = dataclasses.replace(scenario, reliability_limit_c=float(lim))
        rows.append(_row("MDTS-L", harness.run(sc, APPROACHES["MDTS-L"], runs, seed), seed, float(lim)))
    return rows


PAIRS: tuple[tuple[str, str], ...] = (
    ("MDTS-L", "UAPT"),
    ("MDTS", "UAPT"),
    ("MDTS-L", "MDTS"),
    ("UADT-L", "UADT"),
    ("KF", "MDTS-L"),
    ("UAPT", "PT"),
)
"""Paired differences of per-run mean |switch error| reported (a − b; negative: a better)."""


def paired(traces: dict[str, Trace], seed: int) -> list[dict[str, object]]:
    """Paired bootstrap differences of the :data:`PAIRS` present in ``traces``."""
    out = []
    for a, b in PAIRS:
        if a in traces and b in traces:
            d, lo, hi = metrics.paired_difference(traces[a], traces[b], bootstrap_rng(seed))
            out.append({"a": a, "b": b, "mean_difference_c": d, "ci95": [lo, hi]})
    return out


ABLATION_COLUMNS = (
    "table",
    "approach",
    "reliability_limit_c",
    "runs",
    "mean_abs_switch_error_c",
    "ci95_lo",
    "ci95_hi",
    "median_abs_switch_error_c",
    "switches_per_run",
    "syncs_per_run",
    "coverage_2sigma",
    "nis_mean",
    "sigma_model_max_c",
)
"""Columns of ``ablation.csv``: table is ``ablation`` (the comparison) or ``sweep`` (MDTS-L limits)."""


def ablation_csv(rows: list[dict[str, object]], sweep: list[dict[str, object]]) -> str:
    """The text of ``ablation.csv``."""

    def cell(v: object) -> str:
        if v is None:
            return ""
        if isinstance(v, float):
            return f"{v:.15g}" if math.isfinite(v) else ""
        return str(v)

    buf = io.StringIO()
    buf.write(",".join(ABLATION_COLUMNS) + "\n")
    for table, rr in (("ablation", rows), ("sweep", sweep)):
        for r in rr:
            buf.write(",".join([table] + [cell(r.get(c)) for c in ABLATION_COLUMNS[1:]]) + "\n")
    return buf.getvalue()


def findings(
    cal: dict[str, object],
    rows: list[dict[str, object]],
    sweep: list[dict[str, object]],
    pairs: list[dict[str, object]],
) -> list[str]:
    """One sentence per finding, numbers filled in from the results."""
    out: list[str] = []
    se = cal["sigma_at_end_c"]
    lm = cal["linear_vs_mc"]
    cv = cal["coverage_vs_mc"]
    eb = cal["error_budget_at_end_c"]
    assert isinstance(se, dict) and isinstance(lm, dict) and isinstance(cv, dict) and isinstance(eb, dict)
    out.append(
        f"σ_T({se['time_s']:g} s): paper {se['paper']:.3f} °C, linear {se['linear']:.3f} °C, MC {se['mc']:.3f} "
        f"± {se['mc_standard_error']:.3f} °C; linear matches MC within {100 * lm['max_relative_deviation_sigma']:.1f} % "
        f"at every time."
    )
    out.append(
        f"The paper's excess is its h² term ({eb['paper_dt2_term']:.3f} °C added to σ, against a true Euler "
        f"error of {eb['solver_error_euler_vs_exact']:.1e} °C); without it the paper's rules give "
        f"{eb['paper_rules_without_dt2']:.3f} °C, below MC, because root-sum-square treats the constant parameter "
        f"error as independent at every step (random-walk growth ∝ √h: {se['paper_without_dt2_at_10ms']:.3f} °C at h = 10 ms)."
    )
    out.append(
        f"Coverage of ±2σ against MC: linear {cv['linear']:.3f}, paper {cv['paper']:.3f} (nominal {cv['nominal']:.3f})."
    )
    by = {str(r["approach"]): r for r in rows}
    pd = {(str(p["a"]), str(p["b"])): p for p in pairs}

    def fmt(name: str) -> str:
        r = by[name]
        return f"{name} {r['mean_abs_switch_error_c']:.3f} [{r['ci95_lo']:.3f}, {r['ci95_hi']:.3f}] °C"

    def diff(a: str, b: str) -> str:
        p = pd[(a, b)]
        ci = p["ci95"]
        assert isinstance(ci, list)
        verdict = "lower" if ci[1] < 0 else ("higher" if ci[0] > 0 else "not different")
        return f"paired {a} − {b} = {p['mean_difference_c']:+.3f} [{ci[0]:+.3f}, {ci[1]:+.3f}] °C ({verdict})"

    if all(k in by for k in ("MDTS-L", "UAPT")) and ("MDTS-L", "UAPT") in pd:
        out.append(
            f"MDTS beats UAPT with the linear twin too? {fmt('MDTS-L')} vs {fmt('UAPT')}; {diff('MDTS-L', 'UAPT')}."
        )
    if all(k in by for k in ("MDTS", "MDTS-L")) and ("MDTS-L", "MDTS") in pd:
        out.append(
            f"Resets: MDTS-L {by['MDTS-L']['syncs_per_run']:.1f} per run vs paper MDTS {by['MDTS']['syncs_per_run']:.1f} "
            f"(limit {by['MDTS-L']['reliability_limit_c']:g} °C); {diff('MDTS-L', 'MDTS')}."
        )
    if all(k in by for k in ("UADT", "UADT-L")) and ("UADT-L", "UADT") in pd:
        out.append(
            f"Twin alone: {fmt('UADT-L')} vs paper {fmt('UADT')}; {diff('UADT-L', 'UADT')}; both never read the plant, "
            f"so every run is the same trajectory (degenerate CIs) and the gap is one pair of schedules "
            f"({by['UADT-L']['switches_per_run']:g} vs {by['UADT']['switches_per_run']:g} switches; the paper's inflated σ "
            f"makes its controller wait, overshooting the band), not a statistical finding."
        )
    if all(k in by for k in ("KF", "MDTS-L")) and ("KF", "MDTS-L") in pd:
        out.append(f"A Kalman filter on the same model: {fmt('KF')}; {diff('KF', 'MDTS-L')}.")
    if sweep:
        srt = sorted(sweep, key=lambda r: float(r["reliability_limit_c"]))  # type: ignore[arg-type]
        errs = [float(r["mean_abs_switch_error_c"]) for r in srt]  # type: ignore[arg-type]
        best = srt[int(np.argmin(errs))]
        parts = ", ".join(
            f"{r['reliability_limit_c']:g}: {r['mean_abs_switch_error_c']:.3f} °C / {r['syncs_per_run']:.0f} resets"
            for r in srt
        )
        shape = "rises monotonically with the limit" if all(np.diff(errs) > 0) else "is not monotone in the limit"
        over = max(float(r["sigma_model_max_c"] or 0.0) / float(r["reliability_limit_c"]) for r in srt)  # type: ignore[arg-type]
        out.append(
            f"MDTS-L limit sweep (limit: mean |error| / resets per run) {parts}: the error {shape} (lowest at "
            f"{best['reliability_limit_c']:g} °C), so the limit only trades syncs for accuracy; with T-only resets the "
            f"twin's σ_T is not held below it (max U / limit up to {over:.1f})."
        )
    return out


# ---------------------------------------------------------------------------------------------
# the whole study


@dataclass(frozen=True)
class StudyResult:
    calibration: Calibration
    summary: dict[str, object]
    rows: list[dict[str, object]]
    sweep: list[dict[str, object]]


def run_study(protocol: UncertaintyProtocol, progress: ProgressFn | None = None) -> StudyResult:
    """Calibration, ablation and limit sweep (see the module docstring)."""
    sc = protocol.scenario
    t0 = time.perf_counter()
    if progress is not None:
        progress(f"calibration: paper, linear and {protocol.samples} MC samples, open loop {sc.duration_s:g} s")
    cal = calibrate(sc, protocol.samples, protocol.seed, protocol.k_sigma)
    cal_sum = calibration_summary(cal)
    timings: dict[str, float] = {"calibration": time.perf_counter() - t0}
    traces, rows, tim = ablation(sc, protocol.approaches, protocol.runs, protocol.seed, progress)
    timings.update(tim)
    t1 = time.perf_counter()
    sweep = (
        limit_sweep(sc, protocol.limits_c, protocol.sweep_runs, protocol.seed, progress) if protocol.limits_c else []
    )
    timings["sweep"] = time.perf_counter() - t1
    pairs = paired(traces, protocol.seed)
    summary: dict[str, object] = {
        "calibration": cal_sum,
        "ablation": rows,
        "paired_differences": pairs,
        "limit_sweep": sweep,
        "findings": findings(cal_sum, rows, sweep, pairs),
        "wall_time_s": {k: round(v, 3) for k, v in timings.items()},
    }
    return StudyResult(cal, summary, rows, sweep)


def table(summary: dict[str, object]) -> str:
    """The printed report of ``reproduce uncertainty``."""
    cal = summary["calibration"]
    assert isinstance(cal, dict)
    se, lm, cv, ct = cal["sigma_at_end_c"], cal["linear_vs_mc"], cal["coverage_vs_mc"], cal["coverage_vs_truth"]
    lines = [
        f"sigma_T at {se['time_s']:g} s: paper {se['paper']:.4f}  paper w/o dt2 {se['paper_without_dt2']:.4f}  "
        f"linear {se['linear']:.4f}  MC {se['mc']:.4f} (se {se['mc_standard_error']:.4f})",
        f"linear vs MC: max relative deviation of sigma {100 * lm['max_relative_deviation_sigma']:.2f} %",
        f"coverage of ±{cal['k_sigma']:g} sigma vs MC: paper {cv['paper']:.3f}  linear {cv['linear']:.3f}  "
        f"(nominal {cv['nominal']:.3f});  vs truth: paper {ct['paper']:.3f}  linear {ct['linear']:.3f}  MC {ct['mc']:.3f}",
        "",
        f"{'approach':<8} {'limit':>5} {'mean|err|':>9} {'95% CI':>17} {'median':>7} {'sw/run':>6} {'syncs/run':>9} "
        f"{'cov2s':>6} {'NIS':>6} {'U max':>7}",
    ]
    lines.append("-" * len(lines[-1]))

    def opt(v: object, width: int, prec: int = 3) -> str:
        return f"{'-':>{width}}" if v is None else f"{v:{width}.{prec}f}"

    for group in ("ablation", "limit_sweep"):
        rows = summary[group]
        assert isinstance(rows, list)
        if group == "limit_sweep" and rows:
            lines.append("MDTS-L reliability-limit sweep:")
        for r in rows:
            lines.append(
                f"{r['approach']:<8} {opt(r['reliability_limit_c'], 5, 2)} {r['mean_abs_switch_error_c']:9.4f} "
                f"[{r['ci95_lo']:.4f}, {r['ci95_hi']:.4f}] {r['median_abs_switch_error_c']:7.4f} "
                f"{r['switches_per_run']:6.2f} {r['syncs_per_run']:9.2f} {opt(r['coverage_2sigma'], 6)} "
                f"{opt(r['nis_mean'], 6)} {opt(r['sigma_model_max_c'], 7)}"
            )
    lines.append("")
    fs = summary["findings"]
    assert isinstance(fs, list)
    lines += [f"- {f}" for f in fs]
    return "\n".join(lines)


def write_folder(
    out: Path, result: StudyResult, protocol: UncertaintyProtocol, command: list[str], style: str | None = "screen"
) -> None:
    """Write summary.json, manifest.json, sigma_t.csv, ablation.csv and the figure (``style``: its
    style; None: none, ``--no-figures``), atomically."""
    with results.atomic_dir(out) as tmp:
        results.write_text(tmp, "sigma_t.csv", sigma_csv(result.calibration))
        results.write_text(tmp, "ablation.csv", ablation_csv(result.rows, result.sweep))
        if style is not None:
            _flow_pipes(result, tmp, style)
        results.write_text(tmp, "summary.json", results.dumps(result.summary))
        results.write_manifest(tmp, protocol, protocol.seed, command)


def _flow_pipes(result: StudyResult, folder: Path, style: str) -> None:
    """The study's figure: the three propagation rules' flow pipes against the true temperature."""
    from twinbench.output import figures  # matplotlib: imported only when the figures are drawn

    c = result.calibration
    figures.flow_pipes_figure(
        c.time_s,
        c.true_t,
        {
            "paper": (c.mean_paper, c.sigma_paper),
            "linear": (c.mean_linear, c.sigma_linear),
            "MC": (c.mean_mc, c.sigma_mc),
        },
        folder,
        k_sigma=c.k_sigma,
        style=figures.STYLES[style],
    )


# --- the `twinbench reproduce uncertainty` subcommand ---------------------------------------------

DESCRIPTION = (
    "Calibrate the twin's uncertainty open loop (paper rules, linear propagation and a Monte "
    "Carlo reference under the paper UADT's heater schedule: sigma(t), coverage of +-2 sigma, "
    "the error budget), then rerun the paper's comparison with the linear twin (UADT-L, "
    "MDTS-L) next to PT, UAPT, UADT, MDTS and KF, and sweep MDTS-L's reliability limit. Writes "
    "sigma_t.csv, ablation.csv, summary.json, manifest.json and flow_pipes.png/svg to --out."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``reproduce uncertainty``."""
    base.add_out(p)
    p.add_argument(
        "--samples", type=base.count("--samples"), default=10_000, help="Monte Carlo samples (default 10000)"
    )
    p.add_argument(
        "--runs", type=base.runs, default=100, help="closed-loop runs per approach and per limit (default 100)"
    )
    base.add_seed(p)
    base.add_style(p)
    base.add_no_figures(p)
    base.add_approaches(p, ABLATION_APPROACHES, "of the ablation, run and tabled (the flow pipes are the twin's rules)")
    base.add_quiet(p)


def run_command(args: argparse.Namespace, argv: list[str]) -> int:
    """``reproduce uncertainty``: calibration, ablation and limit sweep, the folder written, the table printed."""
    if args.samples < 2:
        raise TwinbenchError(f"--samples must be >= 2, got {args.samples}")
    scenario = paper_scenario(plants.paper())
    protocol = UncertaintyProtocol(
        scenario=scenario,
        samples=args.samples,
        runs=args.runs,
        sweep_runs=args.runs,
        seed=args.seed,
        approaches=ABLATION_APPROACHES if args.approaches is None else args.approaches,
    )
    out = results.output_dir(args.out, "uncertainty")
    limits.check(
        limits.Work(
            "reproduce uncertainty (Monte Carlo)",
            args.samples,
            scenario.n_ticks,
            2,
            scenario.n_steps,
            bytes_per_item=64,
        )
    )
    limits.check(
        base.closed_loop_work(
            "reproduce uncertainty", scenario, args.runs, len(protocol.approaches) + len(protocol.limits_c)
        )
    )  # type: ignore[arg-type]
    display = console.progress(args.quiet)
    t0 = time.perf_counter()
    result = run_study(protocol, display)
    console.done(display)
    write_folder(out, result, protocol, ["twinbench", *argv], base.figure_style(args))
    print(table(result.summary))
    print(base.closing_line(f"{args.samples} MC samples, {args.runs} runs, seed {args.seed}", t0, out))
    return 0


def study() -> base.Study:
    """Is the twin's σ trustworthy: paper vs linear vs Monte Carlo, and the ablation."""
    return base.builtin("uncertainty", DESCRIPTION, add_arguments, run_command)
