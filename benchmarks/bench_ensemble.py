"""Benchmark: EnKF and PF (batched, compiled), 100 runs × 2500 s closed loop, beside KF/UKF/MDTS.

Run:  python benchmarks/bench_ensemble.py [--runs 100] [--repeats 3] [--counts 10,30,100,300]

Prints (paper preset, seed 0):
(a) the closed-loop wall time of ``harness.run`` (true plant at 1 ms Euler + sensor + filter +
    controller), best of ``--repeats``, for EnKF and PF with 100 members/particles — target ≤ 5 s
    each (issue 16) — next to the harness floor (the reading itself as the estimator);
(b) mean |switch error| with its 95 % bootstrap CI over runs (``twinbench.analysis.metrics``)
    for BKF (= KF, same math), BUKF (= UKF, within 1e-9), MDTS, EnKF and PF, plus the RMSE of the
    perceived T against the true T over every tick and the mean σ reported;
(c) the same for EnKF and PF at each member/particle count of ``--counts`` (time best of one
    run per count), to see whether they approach the UKF and at what cost; ``PF-rw`` is the PF
    with the UKF's G_box random walk (1e-4 W/K per tick) in place of its default jitter (1e-3);
    The filter alone (its steps replayed on the closed loop's readings and commands) is printed
    for EnKF and PF: the closed loop minus the floor on an idle machine;
(d) filterpy's EnsembleKalmanFilter (one per run, interpreted) on a few runs against the batched
    EnKF fed the same draws: time per run and the largest difference.
"""

from __future__ import annotations

import time

import benchtools
import numpy as np

from twinbench.analysis import metrics
from twinbench.baselines import ensemble, particle
from twinbench.engines import harness
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import approach
from twinbench.estimators.base import ReadingEstimator, TickEstimator
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario


def accuracy(trace: Trace) -> str:
    se = metrics.switch_errors(trace)
    mean, lo, hi = metrics.bootstrap_mean_ci(np.abs(se.error), se.run, np.random.default_rng(0))
    rmse = float(np.sqrt(np.mean((trace.perceived_t - trace.true_t) ** 2)))
    return (
        f"mean|err| {mean:.4f} [{lo:.4f}, {hi:.4f}]  rmse(all ticks) {rmse:.4f}  "
        f"mean σ {float(np.nanmean(trace.perceived_sigma)):.4f}"
    )


def alone(scenario: Scenario, est: TickEstimator, trace: Trace, rngs_seed: int = 0) -> tuple[float, float]:
    """Wall time of the estimator's own steps replayed on the trace's readings and held commands
    (the closed loop's streams, so the estimates must reproduce the trace's), and max |Δx|."""
    init = lambda n: est.init_random(harness.estimator_streams(rngs_seed, np.arange(n)))  # type: ignore[attr-defined]
    wall, out = benchtools.replay_steps(scenario, est, trace, init)
    return wall, float(np.max(np.abs(out - trace.perceived_t)))


def run_est(scenario: Scenario, est: TickEstimator, runs: np.ndarray) -> Trace:
    return harness.run_tick(scenario, est, runs, 0)


def main() -> None:
    parser = benchtools.parser(__doc__)
    parser.add_argument("--counts", default="10,30,100,300")
    parser.add_argument("--filterpy-runs", type=int, default=3)
    args = parser.parse_args()
    counts = [int(c) for c in args.counts.split(",") if c.strip()]
    print(benchtools.machine(load=True))
    scenario = paper_scenario(plants.paper())
    runs = np.arange(args.runs)
    t0 = time.perf_counter()
    short = paper_scenario(plants.paper(), 9.0)
    for est in (ensemble.make_enkf_n(short, 5), particle.make_pf_n(short, 5)):
        run_est(short, est, np.arange(1))
    print(f"kernel compile or cache load: {time.perf_counter() - t0:.2f} s")
    floor, _ = benchtools.best_of(
        args.repeats, lambda: run_est(scenario, ReadingEstimator(scenario.sensor.sigma_c), runs)
    )
    print(f"harness floor (truth 1 ms Euler + sensor + controller, reading as estimator): {floor:.3f} s")
    print(
        f"{args.runs} runs x {scenario.duration_s:g} s ({scenario.n_ticks} ticks), closed loop, best of {args.repeats}:"
    )
    for name in ("BKF", "BUKF", "MDTS", "EnKF", "PF"):
        a = approach(name)
        t, tr = benchtools.best_of(args.repeats, lambda: harness.run(scenario, a, args.runs, 0))
        verdict = ""
        if name in ("EnKF", "PF"):
            est = a.make_estimator(scenario)
            t_alone, dev = min(alone(scenario, est, tr) for _ in range(args.repeats))
            verdict = (
                f"  target <= 5 s {'met' if t <= 5.0 else 'NOT met'}; filter alone {t_alone:.3f} s "
                f"({1e6 * t_alone / (args.runs * scenario.n_ticks):.2f} µs per run-tick, replay max |Δx| {dev:.0e})"
            )
        print(f"  {name:<5} {t:7.3f} s  {accuracy(tr)}{verdict}")
    print("by member / particle count (one closed loop each):")
    for n in counts:
        for label, est in (
            ("EnKF", ensemble.make_enkf_n(scenario, n)),
            ("PF", particle.make_pf_n(scenario, n)),
            ("PF-rw", particle.make_pf_n(scenario, n, g_box_jitter_w_per_k=None)),
        ):
            t, tr = benchtools.best_of(1, lambda: run_est(scenario, est, runs))
            print(
                f"  {label:<5} N={n:<5} {t:7.3f} s ({1e6 * (t - floor) / (args.runs * scenario.n_ticks):6.2f} µs "
                f"per run-tick over the floor)  {accuracy(tr)}"
            )
    k = args.filterpy_runs
    if k > 0:
        fast = ensemble.make_enkf_n(scenario, ensemble.DEFAULT_MEMBERS)
        t_ref, ref = benchtools.best_of(1, lambda: run_est(scenario, ensemble.FilterpyEnKF(fast), np.arange(k)))
        t_fast, mine = benchtools.best_of(1, lambda: run_est(scenario, fast, np.arange(k)))
        same = bool((ref.command == mine.command).all())
        print(
            f"filterpy EnsembleKalmanFilter, {k} runs: {t_ref:.2f} s ({t_ref / k:.2f} s per run) vs batched "
            f"{t_fast:.3f} s; same heater commands: {same}; max |Δx| "
            f"{float(np.max(np.abs(ref.perceived_t - mine.perceived_t))):.1e} °C"
        )


if __name__ == "__main__":
    main()
