"""twinbench.detectors.base: the per-tick logic (compiled) and the latching alarm in closed loop."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from twinbench.analysis import alarms
from twinbench.core.errors import TwinbenchError
from twinbench.core.uncertain import consistency_arrays
from twinbench.detectors import base as detectors
from twinbench.detectors.base import CONSISTENCY, CUSUM, NIS, NONE, detector_tick
from twinbench.engines import harness
from twinbench.estimators.approaches import approach
from twinbench.system import faults, plants
from twinbench.system.scenario import paper_scenario

NAN = float("nan")


pytestmark = pytest.mark.usefixtures("one_numba_thread")


def tick(
    det: detectors.Detector,
    prior_x,
    prior_sigma,
    reading,
    sigma_reading,
    innovation_var=None,
    count=0,
    g_pos=0.0,
    g_neg=0.0,
):
    s = innovation_var if innovation_var is not None else prior_sigma**2 + sigma_reading**2
    return detector_tick(
        det.kind,
        det.p1,
        det.p2,
        det.n_consecutive,
        float(prior_x),
        float(prior_sigma),
        float(reading),
        float(sigma_reading),
        float(s),
        count,
        g_pos,
        g_neg,
    )


def run_sequence(det: detectors.Detector, signals) -> list[bool]:
    """Feed (prior_x, prior_sigma, reading, sigma_reading, S) tuples; the alarm flag per tick."""
    count, gp, gn = 0, 0.0, 0.0
    out = []
    for px, ps, y, sy, s in signals:
        a, count, gp, gn = detector_tick(det.kind, det.p1, det.p2, det.n_consecutive, px, ps, y, sy, s, count, gp, gn)
        out.append(bool(a))
    return out


# ---------------------------------------------------------------------------------------------
# the consistency degree


def test_crisp_equal_values_are_consistent():
    assert consistency_arrays(np.array([30.0]), np.array([0.0]), np.array([30.0]), np.array([0.0]))[0] == 1.0
    assert detectors.consistency_degree(30.0, 0.0, 30.0, 0.0, 2.0) == 1.0
    det = detectors.consistency(n_consecutive=1)
    alarm, count, _, _ = tick(det, 30.0, 0.0, 30.0, 0.0)
    assert not alarm and count == 0


def test_identical_intervals_have_degree_one():
    assert detectors.consistency_degree(30.0, 0.2, 30.0, 0.2, 2.0) == 1.0
    assert consistency_arrays(np.array([30.0]), np.array([0.2]), np.array([30.0]), np.array([0.2]), 2.0)[0] == 1.0
    # containment is also degree 1
    assert detectors.consistency_degree(30.0, 1.0, 30.1, 0.1, 2.0) == 1.0


def test_disjoint_and_touching_intervals_have_degree_zero():
    assert detectors.consistency_degree(30.0, 0.1, 31.0, 0.1, 2.0) == 0.0
    assert detectors.consistency_degree(30.0, 0.25, 31.0, 0.25, 2.0) == 0.0  # [29.5, 30.5] and [30.5, 31.5]
    got = consistency_arrays(
        np.array([30.0, 30.0]), np.array([0.1, 0.25]), np.array([31.0, 31.0]), np.array([0.1, 0.25])
    )
    assert got.tolist() == [0.0, 0.0]


def test_partial_overlap_is_intersection_over_union():
    # [29, 31] and [30, 32]: intersection 1, union 3
    assert detectors.consistency_degree(30.0, 0.5, 31.0, 0.5, 2.0) == pytest.approx(1.0 / 3.0, rel=1e-15)


finite = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False)
sigma = st.one_of(st.just(0.0), st.floats(min_value=0.0, max_value=10.0, allow_nan=False))


@given(xa=finite, sa=sigma, xb=finite, sb=sigma, k=st.floats(min_value=0.5, max_value=4.0))
def test_consistency_degree_matches_consistency_arrays(xa, sa, xb, sb, k):
    scalar = detectors.consistency_degree(xa, sa, xb, sb, k)
    vector = consistency_arrays(np.array([xa]), np.array([sa]), np.array([xb]), np.array([sb]), k)[0]
    assert 0.0 <= scalar <= 1.0
    assert scalar == pytest.approx(float(vector), rel=1e-12, abs=1e-15)


# ---------------------------------------------------------------------------------------------
# detector_tick: consistency and n consecutive


def test_consistency_alarm_at_first_inconsistent_tick_with_n1():
    det = detectors.consistency(k=2.0, r=0.05, n_consecutive=1)
    alarm, count, gp, gn = tick(det, 30.0, 0.1, 35.0, 0.1)
    assert alarm and count == 1 and gp == 0.0 and gn == 0.0


def test_consistency_counting_resets_on_a_consistent_tick():
    det = detectors.consistency(n_consecutive=3)
    bad = (30.0, 0.1, 35.0, 0.1, 0.02)
    good = (30.0, 0.1, 30.0, 0.1, 0.02)
    seq = [bad, bad, good, bad, bad, bad, bad]
    assert run_sequence(det, seq) == [False, False, False, False, False, True, True]
    # the count itself
    _, c, _, _ = tick(det, *bad[:4], count=2)
    assert c == 3
    _, c, _, _ = tick(det, *good[:4], count=2)
    assert c == 0


def test_consistency_threshold_r_inclusive():
    # degree exactly 1/3 <= r = 1/3 is inconsistent; r slightly below is not
    alarm, _, _, _ = tick(detectors.consistency(r=1.0 / 3.0, n_consecutive=1), 30.0, 0.5, 31.0, 0.5)
    assert alarm
    alarm, _, _, _ = tick(detectors.consistency(r=0.3, n_consecutive=1), 30.0, 0.5, 31.0, 0.5)
    assert not alarm


# ---------------------------------------------------------------------------------------------
# NIS


def test_nis_gate():
    det = detectors.nis(n_consecutive=1)
    assert det.p1 == pytest.approx(6.634896601021213, rel=1e-12)  # chi2(1) 0.99 quantile
    alarm, count, _, _ = tick(det, 30.0, 0.0, 32.6, 1.0, innovation_var=1.0)  # 6.76 > 6.635
    assert alarm and count == 1
    alarm, count, _, _ = tick(det, 30.0, 0.0, 32.5, 1.0, innovation_var=1.0)  # 6.25
    assert not alarm and count == 0
    alarm, _, _, _ = tick(det, 30.0, 0.0, 27.4, 1.0, innovation_var=1.0)  # sign does not matter
    assert alarm
    # the innovation variance scales the statistic
    alarm, _, _, _ = tick(det, 30.0, 0.0, 32.6, 1.0, innovation_var=4.0)
    assert not alarm


def test_nis_consecutive_and_reset():
    det = detectors.nis(gate=4.0, n_consecutive=3)
    hi = (0.0, 1.0, 3.0, 1.0, 1.0)
    lo = (0.0, 1.0, 0.5, 1.0, 1.0)
    assert run_sequence(det, [hi, hi, lo, hi, hi, hi]) == [False, False, False, False, False, True]


@pytest.mark.parametrize("s", [0.0, -1.0, NAN])
def test_nis_and_cusum_without_a_positive_innovation_variance_do_nothing(s):
    for det in (detectors.nis(n_consecutive=1), detectors.cusum(h=0.1)):
        alarm, count, gp, gn = tick(det, 30.0, 0.0, 40.0, 0.0, innovation_var=s, count=2, g_pos=0.5, g_neg=0.25)
        assert (alarm, count, gp, gn) == (False, 2, 0.5, 0.25)


# ---------------------------------------------------------------------------------------------
# CUSUM


def test_cusum_accumulates_a_positive_mean_shift():
    det = detectors.cusum(h=8.0, drift=0.5)
    seq = [(0.0, 1.0, 1.0, 0.0, 1.0)] * 30  # z = 1 every tick: g+ grows by 0.5
    flags = run_sequence(det, seq)
    assert flags.index(True) == 16  # g+ = 8.5 > 8 at the 17th tick (8.0 is not above h)
    a, _, gp, gn = tick(det, 0.0, 1.0, 1.0, 0.0, innovation_var=1.0, g_pos=2.0)
    assert not a and gp == 2.5 and gn == 0.0


def test_cusum_negative_shift_uses_g_minus():
    det = detectors.cusum(h=3.0, drift=0.5)
    a, _, gp, gn = tick(det, 0.0, 1.0, -2.0, 0.0, innovation_var=1.0)
    assert not a and gp == 0.0 and gn == 1.5
    flags = run_sequence(det, [(0.0, 1.0, -2.0, 0.0, 1.0)] * 5)
    assert flags == [False, False, True, True, True]  # g- = 1.5, 3.0 (not above), 4.5


def test_cusum_zero_mean_stays_quiet():
    det = detectors.cusum()
    seq = [(0.0, 1.0, (1.0 if i % 2 else -1.0), 0.0, 1.0) for i in range(2000)]
    assert not any(run_sequence(det, seq))
    seq = [(5.0, 1.0, 5.0, 0.0, 1.0)] * 2000  # z = 0
    assert not any(run_sequence(det, seq))


# ---------------------------------------------------------------------------------------------
# non-finite signals, the absent detector, construction


@pytest.mark.parametrize("name", ["consistency", "consistency-authors", "nis", "cusum"])
@pytest.mark.parametrize("prior, reading", [(NAN, 30.0), (30.0, NAN), (float("inf"), 30.0), (NAN, NAN)])
def test_non_finite_prior_or_reading_no_alarm(name, prior, reading):
    det = detectors.detector(name)
    alarm, count, gp, gn = tick(det, prior, 0.1, reading, 0.1, innovation_var=0.02, count=1, g_pos=7.9, g_neg=0.0)
    assert (alarm, count, gp, gn) == (False, 1, 7.9, 0.0)


def test_no_detector_never_alarms():
    det = detectors.no_detector()
    assert det.kind == NONE and det.name == "none"
    assert not tick(det, 0.0, 0.01, 100.0, 0.01)[0]


def test_detector_registry():
    assert detectors.detector("consistency").kind == CONSISTENCY
    a = detectors.detector("consistency-authors")
    assert (a.kind, a.p1, a.p2, a.n_consecutive) == (CONSISTENCY, 3.0, 0.1, 5)
    assert detectors.detector("nis").kind == NIS
    assert detectors.detector("cusum").kind == CUSUM
    assert set(detectors.DETECTORS) == set(detectors.DETECTOR_DESCRIPTIONS)


def test_unknown_detector():
    with pytest.raises(TwinbenchError) as info:
        detectors.detector("nope")
    msg = str(info.value)
    assert "nope" in msg and "consistency" in msg and "\n" not in msg


@pytest.mark.parametrize(
    "make",
    [
        lambda: detectors.consistency(k=0.0),
        lambda: detectors.consistency(r=1.0),
        lambda: detectors.consistency(r=-0.1),
        lambda: detectors.consistency(n_consecutive=0),
        lambda: detectors.nis(gate=0.0),
        lambda: detectors.nis(gate=float("nan")),
        lambda: detectors.cusum(h=0.0),
        lambda: detectors.cusum(drift=-1.0),
        lambda: detectors.Detector("x", CONSISTENCY, 2.0, 0.05, 0),
        lambda: detectors.Detector("x", CONSISTENCY, 2.0, 0.05, 1.5),
    ],
)
def test_detector_parameters_validate(make):
    with pytest.raises(TwinbenchError):
        make()


def test_detector_batch_equals_detector_tick():
    rng = np.random.default_rng(0)
    n = 17
    px, ps = rng.normal(30, 1, n), rng.uniform(0, 0.5, n)
    y = px + rng.normal(0, 1, n)
    s = ps**2 + 0.04
    px[3] = np.nan
    for det in (
        detectors.consistency(n_consecutive=2),
        detectors.nis(gate=1.0, n_consecutive=1),
        detectors.cusum(h=0.5),
    ):
        count = rng.integers(0, 3, n).astype(np.int64)
        gp, gn = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        expect = [
            detector_tick(
                det.kind, det.p1, det.p2, det.n_consecutive, px[r], ps[r], y[r], 0.2, s[r], int(count[r]), gp[r], gn[r]
            )
            for r in range(n)
        ]
        alarm = np.zeros(n, dtype=np.bool_)
        detectors.detector_batch(det.rule, px, ps, y, 0.2, s, detectors.BuiltinState(count, gp, gn), alarm)
        assert alarm.tolist() == [bool(e[0]) for e in expect]
        assert count.tolist() == [e[1] for e in expect]
        assert gp.tolist() == [e[2] for e in expect] and gn.tolist() == [e[3] for e in expect]


# ---------------------------------------------------------------------------------------------
# closed loop: the latching alarm


@pytest.fixture(scope="module")
def reference_scenario():
    """The paper's scenario with its reference fault at 600 s, shortened to 900 s."""
    sc = paper_scenario(plants.paper(), 900.0)
    return dataclasses.replace(sc, faults=(faults.reference_fault(),))


