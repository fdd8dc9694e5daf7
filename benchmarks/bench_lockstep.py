"""Benchmark: the incubator's paper-semantics kernel (:func:`run_lockstep`) on one thread and on
``--threads`` threads, in the same process, interleaved, best of ``--repeats``.

Run:  python benchmarks/bench_lockstep.py [--runs 100] [--duration 500] [--repeats 3]

For MDTS, UADT and PT (paper preset, dt = 1 ms) prints the CPU time per run-step on one thread and
on ``--threads`` threads, their ratio, and checks the outputs are bit-identical (the generic
plant-model kernel on the same runs: ``bench_incubator_model.py``). CPU time
is the steadier figure on a shared machine; the wall time of the threaded calls is printed too.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numba
import numpy as np

from twinbench.engines import harness, lockstep
from twinbench.estimators.approaches import approach
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario


def captured_inputs(scenario: Scenario, name: str, n: int) -> tuple[Any, ...]:
    """The arguments :func:`harness.run_paper` passes to the kernel (its output arrays included)."""
    seen: list[tuple[Any, ...]] = []
    kernel = lockstep.run_lockstep

    def spy(*args: Any, **kw: Any) -> None:
        seen.append(args)
        kernel(*args, **kw)

    lockstep.run_lockstep = spy  # type: ignore[assignment]
    try:
        harness.run_paper(scenario, approach(name), np.arange(n), 0)
    finally:
        lockstep.run_lockstep = kernel  # type: ignore[assignment]
    return seen[-1]


def fresh_out(out: lockstep.LockstepOut) -> lockstep.LockstepOut:
    return lockstep.LockstepOut(*(np.zeros_like(a) for a in out))


def timed(call: Any) -> tuple[float, float]:
    c0, t0 = time.process_time(), time.perf_counter()
    call()
    return time.process_time() - c0, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--duration", type=float, default=500.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    sc = paper_scenario(plants.paper(), args.duration)
    print(
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; numba threads "
        f"{numba.get_num_threads()}; {args.runs} runs x {sc.n_steps} steps; best of {args.repeats}"
    )
    for name in ("MDTS", "UADT", "PT"):
        plant, twin, loop, sens, det, out = captured_inputs(sc, name, args.runs)
        rs = args.runs * sc.n_steps
        best: dict[str, tuple[float, float]] = {}
        outs: dict[str, lockstep.LockstepOut] = {}
        calls = {
            "new 1 thread": lambda o: lockstep.run_lockstep(plant, twin, loop, sens, det, o, threads=1),
            f"new {args.threads} threads": lambda o: lockstep.run_lockstep(
                plant, twin, loop, sens, det, o, threads=args.threads
            ),
        }
        for _ in range(args.repeats):
            for label, call in calls.items():
                o = fresh_out(out)
                o.resets[:] = 0
                cpu, wall = timed(lambda: call(o))
                outs[label] = o
                if label not in best or cpu < best[label][0]:
                    best[label] = (cpu, wall)
        same = all(
            all(np.array_equal(a, b, equal_nan=True) for a, b in zip(outs[label], outs["new 1 thread"], strict=True))
            for label in calls
        )
        ref_cpu = best["new 1 thread"][0]
        for label, (cpu, wall) in best.items():
            print(
                f"{name:<5} {label:<16} {cpu / rs * 1e9:6.2f} ns CPU/run-step ({cpu:.2f} s CPU, {wall:.2f} s wall)"
                f"  1 thread/this CPU {ref_cpu / cpu:.2f}x"
            )
        print(f"{name:<5} outputs bit-identical across thread counts: {same}")
    print(f"load average after {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
