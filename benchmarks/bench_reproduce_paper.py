"""Benchmark: the whole ``reproduce paper`` protocol — PT, UAPT, UADT, MDTS × 100 runs × 2500 s,
1 ms Euler steps in the paper's semantics (2.5 million steps per run, 10⁹ run-steps in all).

Run:  python benchmarks/bench_reproduce_paper.py [--runs 100] [--repeats 3]

Prints the compile/load time of the kernel, the wall time of each approach and of the protocol
(simulation only, and with the results folder written). Target (issue 2): at most 10 s wall on
the 2-core machine. For scale, the authors' Java implementation takes 103–138 s per approach.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import benchtools

from twinbench.estimators.approaches import PAPER_APPROACHES, approach
from twinbench.studies import paper as reproduce
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario


def main() -> None:
    args = benchtools.parser(__doc__).parse_args()

    print(benchtools.machine())
    scenario = paper_scenario(plants.paper())
    chosen = tuple(approach(a) for a in PAPER_APPROACHES)
    benchtools.warm_up("MDTS")

    best = float("inf")
    for rep in range(args.repeats):
        t0 = time.perf_counter()
        traces, summary, timings = reproduce.run_protocol(scenario, chosen, args.runs, 0)
        sim = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            reproduce.write_folder(Path(tmp) / "out", traces, summary, {"bench": True}, 0, ["bench"])
        total = time.perf_counter() - t0
        best = min(best, total)
        per = ", ".join(f"{k} {v:.2f} s" for k, v in timings.items())
        print(f"repeat {rep}: simulation {sim:.2f} s ({per}); with results folder {total:.2f} s")
    print(
        f"best of {args.repeats}: {best:.2f} s for {len(chosen)} approaches x {args.runs} runs x "
        f"{scenario.duration_s:g} s (target <= 10 s)"
    )


if __name__ == "__main__":
    main()