FAULT_TICK = 200  # 600 s / 3 s


def check_alarm_turns_heater_off(tr: harness.Trace) -> None:
    assert np.all(tr.alarm_tick > FAULT_TICK), tr.alarm_tick
    for r in range(tr.n_runs):
        a = tr.alarm_tick[r]
        assert np.all(tr.command[r, a:] == 0), r
        assert tr.command[r, :a].sum() > 0  # it was controlling before
        # and the broken box, heater off for good, ends cooler than at the alarm
        assert tr.true_t[r, -1] < tr.true_t[r, a]


@pytest.fixture(scope="module")
def mdts_consistency(reference_scenario):
    return harness.run(reference_scenario, approach("MDTS"), 3, 0, detectors.detector("consistency"))


def test_mdts_alarm_latches_heater_off(mdts_consistency):
    tr = mdts_consistency
    assert tr.detector == "consistency" and tr.fault == "insulation_loss"
    check_alarm_turns_heater_off(tr)


def test_mdts_stops_fusing_after_alarm(mdts_consistency):
    tr = mdts_consistency
    assert alarms.stopped_fusing(tr) is True
    for r in range(tr.n_runs):
        a = tr.alarm_tick[r]
        assert np.all(np.isnan(tr.sigma_fused[r, a:]))
        assert np.all(tr.syncs[r, a:] == 0)
        assert np.all(np.isfinite(tr.sigma_fused[r, :a]))  # fused up to its alarm
        assert tr.syncs[r, :a].sum() > 0
        # after the alarm MDTS perceives its own twin
        assert np.array_equal(tr.perceived_t[r, a:], tr.model_t[r, a:])
        assert np.array_equal(tr.perceived_sigma[r, a:], tr.sigma_model[r, a:])


