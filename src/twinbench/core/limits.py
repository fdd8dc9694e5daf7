"""Resource bounds: what a command will cost, estimated before it starts.

Every command that simulates calls :func:`check` with its :class:`Work` before computing anything.
Work that cannot fit in memory, or that would run for days, is refused with one line that says the
estimate, the limit and what to change; work that will take more than an hour is announced on
stderr (one line) and then runs.

The estimates are deliberately rough (they bound, they do not predict):

* memory: every closed-loop run keeps, per control tick and per (approach, detector) pair, the
  trace of :class:`twinbench.engines.harness.Trace` (11 arrays, ~90 bytes), the working arrays of the
  engines (about as much again) and the text of ``uncertainty.csv`` (~60 bytes a row):
  :data:`BYTES_PER_RUN_TICK`;
* time: the compiled engines advance ~2 x 10^8 run-steps per second on two cores
  (``benchmarks/bench_reproduce_paper.py``: 10^9 run-steps in 4.7 s); per-run Python filters
  (filterpy's KF and UKF) are slower, so :data:`RUN_STEPS_PER_S` is taken at half that.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

from twinbench.core.errors import TwinbenchError

BYTES_PER_RUN_TICK = 256
"""Memory held per run, control tick and (approach, detector) pair (see the module docstring)."""
RUN_STEPS_PER_S = 1e8
"""Solver steps (one run, one 1 ms Euler step, say) per second assumed for the time estimate."""
MEMORY_FRACTION = 0.5
"""Work is refused when its memory estimate exceeds this fraction of the machine's memory."""
WARN_HOURS = 1.0
"""Estimated hours above which a one-line notice is printed before the work starts."""
REFUSE_HOURS = 48.0
"""Estimated hours above which the work is refused (it would not finish in any sensible session)."""
MAX_STEPS_PER_TICK = 10_000_000
"""Most solver steps per control period: 0.3 µs steps for the 3 s incubator tick. A finer step adds
nothing the exact (ZOH) solver does not give, and only makes a run endless."""


def machine_memory_bytes() -> int:
    """Physical memory of this machine (bytes); 8 GiB where the platform does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return 8 << 30


@dataclass(frozen=True)
class Work:
    """What a command is about to compute."""

    what: str
    """Names the work in messages (e.g. the experiment file)."""
    runs: int
    """Monte Carlo runs (or samples) held at once, summed over grid points."""
    ticks: int
    """Control ticks (or time points) stored per run."""
    series: int
    """(approach, detector) pairs (or stored series) per run."""
    steps: int
    """Solver steps per run and series (time cost)."""
    bytes_per_item: int = BYTES_PER_RUN_TICK
    """Memory per run, tick and series."""


def _gib(n: float) -> str:
    return f"{n / (1 << 30):.3g} GiB"


def check(work: Work, memory_bytes: int | None = None) -> float:
    """Refuse ``work`` that cannot fit (one-line :class:`TwinbenchError`), announce long work on
    stderr; returns the estimated hours."""
    total = machine_memory_bytes() if memory_bytes is None else memory_bytes
    need = float(work.runs) * float(work.ticks) * float(work.series) * work.bytes_per_item
    if need > MEMORY_FRACTION * total:
        raise TwinbenchError(
            f"{work.what}: needs about {_gib(need)} of memory ({work.runs} runs x {work.ticks} ticks x "
            f"{work.series} series), more than {MEMORY_FRACTION:.0%} of this machine's {_gib(total)}; "
            "use fewer runs or a shorter duration_s, or split the runs over several seeds"
        )
    hours = float(work.runs) * float(work.series) * float(work.steps) / RUN_STEPS_PER_S / 3600.0
    if hours > REFUSE_HOURS:
        raise TwinbenchError(
            f"{work.what}: about {hours:.3g} h of computing ({work.runs} runs x {work.series} series x "
            f"{work.steps:.3g} solver steps), over the {REFUSE_HOURS:g} h limit; use fewer runs, a shorter "
            "duration_s or a larger solver_step_s"
        )
    if hours > WARN_HOURS:
        print(f"note: {work.what}: this will take roughly {hours:.1f} h", file=sys.stderr, flush=True)
    return hours


def check_steps_per_tick(control_period_s: float, solver_step_s: float) -> None:
    """Refuse a solver step finer than :data:`MAX_STEPS_PER_TICK` steps per control period."""
    steps = control_period_s / solver_step_s
    if steps > MAX_STEPS_PER_TICK:
        raise TwinbenchError(
            f"solver_step_s={solver_step_s!r} gives {steps:.3g} solver steps per {control_period_s:g} s "
            f"control period; at most {MAX_STEPS_PER_TICK:.0e} are supported"
        )
