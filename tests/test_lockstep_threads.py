"""The lock-step kernel's driver: fixed-width lanes with a padded tail, runs split over threads.

:func:`twinbench.engines.lockstep.run_lockstep` must give the same bits as the previous kernel
(:func:`~twinbench.engines.lockstep.run_lockstep_reference`, blocks of 8 runs over numba's
``prange``) whatever the number of runs (a multiple of the lane width or not: the tail block is
padded with copies of its first run, whose results are discarded) and whatever the thread split.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twinbench import detectors
from twinbench.engines import harness, lockstep
from twinbench.engines.threads import default_threads, run_split, shares
from twinbench.estimators.approaches import approach
from twinbench.system import faults, plants
from twinbench.system.scenario import paper_scenario


def _inputs(name: str, n_runs: int, fault: bool) -> tuple[object, ...]:
    """The kernel arguments harness.run_paper builds (a short paper scenario; with ``fault`` an open
    lid, a sensor bias and the CUSUM detector), captured from its call."""
    sc = paper_scenario(plants.paper(), 60.0)
    if fault:
        sc = dataclasses.replace(
            sc,
            faults=(faults.LidOpen(start_s=20.0, end_s=40.0, g_box_factor=3.0), faults.SensorBias(30.0, 1.0)),
            reliability_limit_c=0.02,
        )
    seen: list[tuple[object, ...]] = []
    kernel = lockstep.run_lockstep

    def spy(*args: object, **kw: object) -> None:
        seen.append(args)
        kernel(*args, **kw)  # type: ignore[arg-type]

    lockstep.run_lockstep = spy  # type: ignore[assignment]
    try:
        harness.run_paper(sc, approach(name), np.arange(n_runs), 3, detectors.cusum() if fault else None)
    finally:
        lockstep.run_lockstep = kernel  # type: ignore[assignment]
    return seen[-1]


def _writable(spec: tuple[object, ...]) -> tuple[object, ...]:
    """A copy of a kernel argument record with every array a fresh writable copy: the reference
    kernel then compiles once, not a second time for the one-run inputs (harness.run_paper's
    ``ascontiguousarray(broadcast_to(...))`` of a single run is the read-only view itself)."""
    return type(spec)(*(np.array(a) if isinstance(a, np.ndarray) else a for a in spec))


def _fresh(out: lockstep.LockstepOut) -> lockstep.LockstepOut:
    return lockstep.LockstepOut(*(np.full_like(a, 7) for a in out))


@pytest.mark.parametrize("name", ["MDTS", "UADT", "PT"])
@pytest.mark.parametrize("n_runs", [1, 15, 16, 17, 37])
def test_run_lockstep_equals_the_reference_kernel_whatever_the_split(name: str, n_runs: int) -> None:
    plant, twin, loop, sens, det, out = _inputs(name, n_runs, fault=name == "MDTS")
    ref = _fresh(out)
    ref.resets[:] = 0
    lockstep.run_lockstep_reference(*(_writable(a) for a in (plant, twin, loop, sens, det)), ref)  # type: ignore[arg-type]
    if name == "MDTS":  # the case exercises resets, the parameter changes and latching alarms
        assert ref.resets.sum() > 0 and (ref.alarm_tick >= 0).any()
    for threads in (1, 2, 3):
        got = _fresh(out)
        got.resets[:] = 0
        lockstep.run_lockstep(plant, twin, loop, sens, det, got, threads=threads)
        for field, a, b in zip(lockstep.LockstepOut._fields, got, ref, strict=True):
            assert np.array_equal(a, b, equal_nan=True), (name, n_runs, threads, field)


def test_shares_cover_the_range_once_in_order() -> None:
    for n in range(0, 12):
        for k in range(1, 5):
            parts = shares(n, k) if n else []
            flat = [i for a, b in parts for i in range(a, b)]
            assert flat == list(range(n))
            if parts:
                sizes = [b - a for a, b in parts]
                assert len(parts) == min(n, k) and max(sizes) - min(sizes) <= 1 and min(sizes) >= 1
    assert default_threads() >= 1


def test_run_split_raises_a_share_error_after_all_shares_ran() -> None:
    done: list[int] = []

    def work(a: int, b: int) -> None:
        done.append(a)
        if a == 0:
            raise ValueError("first share")

    with pytest.raises(ValueError, match="first share"):
        run_split(6, 3, work)
    assert sorted(done) == [0, 2, 4]
