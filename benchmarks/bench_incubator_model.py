"""Benchmark: the incubator on its own lock-step kernel against the incubator as a plant model on the
generic paper-semantics kernel (:mod:`twinbench.engines.model_loop`): same seeds, same numbers
(``tests/test_incubator_model.py``), so the only question is time.

Run:  python benchmarks/bench_incubator_model.py [--runs 100] [--duration 2500] [--repeats 3] [--preset paper]

Prints, per approach (PT, UADT, MDTS), the best wall and CPU time (all threads) of each engine, in
ns per run-step, after one warm-up call that compiles or loads both kernels.
"""

from __future__ import annotations

import time

import benchtools
import numpy as np

from twinbench.engines import harness, model_loop
from twinbench.estimators.approaches import approach
from twinbench.system import plants
from twinbench.system.incubator_model import from_scenario
from twinbench.system.scenario import paper_scenario


def main() -> None:
    parser = benchtools.parser(__doc__)
    parser.add_argument("--duration", type=float, default=2500.0)
    parser.add_argument("--preset", default="paper")
    args = parser.parse_args()
    print(f"{benchtools.machine()}; preset {args.preset}, {args.runs} runs x {args.duration:g} s")
    sc = paper_scenario(plants.preset(args.preset), args.duration)
    msc = model_loop.ModelScenario(from_scenario(sc), args.duration, sc.reliability_limit_c)
    steps = args.runs * sc.n_steps
    t0 = time.perf_counter()
    for name in ("PT", "UADT", "MDTS"):
        harness.run(paper_scenario(sc.plant, 30.0), approach(name), 2, 0)
        model_loop.run(model_loop.ModelScenario(msc.model, 30.0, msc.reliability_limit), approach(name), 2, 0)
    print(f"compile or cache load of both engines: {time.perf_counter() - t0:.1f} s")
    print(f"{'approach':<8} {'lockstep wall/CPU ns':>22} {'model wall/CPU ns':>20} {'ratio (wall)':>13}")
    for name in ("PT", "UADT", "MDTS"):
        a = approach(name)
        ref = harness.run(sc, a, args.runs, 0)
        new = model_loop.run(msc, a, args.runs, 0)
        same = all(
            np.array_equal(np.asarray(getattr(ref, f)), np.asarray(getattr(new, f)), equal_nan=True)
            for f in ("perceived_t", "perceived_sigma", "command", "syncs")
        )
        lw, lc = benchtools.best_wall_cpu(args.repeats, lambda a=a: harness.run(sc, a, args.runs, 0))
        mw, mc = benchtools.best_wall_cpu(args.repeats, lambda a=a: model_loop.run(msc, a, args.runs, 0))
        print(
            f"{name:<8} {1e9 * lw / steps:10.2f} / {1e9 * lc / steps:6.2f}   {1e9 * mw / steps:9.2f} / "
            f"{1e9 * mc / steps:6.2f}   {mw / lw:10.2f}x  {'same numbers' if same else 'NUMBERS DIFFER'}"
        )


if __name__ == "__main__":
    main()
