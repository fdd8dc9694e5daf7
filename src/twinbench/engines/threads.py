"""Both cores for the compiled kernels: a range of independent work items split over a thread pool.

The kernels that use it (:func:`twinbench.engines.lockstep.run_lockstep`,
:func:`twinbench.engines.lockstep.advance_truth`) are serial ``nogil`` numba functions over a
range of blocks of runs; this module cuts the blocks into contiguous shares and runs one share per
thread of a :class:`concurrent.futures.ThreadPoolExecutor`. Runs are independent, so the numbers
are the same bits whatever the split (``tests/test_lockstep.py``). A serial kernel compiles in a
fraction of the time of numba's ``parallel=True`` (parfors) variant and needs no threading layer.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor


def default_threads() -> int:
    """The CPUs this process may run on (its affinity mask where the platform has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def shares(n_items: int, threads: int) -> list[tuple[int, int]]:
    """``n_items`` cut into at most ``threads`` contiguous (start, stop) shares, sizes differing by
    at most one, larger first; none empty."""
    k = max(1, min(threads, n_items))
    base, extra = divmod(n_items, k)
    out = []
    start = 0
    for i in range(k):
        stop = start + base + (1 if i < extra else 0)
        out.append((start, stop))
        start = stop
    return out


def run_split(n_items: int, threads: int | None, work: Callable[[int, int], None]) -> None:
    """Call ``work(start, stop)`` once per share of range(n_items) (:func:`shares`), on ``threads``
    threads (None: :func:`default_threads`). One share runs in the calling thread; the first
    exception of any share is raised after all have finished."""
    if n_items <= 0:
        return
    parts = shares(n_items, default_threads() if threads is None else threads)
    if len(parts) == 1:
        work(*parts[0])
        return
    with ThreadPoolExecutor(max_workers=len(parts) - 1) as pool:
        futures = [pool.submit(work, a, b) for a, b in parts[1:]]
        error: BaseException | None = None
        try:
            work(*parts[0])
        except BaseException as exc:  # re-raised below, after the other shares
            error = exc
        for f in futures:
            exc = f.exception()
            if error is None and exc is not None:
                error = exc
    if error is not None:
        raise error
