"""The lock-step kernel's driver: fixed-width lanes with a padded tail, runs split over threads.

:func:`twinbench.engines.lockstep.run_lockstep` must give every run the bits it gets alone (its
own stream, a block of one padded with copies of it) whatever the number of runs in the batch (a
multiple of the lane width or not: the tail block is padded with copies of its first run, whose
results are discarded) and whatever the thread split. (That per-run result is also the generic
plant-model loop's, bit for bit: ``tests/test_incubator_model.py``.)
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


def _inputs(name: str, runs: np.ndarray, fault: bool) -> tuple[object, ...]:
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
        harness.run_paper(sc, approach(name), runs, 3, detectors.cusum() if fault else None)
    finally:
        lockstep.run_lockstep = kernel  # type: ignore[assignment]
    return seen[-1]


def _fresh(out: lockstep.LockstepOut) -> lockstep.LockstepOut:
    return lockstep.LockstepOut(*(np.full_like(a, 7) for a in out))


def _run(inputs: tuple[object, ...], threads: int) -> lockstep.LockstepOut:
    plant, twin, loop, sens, det, out = inputs
    got = _fresh(out)  # type: ignore[arg-type]
    got.resets[:] = 0
    lockstep.run_lockstep(plant, twin, loop, sens, det, got, threads=threads)  # type: ignore[arg-type]
    return got


@pytest.mark.parametrize("name", ["MDTS", "UADT", "PT"])
@pytest.mark.parametrize("n_runs", [1, 15, 16, 17, 37])
def test_run_lockstep_gives_each_run_its_own_result_whatever_the_batch_and_split(name: str, n_runs: int) -> None:
    fault = name == "MDTS"
    alone = [_run(_inputs(name, np.array([r]), fault), threads=1) for r in range(n_runs)]
    if fault:  # the case exercises resets, the parameter changes and latching alarms
        assert sum(int(a.resets.sum()) for a in alone) > 0 and any((a.alarm_tick >= 0).any() for a in alone)
    batch = _inputs(name, np.arange(n_runs), fault)
    for threads in (1, 2, 3):
        got = _run(batch, threads)
        for field in lockstep.LockstepOut._fields:
            a = getattr(got, field)
            for r in range(n_runs):
                assert np.array_equal(a[r], getattr(alone[r], field)[0], equal_nan=True), (
                    name,
                    n_runs,
                    threads,
                    field,
                    r,
                )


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
