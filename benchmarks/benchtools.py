"""What the benchmark scripts share: the machine line, best-of timing, the kernel warm-up, and a
filter's own steps replayed on the readings and held commands of a closed loop.

Not a benchmark itself: the ``bench_*.py`` scripts import it (run as ``python benchmarks/bench_x.py``,
this folder is on ``sys.path``).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from twinbench.engines import harness
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import approach
from twinbench.estimators.base import TickEstimator
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario

T = TypeVar("T")


def parser(doc: str, runs: int = 100, repeats: int = 3) -> argparse.ArgumentParser:
    """A command line described by the first line of the script's docstring, with ``--runs`` and
    ``--repeats`` (the script adds its own options)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--runs", type=int, default=runs)
    ap.add_argument("--repeats", type=int, default=repeats)
    return ap


def machine(load: bool = False) -> str:
    """``machine: CPU, N cores, Python X.Y.Z`` (and the 1-minute load average when ``load``)."""
    text = f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
    text += f"Python {platform.python_version()}"
    return text + (f", load average {os.getloadavg()[0]:.2f}" if load else "")


def best_of(repeats: int, fn: Callable[[], T]) -> tuple[float, T]:
    """The best wall time of ``fn()`` over ``repeats`` calls, and the result of the last call."""
    best, result = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    assert result is not None
    return best, result


def best_wall_cpu(repeats: int, fn: Callable[[], Any]) -> tuple[float, float]:
    """Best wall and best CPU seconds (all threads of this process) of ``fn()`` over the repeats."""
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return wall, cpu


def warm_up(name: str) -> None:
    """One run of 3 s of the approach on the paper preset (numba compiles or loads its kernels);
    prints how long that took."""
    t0 = time.perf_counter()
    harness.run(paper_scenario(plants.paper(), 3.0), approach(name), 1, 0)
    print(f"kernel compile or cache load: {time.perf_counter() - t0:.2f} s")


def replay_steps(
    scenario: Scenario, est: TickEstimator, trace: Trace, init: Callable[[int], Any]
) -> tuple[float, np.ndarray]:
    """Wall time of ``init(n_runs)`` and the estimator's steps on the trace's readings and held
    commands (the command of the previous tick, none at tick 0); its estimates (runs × ticks)."""
    n, nt = trace.reading.shape
    held = np.concatenate([np.zeros((n, 1)), trace.command[:, :-1].astype(float)], axis=1)
    period = float(scenario.plant.control_period_s)
    out = np.empty((n, nt))
    t0 = time.perf_counter()
    state = init(n)
    for k in range(nt):
        state, e = est.step(state, trace.reading[:, k], held[:, k], 0.0 if k == 0 else period)
        out[:, k] = e.x
    return time.perf_counter() - t0, out
