"""Trace consistency (paper Sec. 4.3.1) as a detector: known answers on synthetic signals, the same
alarm as the core operator on an engine's signals, and where it runs (per-tick engines only)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twinbench.core import trace
from twinbench.core.errors import TwinbenchError
from twinbench.detectors import base as detectors
from twinbench.engines import harness
from twinbench.estimators.approaches import approach
from twinbench.experiments import spec
from twinbench.system import plants
from twinbench.system.faults import reference_fault
from twinbench.system.scenario import paper_scenario


def _signals(tick: int, prior_x: np.ndarray, reading: np.ndarray) -> detectors.DetectorSignals:
    return detectors.DetectorSignals(
        tick=tick,
        time_s=3.0 * tick,
        reading=reading,
        sigma_reading=1.0,
        prior_x=prior_x,
        prior_sigma=np.ones_like(prior_x),
        innovation_var=np.full_like(prior_x, 2.0),
    )


def _alarms(det: detectors.TraceConsistency, prior_x: np.ndarray, reading: np.ndarray) -> np.ndarray:
    """Alarm of every tick (columns) and run (rows): the detector stepped tick by tick."""
    state = det.init(prior_x.shape[0])
    out = np.zeros(prior_x.shape, dtype=bool)
    for k in range(prior_x.shape[1]):
        state, out[:, k] = det.step(state, _signals(k, prior_x[:, k], reading[:, k]))
    return out


# intervals ±2σ = ±2: offset 0 -> degree 1; offset 2 -> [0,4] vs [2,6]: 1/3; offset 5 -> disjoint: 0
OFFSETS = np.array([[0.0, 0.0, 0.0, 0.0, 2.0, 5.0, 5.0, 5.0, 0.0, 0.0]])


def test_all_time_variant_alarms_at_the_first_instant_below_c() -> None:
    reading = np.zeros_like(OFFSETS)
    low = detectors.trace_consistency(c=0.3)  # degree 1/3 passes, 0 does not
    assert np.flatnonzero(_alarms(low, OFFSETS, reading)[0])[0] == 5
    high = detectors.trace_consistency(c=0.5)  # degree 1/3 fails already
    assert np.flatnonzero(_alarms(high, OFFSETS, reading)[0])[0] == 4


def test_windowed_variant_known_answer() -> None:
    # verdicts at c = 0.3: 1 1 1 1 1 0 0 0 1 1; window 4: shares from tick 3: 1 1 .75 .5 .25 .25 .5
    det = detectors.trace_consistency(c=0.3, window=4, min_share=0.5)
    got = _alarms(det, OFFSETS, np.zeros_like(OFFSETS))[0]
    assert np.flatnonzero(got).tolist() == [7, 8]
    ok, ev = trace.consistent_instants(OFFSETS, 1.0, 0.0, 1.0, c=0.3)
    share = trace.trailing_share(ok, ev, 4)[0]
    assert np.array_equal(got, (np.arange(10) >= 3) & (share < 0.5))


def test_all_time_share_variant() -> None:
    # window 0: the share over every tick so far: 5/6, 5/7, 5/8, 6/9, 7/10 from tick 5
    det = detectors.trace_consistency(c=0.3, window=0, min_share=0.7)
    assert np.flatnonzero(_alarms(det, OFFSETS, np.zeros_like(OFFSETS))[0]).tolist() == [7, 8]


def test_ticks_without_evidence_are_skipped() -> None:
    x = OFFSETS.copy()
    x[0, 5] = np.nan  # the first disjoint tick is not seen
    det = detectors.trace_consistency(c=0.3, window=4, min_share=0.6)
    # all seen: windows from tick 3: 1 1 .75 .5 .25 .25 .5
    assert np.flatnonzero(_alarms(det, OFFSETS, np.zeros_like(x))[0]).tolist() == [6, 7, 8, 9]
    # tick 5 unseen: 1 1 1 1 1 (-) 0 0 1 1 -> windows 1 1 (held: 1) .75 .5 .5 .5
    assert np.flatnonzero(_alarms(det, x, np.zeros_like(x))[0]).tolist() == [7, 8, 9]
    assert not _alarms(det, x[:, :3], np.zeros((1, 3))).any()  # fewer than `window` ticks seen


def test_runs_are_independent() -> None:
    x = np.vstack([OFFSETS, np.zeros_like(OFFSETS)])
    got = _alarms(detectors.trace_consistency(c=0.3), x, np.zeros_like(x))
    assert got[0, 5] and not got[1].any()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"c": 1.0}, "c must be in"),
        ({"window": -1}, "window must be"),
        ({"window": 2.5}, "window must be"),
        ({"min_share": 0.0}, "min_share must be"),
        ({"k": 0.0}, "k"),
    ],
)
def test_bad_settings_are_one_error(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(TwinbenchError, match=match):
        detectors.trace_consistency(**kwargs)  # type: ignore[arg-type]


def test_registered_beside_the_compiled_built_ins() -> None:
    assert set(detectors.DETECTORS) == {"consistency", "consistency-authors", "nis", "cusum"}
    for name in ("trace-consistency", "trace-window"):
        entry = detectors.REGISTRY.entry(name)
        assert entry.builtin and name in detectors.REGISTRY.names()
        assert isinstance(detectors.detector(name), detectors.TraceConsistency)
    w = detectors.detector("trace-window")
    assert (w.c, w.window, w.min_share, w.k) == (0.05, 20, 0.5, 2.0)
    # experiments pair it with per-tick approaches only (the lock-step kernels run DETECTORS)
    assert spec.runs_detector(approach("BKF"), "trace-window")
    assert not spec.runs_detector(approach("MDTS"), "trace-window")
    assert spec.runs_detector(approach("MDTS"), "consistency")


def test_in_the_per_tick_engine_it_alarms_where_the_operator_says() -> None:
    sc = dataclasses.replace(paper_scenario(plants.preset("incubator"), 900.0), faults=(reference_fault(),))
    det = detectors.trace_consistency(c=0.05, window=20, min_share=0.5)
    tr = harness.run(sc, approach("BKF"), 3, 27, det)
    assert np.all(tr.alarm_tick > 200)  # fault at 600 s = tick 200; nothing before it
    # the signals up to the alarm are the open-loop ones: recompute the first alarm from them
    ok, ev = trace.consistent_instants(tr.model_t, tr.sigma_model, tr.reading, tr.sigma_reading, c=0.05)
    share = trace.trailing_share(ok, ev, 20)
    full = np.cumsum(ev, axis=1) >= 20
    first = np.argmax(full & (share < 0.5), axis=1)
    assert np.array_equal(tr.alarm_tick, first)
    with pytest.raises(TwinbenchError, match="per-tick"):
        harness.run(sc, approach("MDTS"), 1, 27, det)
