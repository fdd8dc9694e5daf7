"""Speed of the closed loop on every plant: wall time of 100 runs per approach, and per run-step.

    python benchmarks/bench_plants.py [--runs 100] [--repeats 1] [--approaches PT,...] [--plants ...] [--numpy]

Prints, per plant and approach, the best wall time over the repeats, the run-steps (runs × solver
steps), the nanoseconds per run-step (wall, and CPU time of all threads: on a shared machine the
CPU figure is the steadier one), per run-tick, and the **ratio to the incubator** per run-step: a
paper code (GT, PT, UAPT, UADT, MDTS) against the incubator's lock-step MDTS, a per-tick estimator
against the incubator's per-tick BKF. Issue 14's target: a new plant's closed loop not more than 2×
slower per run-step than the incubator's (ratio ≤ 2). The kernels are compiled (or loaded from the
cache) before the timing; the paper codes on a tank run the plant-specialised kernel
(:func:`twinbench.engines.model_loop.specialised_kernel`), the per-tick estimators the plant's
compiled tick loop (:mod:`twinbench.engines.tick_loop`), as the study does. ``--numpy`` adds, after
each per-tick estimator, a row ``NAME/np``: the same runs through the per-tick numpy loop (the
reference, ``stepwise=True``), timed alternately with it (best of the repeats each).
"""

from __future__ import annotations

import argparse

import benchtools
import numpy as np

from twinbench.engines import harness, model_loop
from twinbench.estimators.approaches import approach
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario


def _row(plant: str, name: str, wall: float, cpu: float, steps: int, ticks: int, ref: float | None) -> float:
    ns = 1e9 * wall / steps
    ratio = f"{ns / ref:7.2f}" if ref else f"{'ref':>7}"
    print(
        f"{plant:<11} {name:<7} {wall:8.2f} {steps:11.3g} {ns:12.1f} {1e9 * cpu / steps:12.1f} "
        f"{1e6 * wall / ticks:12.1f} {ratio}",
        flush=True,
    )
    return ns


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--approaches", default="PT,UAPT,UADT,MDTS,UADT-L,MDTS-L,EKF,UKF")
    ap.add_argument("--plants", default="water-tank,three-tank")
    ap.add_argument("--numpy", action="store_true", help="also time the per-tick numpy loop of the estimators")
    args = ap.parse_args()
    names = [a for a in args.approaches.split(",") if a]
    print(
        f"{'plant':<11} {'approach':<7} {'wall s':>8} {'run-steps':>11} {'ns/run-step':>12} "
        f"{'cpu ns/step':>12} {'us/run-tick':>12} {'ratio':>7}"
    )
    sc = paper_scenario(plants.preset("paper"))
    ref: dict[str, float] = {}
    for name in ("MDTS", "BKF"):
        a = approach(name)
        harness.run(sc, a, 2, 0)  # compile
        wall, cpu = benchtools.best_wall_cpu(args.repeats, lambda a=a: harness.run(sc, a, args.runs, 0))
        ref[name] = _row("incubator", name, wall, cpu, args.runs * sc.n_steps, args.runs * sc.n_ticks, None)
    for plant in [p for p in args.plants.split(",") if p]:
        msc = model_loop.default_scenario(plants.plant_model(plant))
        for name in names:
            a = approach(name)
            model_loop.run(msc, a, 2, 0)  # compile
            against = ref["MDTS"] if a.code is not None else ref["BKF"]
            work = (args.runs * msc.n_steps, args.runs * msc.n_ticks)
            if not (args.numpy and a.code is None):
                wall, cpu = benchtools.best_wall_cpu(args.repeats, lambda a=a: model_loop.run(msc, a, args.runs, 0))
                _row(plant, name, wall, cpu, *work, against)
                continue
            est, runs = a.make_model_estimator(msc.model), np.arange(args.runs)
            fns = (
                lambda a=a: model_loop.run(msc, a, args.runs, 0),
                lambda: model_loop.run_model(msc, name, None, est, runs, 0, stepwise=True),
            )
            best = [(float("inf"), float("inf"))] * 2
            for _ in range(args.repeats):  # interleaved: compiled, numpy, compiled, ...
                best = [tuple(map(min, b, benchtools.best_wall_cpu(1, fn))) for b, fn in zip(best, fns)]  # type: ignore[misc]
            _row(plant, name, *best[0], *work, against)
            _row(plant, f"{name}/np", *best[1], *work, against)


if __name__ == "__main__":
    main()
