"""Speed of the closed loop on every plant: wall time of 100 runs per approach, and per run-step.

    python benchmarks/bench_plants.py [--runs 100] [--repeats 1]

Prints, per plant and approach, the best wall time over the repeats, the run-steps (runs × solver
steps) and the nanoseconds per run-step, and per run-tick; the incubator's lock-step MDTS and its
per-tick BKF are the reference rows (the issue's target: a new plant's closed loop not more than
2× slower per run-step than the incubator's).
"""

from __future__ import annotations

import argparse
import time

from twinbench.engines import harness, model_loop
from twinbench.estimators.approaches import approach
from twinbench.system import plants


def _best(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--approaches", default="PT,UAPT,UADT,MDTS,UADT-L,MDTS-L,EKF,UKF")
    args = ap.parse_args()
    names = [a for a in args.approaches.split(",") if a]
    print(f"{'plant':<11} {'approach':<7} {'wall s':>8} {'run-steps':>11} {'ns/run-step':>12} {'us/run-tick':>12}")
    sc = harness.paper_scenario(plants.preset("paper"))
    for name in ("MDTS", "BKF"):
        a = approach(name)
        harness.run(sc, a, 2, 0)  # compile
        wall = _best(lambda a=a: harness.run(sc, a, args.runs, 0), args.repeats)
        steps = args.runs * sc.n_steps
        print(
            f"{'incubator':<11} {name:<7} {wall:8.2f} {steps:11.3g} {1e9 * wall / steps:12.1f} {1e6 * wall / (args.runs * sc.n_ticks):12.1f}"
        )
    for plant in ("water-tank", "three-tank"):
        msc = model_loop.default_scenario(plants.plant_model(plant))
        for name in names:
            a = approach(name)
            model_loop.run(msc, a, 2, 0)  # compile
            wall = _best(lambda a=a: model_loop.run(msc, a, args.runs, 0), args.repeats)
            steps = args.runs * msc.n_steps
            print(
                f"{plant:<11} {name:<7} {wall:8.2f} {steps:11.3g} {1e9 * wall / steps:12.1f} {1e6 * wall / (args.runs * msc.n_ticks):12.1f}"
            )


if __name__ == "__main__":
    main()