def test_mdts_without_detector_keeps_heating_on_the_fault(reference_scenario):
    tr = harness.run(reference_scenario, approach("MDTS"), 2, 0)
    assert np.all(tr.alarm_tick == -1) and tr.detector == "none"
    assert np.all(tr.command[:, FAULT_TICK:].sum(axis=1) > 0)


@pytest.mark.parametrize("name, runs", [("BKF", 3), ("KF", 2)])
def test_kalman_nis_alarm_latches_heater_off(reference_scenario, name, runs):
    sc = dataclasses.replace(reference_scenario, duration_s=750.0)
    tr = harness.run(sc, approach(name), runs, 0, detectors.detector("nis"))
    assert tr.detector == "nis"
    check_alarm_turns_heater_off(tr)


@pytest.mark.parametrize("name", ["GT", "PT", "UAPT"])
def test_detector_on_an_approach_without_a_model(short_paper_scenario, name):
    with pytest.raises(TwinbenchError) as info:
        harness.run(short_paper_scenario(30.0), approach(name), 1, 0, detectors.detector("consistency"))
    assert name in str(info.value)
    # the absent detector is fine
    harness.run(short_paper_scenario(30.0), approach(name), 1, 0, detectors.no_detector())


@pytest.mark.parametrize("name", ["consistency", "consistency-authors", "nis"])
def test_fault_free_mdts_no_false_alarms(name):
    sc = paper_scenario(plants.paper(), 900.0)
    tr = harness.run(sc, approach("MDTS"), 3, 0, detectors.detector(name))
    assert np.all(tr.alarm_tick == -1)
    assert alarms.stopped_fusing(tr) is None
    assert alarms.false_alarm_summary(tr)["false_alarms"] == 0


def test_alarm_tick_is_reproducible_and_batch_independent(reference_scenario):
    det = detectors.detector("consistency")
    whole = harness.run_paper(reference_scenario, approach("MDTS"), np.arange(3), 5, det)
    alone = harness.run_paper(reference_scenario, approach("MDTS"), np.array([2]), 5, det)
    assert whole.alarm_tick[2] == alone.alarm_tick[0]
    assert np.array_equal(whole.command[2], alone.command[0])
    assert math.isfinite(float(whole.alarm_tick[2])) and whole.alarm_tick[2] > FAULT_TICK


def test_nis_gate_constant_is_scipys_chi2_quantile() -> None:
    from scipy.stats import chi2

    from twinbench.detectors import base as det_base

    assert det_base.CHI2_1_099 == float(chi2.ppf(0.99, 1))
