"""``twinbench reproduce tradeoff``: communication against accuracy (issue 9).

Every approach that takes information from the plant only sometimes is swept over its threshold,
on the same seeds (:func:`twinbench.engines.harness.run` / :func:`~twinbench.engines.harness.run_tick`, common
random numbers), and placed at (syncs per hour, error):

* VKF, IKF, PKF (:mod:`twinbench.baselines.triggered_kf`) over threshold_c2 / delta_c /
  period_ticks. They do not depend on the semantics (no lock-step twin), so they are run once and
  their rows are repeated under every semantics;
* paper semantics: MDTS over ``scenario.reliability_limit_c``; linear: MDTS-L over the same;
* end points: the per-step KF (BKF, every tick) and the twin that never syncs (UADT / UADT-L).

Per point: syncs per hour = mean syncs per run / (duration_s / 3600 s) (at a 3 s period every
tick is 1200.96 /h for 2500 s); mean |switch error| with the 95 % run-bootstrap CI of
:func:`twinbench.analysis.metrics.bootstrap_mean_ci`; RMSE of perceived vs true T over all ticks and runs,
its CI the same bootstrap of the per-run mean squared error, square-rooted (runs have equal
ticks, so the mean of per-run MSEs is the pooled MSE and √ is monotone); coverage of ±2σ
(:func:`twinbench.analysis.metrics.coverage`).

What a "sync" counts differs (read this before comparing curves). A triggered KF's output at a
tick without a sync uses no reading at all. MDTS / MDTS-L fuse the reading into the perceived
temperature at *every* tick; their syncs count only twin resets (and the lock-step MDTS may reset
several times between ticks, reading the sensor each time). ``readings_per_hour`` (summary.json)
therefore reports the ticks per hour whose perceived value used that tick's reading
(:data:`READS_EVERY_TICK`).

Matched rates (:func:`matched`): along each swept curve, points with syncs/h > 0 are sorted by
syncs/h (points with equal syncs/h averaged) and every figure — mean, CI bounds, RMSE and its CI
bounds, coverage, parameter — is interpolated linearly in log(syncs/h) between the two bracketing
points. The CI so obtained is the bracketing points' CIs interpolated, not a CI recomputed at the
matched rate. No extrapolation: a rate outside a curve's range gives NaN (blank).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import math
import operator
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinbench.analysis import metrics
from twinbench.baselines import triggered_kf as tkf
from twinbench.core import limits as work_limits
from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import APPROACHES, Approach
from twinbench.output import progress as console
from twinbench.output import report, results
from twinbench.studies import base
from twinbench.studies.paper import bootstrap_rng
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario

ProgressFn = Callable[[str], None]

FRONT_COLUMNS = report.FRONT_COLUMNS
INTERPOLATED = report.FRONT_INTERPOLATED
"""The figures of a front point interpolated at a matched rate."""
MATCHED_COLUMNS = ("semantics", "approach", "syncs_per_hour", "parameter", *INTERPOLATED)

SEMANTICS: tuple[str, ...] = ("paper", "linear")
TWIN = {"paper": ("MDTS", "UADT"), "linear": ("MDTS-L", "UADT-L")}
"""Per semantics: (the mitigated twin swept over its limit, the twin that never syncs)."""
READS_EVERY_TICK = frozenset({"MDTS", "MDTS-L", "BKF"})
"""Approaches whose perceived value uses the reading at every tick (the others: at syncs only)."""

VKF_THRESHOLDS_C2: tuple[float, ...] = (0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.085, 0.0875, 0.088)
"""°C². Measured (paper preset, 10 runs, seed 0): the BKF's steady P⁻₀₀ ≈ 0.021 °C², the open-loop
filter's P⁻₀₀ never exceeds ≈ 0.0885 °C² (its model is stable, Q bounded), so 0.01 gives ≈ 1150 /h,
0.08 ≈ 10 /h, 0.088 ≈ 3 /h and 0.0885 none; the grid is dense near that ceiling."""
IKF_DELTAS_C: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1)
"""°C. Measured as above: 0.2 gives ≈ 510 /h, 0.8 ≈ 21 /h, 1.1 ≈ 0.6 /h, 1.2 none."""
PKF_PERIODS: tuple[int, ...] = (1, 2, 3, 5, 10, 20, 50, 100, 200, 400, 600, 834)
"""Ticks; 834 = one update per 2500 s run (1.44 /h), 1 = every tick."""
MDTS_LIMITS_C: tuple[float, ...] = (0.05, 0.07, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.6, 1.0, 1.5, 2.5)
"""°C, paper semantics. Measured as above: 0.05 gives ≈ 2500 /h (several resets per tick), 0.1
≈ 340 /h, 0.3 ≈ 24 /h, 1.5 and above one reset per run (1.44 /h)."""
MDTS_L_LIMITS_C: tuple[float, ...] = (0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.65, 0.7)
"""°C, linear semantics. Measured as above: 0.1 gives ≈ 1190 /h, 0.5 ≈ 28 /h, 0.7 ≈ 1.4 /h, 0.75
none (the linear twin's σ_T stays below ≈ 0.72 °C)."""
TARGETS_PER_HOUR: tuple[float, ...] = (5.0, 20.0, 100.0)
# All five grids have 12 points: benchmarks/experiments/tradeoff_front.toml runs the paper-semantics
# sweep as a zipped sweep (point i: the i-th value of each grid), which needs equal lengths.


@dataclass(frozen=True)
class TradeoffProtocol:
    """What ``reproduce tradeoff`` runs (written to ``manifest.json``)."""

    scenario: Scenario
    runs: int
    seed: int
    semantics: tuple[str, ...] = SEMANTICS
    vkf_thresholds_c2: tuple[float, ...] = VKF_THRESHOLDS_C2
    ikf_deltas_c: tuple[float, ...] = IKF_DELTAS_C
    pkf_periods: tuple[int, ...] = PKF_PERIODS
    mdts_limits_c: tuple[float, ...] = MDTS_LIMITS_C
    mdts_l_limits_c: tuple[float, ...] = MDTS_L_LIMITS_C
    targets_per_hour: tuple[float, ...] = TARGETS_PER_HOUR

    def __post_init__(self) -> None:
        harness.check_runs(self.runs)
        for s in self.semantics:
            if s not in SEMANTICS:
                raise TwinbenchError(f"unknown semantics {s!r} (known: {', '.join(SEMANTICS)})")
        if not self.semantics:
            raise TwinbenchError("no semantics to run")


@dataclass(frozen=True)
class FrontPoint:
    """One point of a front: an approach at one parameter value (a row of ``front.csv``)."""

    semantics: str
    approach: str
    parameter: str
    """Name of the swept parameter ("none" for an end point)."""
    value: float
    """Its value (NaN for an end point)."""
    syncs_per_hour: float
    mean_abs_switch_error_c: float
    ci_lo: float
    ci_hi: float
    rmse_c: float
    rmse_ci_lo: float
    rmse_ci_hi: float
    coverage_2sigma: float
    runs: int
    readings_per_hour: float
    """Ticks per hour whose perceived value used that tick's reading (see the module docstring)."""


def parse_semantics(text: str) -> tuple[str, ...]:
    """``"paper,linear"`` -> ("paper", "linear"); one-line errors for unknown or repeated names."""
    names = [t.strip().lower() for t in text.split(",") if t.strip()]
    if not names:
        raise TwinbenchError("--semantics is empty")
    out: list[str] = []
    for n in names:
        if n not in SEMANTICS:
            raise TwinbenchError(f"unknown semantics {n!r} (known: {', '.join(SEMANTICS)})")
        if n in out:
            raise TwinbenchError(f"semantics {n} listed twice")
        out.append(n)
    return tuple(out)


def missing_approaches(semantics: tuple[str, ...]) -> list[str]:
    """Approaches the requested semantics need that are not registered (e.g. MDTS-L while pending)."""
    need = ["BKF", *(a for s in semantics for a in TWIN[s])]
    return [a for a in need if a not in APPROACHES]


def point(trace: Trace, scenario: Scenario, semantics: str, parameter: str, value: float, seed: int) -> FrontPoint:
    """The figures of one trace (see the module docstring)."""
    hours = scenario.duration_s / 3600.0
    se = metrics.switch_errors(trace)
    mean, lo, hi = metrics.bootstrap_mean_ci(np.abs(se.error), se.run, bootstrap_rng(seed))
    mse = np.mean((trace.perceived_t - trace.true_t) ** 2, axis=1)
    m_mse, lo_mse, hi_mse = metrics.bootstrap_mean_ci(mse, np.arange(trace.n_runs), bootstrap_rng(seed))
    if trace.approach in READS_EVERY_TICK:
        reads = float(trace.command.shape[1])
    else:
        reads = float(trace.syncs.astype(bool).sum(axis=1).mean())
    return FrontPoint(
        semantics=semantics,
        approach=trace.approach,
        parameter=parameter,
        value=float(value),
        syncs_per_hour=float(trace.syncs.sum(axis=1).mean()) / hours,
        mean_abs_switch_error_c=mean,
        ci_lo=lo,
        ci_hi=hi,
        rmse_c=math.sqrt(m_mse),
        rmse_ci_lo=math.sqrt(lo_mse),
        rmse_ci_hi=math.sqrt(hi_mse),
        coverage_2sigma=metrics.coverage(trace, 2.0),
        runs=trace.n_runs,
        readings_per_hour=reads / hours,
    )


MAX_STACKED_ROWS = 4000
"""Rows (filters × runs) advanced side by side in one closed-loop pass (memory: ~0.1 MB per row
at 834 ticks); more filters are split into several passes."""


def _groups(n_items: int, runs: int) -> list[range]:
    """Consecutive groups of items with at most :data:`MAX_STACKED_ROWS` rows (one item at least)."""
    per = max(1, MAX_STACKED_ROWS // max(runs, 1))
    return [range(i, min(i + per, n_items)) for i in range(0, n_items, per)]


def run_triggered(sc: Scenario, filters: list[tkf.TriggeredKF], runs: int, seed: int) -> list[Trace]:
    """Each triggered filter's trace over runs 0 .. runs - 1, the filters side by side in one
    closed-loop pass per group (:func:`twinbench.baselines.triggered_kf.stack`): the same traces,
    bit for bit, as one :func:`~twinbench.engines.harness.run_tick` per filter (tested)."""
    out: list[Trace] = []
    for g in _groups(len(filters), runs):
        part = [filters[i] for i in g]
        tr = harness.run_tick(sc, tkf.stack(part, runs), np.tile(np.arange(runs), len(part)), seed)
        out += harness.split(tr, [f.name for f in part])
    return out


def run_mdts_l(sc: Scenario, limits: tuple[float, ...], runs: int, seed: int) -> list[Trace]:
    """MDTS-L at each reliability limit, side by side (one row block per limit, the limit per
    row): the traces of one run per limit, bit for bit (the estimator's arithmetic is row-wise)."""
    from twinbench.estimators import linear_twin

    out: list[Trace] = []
    for g in _groups(len(limits), runs):
        part = [float(limits[i]) for i in g]
        est = dataclasses.replace(linear_twin.make_mdts_l(sc), reliability_limit_c=np.repeat(part, runs))
        tr = harness.run_tick(sc, est, np.tile(np.arange(runs), len(part)), seed)
        out += harness.split(tr, ["MDTS-L"] * len(part))
    return out


def run_front(protocol: TradeoffProtocol, progress: ProgressFn | None = None) -> list[FrontPoint]:
    """Every point of every curve and the end points, in a fixed order (same seeds throughout)."""
    missing = missing_approaches(protocol.semantics)
    if missing:
        raise TwinbenchError(f"approach(es) {', '.join(missing)} not registered (needed by the requested semantics)")
    sc, runs, seed = protocol.scenario, protocol.runs, protocol.seed
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if progress is not None:
            progress(f"{msg}, {runs} runs  [{time.perf_counter() - t0:.0f} s]")

    shared: list[tuple[Trace, str, float]] = []
    say("BKF (every tick)")
    shared.append((harness.run(sc, APPROACHES["BKF"], runs, seed), "none", float("nan")))
    grid: list[tuple[tkf.TriggeredKF, str, float]] = (
        [(tkf.vkf(sc, v), "threshold_c2", v) for v in protocol.vkf_thresholds_c2]
        + [(tkf.ikf(sc, v), "delta_c", v) for v in protocol.ikf_deltas_c]
        + [(tkf.pkf(sc, int(n)), "period_ticks", float(n)) for n in protocol.pkf_periods]
    )
    say(f"VKF, IKF, PKF: {len(grid)} thresholds side by side")
    traces = run_triggered(sc, [f for f, _, _ in grid], runs, seed)
    shared += [(tr, p, v) for tr, (_, p, v) in zip(traces, grid)]
    out: list[FrontPoint] = []
    for sem in protocol.semantics:
        base = dataclasses.replace(sc, numerical_error=sem == "paper")
        out += [point(tr, base, sem, p, v, seed) for tr, p, v in shared]
        mdts, uadt = TWIN[sem]
        limits = protocol.mdts_limits_c if sem == "paper" else protocol.mdts_l_limits_c
        if mdts == "MDTS-L" and APPROACHES[mdts].factory == "twinbench.estimators.linear_twin:make_mdts_l":
            say(f"{mdts}: {len(limits)} reliability limits side by side")
            for lim, tr in zip(limits, run_mdts_l(base, limits, runs, seed)):
                s = dataclasses.replace(base, reliability_limit_c=lim)
                out.append(point(tr, s, sem, "reliability_limit_c", lim, seed))
        else:
            for lim in limits:
                say(f"{mdts} reliability limit {lim:g} °C")
                s = dataclasses.replace(base, reliability_limit_c=lim)
                out.append(
                    point(harness.run(s, APPROACHES[mdts], runs, seed), s, sem, "reliability_limit_c", lim, seed)
                )
        say(f"{uadt} (no sync)")
        out.append(point(harness.run(base, APPROACHES[uadt], runs, seed), base, sem, "none", float("nan"), seed))
    return out


COST_APPROACHES: tuple[str, ...] = ("BKF", "KF", "BUKF", "EnKF", "PF", "VKF", "MDTS-L", "UADT-L")
"""Per-tick estimators placed at (cost, error) in ``cost.csv`` (their registered defaults)."""
DRAWN: tuple[str, ...] = tuple(
    dict.fromkeys(("BKF", "VKF", "IKF", "PKF", "MDTS", "UADT", "MDTS-L", "UADT-L", *COST_APPROACHES))
)
"""The approaches of the front and cost figures (``--approaches`` selects among them)."""
COST_COLUMNS = (
    "approach",
    "syncs_per_hour",
    "readings_per_hour",
    "mean_abs_switch_error_c",
    "ci_lo",
    "ci_hi",
    "rmse_c",
    "coverage_2sigma",
    "runs",
    "filter_us_per_run_step",
    "closed_loop_s",
)
"""``cost.csv``: the figures of :class:`FrontPoint` and two wall times (non-deterministic, so in
their own file, not in front.csv / summary.json): the estimator's ``step`` alone replayed on the
closed loop's readings and held commands, per run and tick (µs), and the closed loop (s)."""


def filter_wall_s(est: object, trace: Trace, period_s: float, room_c: float, seed: int) -> float:
    """Wall time of ``est.step`` over every tick of ``trace`` for all its runs at once (the filter
    alone: readings and held heater commands of the closed loop, fresh random streams)."""
    from twinbench.estimators.base import KnownInputs, initial_state

    n, nt = trace.reading.shape
    # tick-major copies: each tick's arrays contiguous, as in the closed loop (a strided view
    # would make a compiled filter compile another specialisation inside the timing)
    held = np.ascontiguousarray(np.concatenate([np.zeros((n, 1)), trace.command[:, :-1].astype(float)], axis=1).T)
    reading = np.ascontiguousarray(trace.reading.T)
    room = np.full(n, float(room_c))
    runs = np.arange(n)
    t0 = time.perf_counter()
    state = initial_state(est, n, lambda: harness.estimator_streams(seed, runs))  # type: ignore[arg-type]
    for k in range(nt):
        state, _ = est.step(state, reading[k], KnownInputs(held[k].copy(), room.copy()), 0.0 if k == 0 else period_s)  # type: ignore[attr-defined]
    return time.perf_counter() - t0


class TimedSteps:
    """A per-tick estimator whose ``step`` calls are timed: every other attribute is the wrapped
    estimator's; ``seconds`` is the wall time spent in ``step`` so far. The closed loop then gives
    :func:`filter_wall_s`'s figure (the filter alone, on the closed loop's readings and held
    commands) without replaying the filter a second time."""

    def __init__(self, est: object) -> None:
        self.wrapped = est
        self.seconds = 0.0

    def __getattr__(self, name: str) -> object:
        return getattr(self.wrapped, name)

    def step(self, state: object, reading: np.ndarray, inputs: object, interval_s: float) -> object:
        t0 = time.perf_counter()
        out = self.wrapped.step(state, reading, inputs, interval_s)  # type: ignore[attr-defined]
        self.seconds += time.perf_counter() - t0
        return out


def _closed_loop_timed(scenario: Scenario, a: Approach, runs: int, seed: int) -> tuple[Trace, float, float]:
    """(trace, closed-loop wall s, wall s in the filter's step) of ``a`` over runs 0 .. runs - 1.

    A built-in per-tick estimator is timed inside the closed loop (:class:`TimedSteps`), after a
    3-tick warm-up on one run so that no compilation or cache load falls inside the timing; a
    plug-in estimator is replayed (:func:`filter_wall_s`). The trace is
    :func:`twinbench.engines.harness.run`'s, bit for bit (the wrapper only times the calls)."""
    from twinbench.estimators.base import PluginEstimator

    est = a.make_estimator(scenario)  # a lock-step approach has none: a one-line error
    if isinstance(est, PluginEstimator):
        t0 = time.perf_counter()
        tr = harness.run(scenario, a, runs, seed)
        closed = time.perf_counter() - t0
        wall = filter_wall_s(est, tr, float(scenario.plant.control_period_s), float(scenario.plant.t_room_c), seed)
        return tr, closed, wall
    period = float(scenario.plant.control_period_s)
    harness.run_tick(dataclasses.replace(scenario, duration_s=2.0 * period), est, np.arange(1), seed)
    timed = TimedSteps(est)
    t0 = time.perf_counter()
    tr = harness.run_tick(scenario, timed, np.arange(harness.check_runs(runs)), seed)  # type: ignore[arg-type]
    closed = time.perf_counter() - t0
    return (tr if tr.approach == a.name else dataclasses.replace(tr, approach=a.name)), closed, timed.seconds


def run_cost(scenario: Scenario, runs: int, seed: int, progress: ProgressFn | None = None) -> list[dict[str, object]]:
    """Rows of ``cost.csv``: each of :data:`COST_APPROACHES` (registered) in the closed loop, its
    error figures and its wall times (see :data:`COST_COLUMNS`; the filter's time is measured in
    that closed loop, :func:`_closed_loop_timed`)."""
    rows: list[dict[str, object]] = []
    nt = scenario.n_ticks
    for name in COST_APPROACHES:
        if name not in APPROACHES:
            continue
        if progress is not None:
            progress(f"cost: {name}, {runs} runs")
        tr, closed, wall = _closed_loop_timed(scenario, APPROACHES[name], runs, seed)
        p = point(tr, scenario, "linear", "none", float("nan"), seed)
        row: dict[str, object] = {c: getattr(p, c) for c in COST_COLUMNS if hasattr(p, c)}
        row.update({"approach": name, "filter_us_per_run_step": wall / (runs * nt) * 1e6, "closed_loop_s": closed})
        rows.append(row)
    return rows


def cost_csv(rows: list[dict[str, object]]) -> str:
    """The text of ``cost.csv`` (columns :data:`COST_COLUMNS`)."""
    return _csv(COST_COLUMNS, rows, operator.getitem)


def cost_table(rows: list[dict[str, object]]) -> str:
    """The printed cost table: error against the filter's wall time per run and tick."""
    head = f"{'approach':<8} {'reads/h':>8} {'mean|sw err|':>12} {'95% CI':>17} {'rmse':>7} {'us/run-step':>11} {'loop s':>7}"
    lines = [head, "-" * len(head)]
    for r in rows:
        f = {k: float(r[k]) for k in COST_COLUMNS[1:]}  # type: ignore[arg-type]
        lines.append(
            f"{r['approach']!s:<8} {f['readings_per_hour']:8.1f} {_num(f['mean_abs_switch_error_c'], 12)} "
            f"[{_num(f['ci_lo'], 7)},{_num(f['ci_hi'], 7)}] {_num(f['rmse_c'], 7)} {f['filter_us_per_run_step']:11.3f} "
            f"{f['closed_loop_s']:7.2f}"
        )
    return "\n".join(lines)


def curves(points: list[FrontPoint]) -> dict[tuple[str, str], list[FrontPoint]]:
    """The swept points grouped by (semantics, approach), end points left out, in sweep order."""
    out: dict[tuple[str, str], list[FrontPoint]] = {}
    for p in points:
        if p.parameter != "none":
            out.setdefault((p.semantics, p.approach), []).append(p)
    return out


def interpolate_curve(
    syncs_per_hour: np.ndarray, values: dict[str, np.ndarray], targets: tuple[float, ...]
) -> dict[str, np.ndarray]:
    """Each of ``values`` at the ``targets`` (syncs/h), linear in log(syncs/h), no extrapolation.

    Points with syncs/h <= 0 (or NaN) are dropped; points with equal syncs/h are averaged.
    Returns arrays of len(targets), NaN where a target lies outside the curve's range.
    """
    x = np.asarray(syncs_per_hour, dtype=float)
    keep = np.isfinite(x) & (x > 0)
    t = np.log(np.asarray(targets, dtype=float))
    nan = np.full(len(targets), np.nan)
    if not keep.any():
        return {k: nan.copy() for k in values}
    lx = np.log(x[keep])
    uniq, inv = np.unique(lx, return_inverse=True)
    counts = np.bincount(inv, minlength=len(uniq)).astype(float)
    inside = (t >= uniq[0]) & (t <= uniq[-1])
    out: dict[str, np.ndarray] = {}
    for k, v in values.items():
        y = np.bincount(inv, weights=np.asarray(v, dtype=float)[keep], minlength=len(uniq)) / counts
        out[k] = np.where(inside, np.interp(t, uniq, y), np.nan)
    return out


def matched(points: list[FrontPoint], targets: tuple[float, ...] = TARGETS_PER_HOUR) -> list[dict[str, object]]:
    """Rows of ``matched.csv``: every curve at every target rate (see the module docstring)."""
    rows: list[dict[str, object]] = []
    for (sem, app), pts in curves(points).items():
        x = np.array([p.syncs_per_hour for p in pts])
        vals = {k: np.array([getattr(p, k) for p in pts], dtype=float) for k in INTERPOLATED}
        got = interpolate_curve(x, vals, targets)
        for i, target in enumerate(targets):
            row: dict[str, object] = {
                "semantics": sem,
                "approach": app,
                "syncs_per_hour": float(target),
                "parameter": pts[0].parameter,
            }
            row.update({k: float(got[k][i]) for k in INTERPOLATED})
            rows.append(row)
    return rows


def _fmt(v: object) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    return str(results.format_numbers(np.asarray([v], dtype=float))[0])


def _csv(columns: tuple[str, ...], rows: Iterable[Any], cell: Callable[[Any, str], object]) -> str:
    """CSV text: the header ``columns``, then a line per row of its ``cell(row, column)`` (:func:`_fmt`)."""
    buf = io.StringIO()
    buf.write(",".join(columns) + "\n")
    for r in rows:
        buf.write(",".join(_fmt(cell(r, c)) for c in columns) + "\n")
    return buf.getvalue()


def front_csv(points: list[FrontPoint]) -> str:
    """The text of ``front.csv`` (columns :data:`FRONT_COLUMNS`; NaN blank)."""
    return _csv(FRONT_COLUMNS, points, getattr)


def matched_csv(rows: list[dict[str, object]]) -> str:
    """The text of ``matched.csv`` (columns :data:`MATCHED_COLUMNS`; NaN blank)."""
    return _csv(MATCHED_COLUMNS, rows, operator.getitem)


def _num(v: float, width: int, digits: int = 4) -> str:
    return f"{'-':>{width}}" if not np.isfinite(v) else f"{v:{width}.{digits}f}"


def front_table(points: list[FrontPoint]) -> str:
    """The printed front: one line per point."""
    head = (
        f"{'sem':<6} {'approach':<8} {'parameter':<19} {'value':>7} {'syncs/h':>8} {'reads/h':>8} "
        f"{'mean|sw err|':>12} {'95% CI':>17} {'rmse':>7} {'95% CI':>17} {'cov2s':>6}"
    )
    lines = [head, "-" * len(head)]
    for p in points:
        lines.append(
            f"{p.semantics:<6} {p.approach:<8} {p.parameter:<19} {_num(p.value, 7, 4)} {p.syncs_per_hour:8.2f} "
            f"{p.readings_per_hour:8.1f} {_num(p.mean_abs_switch_error_c, 12)} [{_num(p.ci_lo, 7)},{_num(p.ci_hi, 7)}] "
            f"{_num(p.rmse_c, 7)} [{_num(p.rmse_ci_lo, 7)},{_num(p.rmse_ci_hi, 7)}] {_num(p.coverage_2sigma, 6, 3)}"
        )
    return "\n".join(lines)


def matched_table(rows: list[dict[str, object]]) -> str:
    """The printed matched-rate table (interpolated; '-' outside a curve's range)."""
    head = (
        f"{'sem':<6} {'approach':<8} {'syncs/h':>7} {'parameter':<19} {'value':>7} {'mean|sw err|':>12} "
        f"{'95% CI':>17} {'rmse':>7} {'95% CI':>17} {'cov2s':>6}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        f = {k: float(r[k]) for k in INTERPOLATED}  # type: ignore[arg-type]
        lines.append(
            f"{r['semantics']:<6} {r['approach']:<8} {float(r['syncs_per_hour']):7g} {r['parameter']!s:<19} "  # type: ignore[arg-type]
            f"{_num(f['value'], 7, 4)} {_num(f['mean_abs_switch_error_c'], 12)} [{_num(f['ci_lo'], 7)},{_num(f['ci_hi'], 7)}] "
            f"{_num(f['rmse_c'], 7)} [{_num(f['rmse_ci_lo'], 7)},{_num(f['rmse_ci_hi'], 7)}] {_num(f['coverage_2sigma'], 6, 3)}"
        )
    return "\n".join(lines)


def summary(points: list[FrontPoint], rows: list[dict[str, object]]) -> dict[str, object]:
    """``summary.json``: every point (with readings_per_hour) and the matched rows."""
    return {
        "front": [dataclasses.asdict(p) for p in points],
        "matched": rows,
        "notes": [
            "VKF/IKF/PKF and BKF do not depend on the semantics: the same runs are listed under each.",
            "MDTS and MDTS-L fuse the reading at every tick; their syncs count twin resets only "
            "(readings_per_hour: ticks per hour whose perceived value used that tick's reading).",
            "matched: linear interpolation in log(syncs/h) between bracketing points, CIs included; no extrapolation.",
        ],
    }


def write_folder(
    out: Path,
    points: list[FrontPoint],
    rows: list[dict[str, object]],
    protocol: TradeoffProtocol,
    command: list[str],
    cost: list[dict[str, object]] | None = None,
    style: str | None = "screen",
    drawn: tuple[str, ...] | None = None,
) -> None:
    """Write front.csv, matched.csv, summary.json, manifest.json and the figure, atomically (with
    ``cost``: cost.csv and the tradeoff_cost figure too). ``style``: the figures' (``--style``; None:
    no figures, ``--no-figures``);
    ``drawn``: the approaches the figures draw (``--approaches``; None: all; the CSVs hold all)."""
    front_rows = [dataclasses.asdict(p) for p in points if drawn is None or p.approach in drawn]
    cost_rows = [r for r in cost or [] if drawn is None or r["approach"] in drawn]

    with results.atomic_dir(Path(out)) as tmp:
        results.write_text(tmp, "front.csv", front_csv(points))
        results.write_text(tmp, "matched.csv", matched_csv(rows))
        results.write_text(tmp, "summary.json", results.dumps(summary(points, rows)))
        results.write_manifest(tmp, protocol, protocol.seed, command)
        if cost:
            results.write_text(tmp, "cost.csv", cost_csv(cost))
        if style is not None:
            from twinbench.output import figures  # matplotlib: imported only when the figures are drawn

            if front_rows:
                figures.tradeoff_front_figure(front_rows, tmp, style=figures.STYLES[style])
            if cost_rows:
                figures.tradeoff_cost_figure(cost_rows, tmp, style=figures.STYLES[style])


# --- the `twinbench reproduce tradeoff` subcommand ------------------------------------------------

DESCRIPTION = (
    "Sweep the triggered Kalman filters (VKF, IKF, PKF) over their thresholds and MDTS (paper "
    "semantics) / MDTS-L (linear) over the reliability limit, with the per-step KF and the "
    "never-syncing twin as end points, on the same seeds: syncs per hour against mean |switch "
    "error| (95% CI), RMSE and coverage; the approaches at 5, 20 and 100 syncs per hour by "
    "interpolation; and (unless --no-cost) the per-tick filters' error against their wall time per step. "
    "Writes front.csv, matched.csv, summary.json, manifest.json, tradeoff_front.png/svg, cost.csv and "
    "tradeoff_cost.png/svg to --out."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``reproduce tradeoff``."""
    base.add_run_options(p, 100, "Monte Carlo runs per point (default 100)")
    p.add_argument("--semantics", default="paper,linear", help="comma-separated: paper, linear (default paper,linear)")
    base.add_duration(p)
    p.add_argument(
        "--no-cost",
        action="store_true",
        help="skip cost.csv (the per-tick filters' error against their wall time per step)",
    )
    base.add_style(p)
    base.add_no_figures(p)
    base.add_approaches(p, DRAWN, "drawn (every point is still run and written to the CSVs)")
    base.add_quiet(p)


def run_command(args: argparse.Namespace, argv: list[str]) -> int:
    """``reproduce tradeoff``: the front and the matched rates, the folder written, the tables printed."""
    semantics = parse_semantics(args.semantics)
    missing = missing_approaches(semantics)
    if missing:
        raise TwinbenchError(
            f"--semantics {','.join(semantics)} needs approach(es) {', '.join(missing)}, not registered"
        )
    scenario = paper_scenario(plants.paper(), args.duration)
    protocol = TradeoffProtocol(scenario=scenario, runs=args.runs, seed=args.seed, semantics=semantics)
    out = results.output_dir(args.out, "tradeoff")
    series = (
        1
        + len(protocol.vkf_thresholds_c2)
        + len(protocol.ikf_deltas_c)
        + len(protocol.pkf_periods)
        + len(protocol.mdts_limits_c)
        + len(protocol.mdts_l_limits_c)
        + 2
    )
    work_limits.check(base.closed_loop_work("reproduce tradeoff", scenario, args.runs, series))  # type: ignore[arg-type]
    display = console.progress(args.quiet)
    t0 = time.perf_counter()
    points = run_front(protocol, display)
    cost = (
        None
        if args.no_cost
        else run_cost(dataclasses.replace(scenario, numerical_error=False), args.runs, args.seed, display)
    )
    console.done(display)
    rows = matched(points, protocol.targets_per_hour)
    write_folder(out, points, rows, protocol, ["twinbench", *argv], cost, base.figure_style(args), args.approaches)
    print(front_table(points))
    print("\nat matched sync rates (interpolated in log syncs/h between bracketing points; '-': outside the curve)")
    print(matched_table(rows))
    if cost:
        print(
            "\ncost: the per-tick filters' error against the filter's wall time per run and tick (cost.csv; machine-dependent)"
        )
        print(cost_table(cost))
    print(base.closing_line(f"{args.runs} runs x {scenario.duration_s:g} s per point, seed {args.seed}", t0, out))
    return 0


def study() -> base.Study:
    """Communication against accuracy: MDTS against the triggered Kalman filters."""
    return base.builtin("tradeoff", DESCRIPTION, add_arguments, run_command)
