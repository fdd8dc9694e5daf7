"""Benchmark: the Kalman baselines KF, UKF (filterpy), BKF (numpy batch) and BUKF (compiled batch), 100 runs × 2500 s.

Run:  python benchmarks/bench_kf.py [--runs 100] [--repeats 3]

Prints, for each filter, (a) the closed-loop wall time of ``harness.run`` on the paper preset
(true plant at 1 ms Euler steps + sensor + filter + controller) and (b) the filter alone: its
``step`` calls replayed on the readings and heater commands recorded in (a) (the replay is checked
to reproduce the closed-loop estimates). The harness floor — the same closed loop with the
reading itself as the estimator — is printed too, so (a) − floor is the filter's share.
Targets: BKF handles the 100 runs in under 0.5 s (issue 3); BUKF's closed loop takes at most 1.5 s
and equals the filterpy UKF within 1e-9 (issue 16; the agreement is printed as max |ΔUKF|).
"""

from __future__ import annotations

import benchtools
import numpy as np

from twinbench.engines import harness
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import approach
from twinbench.estimators.base import ReadingEstimator, TickEstimator
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario


def replay(scenario: Scenario, est: TickEstimator, trace: Trace) -> tuple[float, np.ndarray]:
    """Wall time of the estimator's steps on the trace's readings and held commands; its estimates."""
    return benchtools.replay_steps(scenario, est, trace, est.init)


def main() -> None:
    args = benchtools.parser(__doc__).parse_args()
    print(benchtools.machine())
    scenario = paper_scenario(plants.paper())
    runs = np.arange(args.runs)
    benchtools.warm_up("BKF")

    floor, _ = benchtools.best_of(
        args.repeats, lambda: harness.run_tick(scenario, ReadingEstimator(scenario.sensor.sigma_c), runs, 0)
    )
    print(f"harness floor (truth 1 ms Euler + sensor + controller, reading as estimator): {floor:.3f} s")
    print(f"{args.runs} runs x {scenario.duration_s:g} s ({scenario.n_ticks} ticks):")
    closed_of: dict[str, tuple[float, Trace]] = {}
    for name in ("BKF", "BUKF", "KF", "UKF"):
        a = approach(name)
        reps = args.repeats if name in ("BKF", "BUKF") else 1
        closed, trace = benchtools.best_of(reps, lambda: harness.run(scenario, a, args.runs, 0))
        est = a.make_estimator(scenario)
        alone = float("inf")
        for _ in range(reps):
            t, x = replay(scenario, est, trace)
            alone = min(alone, t)
        dev = float(np.max(np.abs(x - trace.perceived_t)))
        print(
            f"  {name:<4} closed loop {closed:7.3f} s (floor {floor:.3f} s + filter ~{closed - floor:.3f} s); "
            f"filter alone {alone:7.3f} s ({1e6 * alone / (args.runs * scenario.n_ticks):.2f} µs per run-tick); "
            f"replay max |Δx| {dev:.1e}"
        )
        closed_of[name] = (closed, trace)
        if name == "BKF":
            print(
                f"       BKF target < 0.5 s: filter alone {'met' if alone < 0.5 else 'NOT met'}, "
                f"closed loop {'met' if closed < 0.5 else 'NOT met'}"
            )
    (t_fast, fast), (t_ref, ref) = closed_of["BUKF"], closed_of["UKF"]
    same = bool((fast.command == ref.command).all())
    delta = float(np.max(np.abs(fast.perceived_t - ref.perceived_t)))
    print(
        f"  BUKF vs UKF: closed loop {t_fast:.3f} s vs {t_ref:.3f} s ({t_ref / t_fast:.1f}x), target <= 1.5 s "
        f"{'met' if t_fast <= 1.5 else 'NOT met'}; same heater commands: {same}; max |ΔUKF| {delta:.1e} °C"
    )


if __name__ == "__main__":
    main()
