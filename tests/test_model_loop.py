"""The generic closed loop on the tank plants: faults, the controller rule, streams, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import norm

from twinbench.core.errors import TwinbenchError
from twinbench.engines import model_loop as ml
from twinbench.estimators.approaches import approach
from twinbench.system import tanks


def _short(make, duration: float, **kw) -> ml.ModelScenario:  # type: ignore[no-untyped-def]
    m = make()
    return ml.ModelScenario(m, duration, m.reliability_limit, **kw)


@pytest.mark.parametrize(
    "make,fault",
    [
        (tanks.water_tank, "leak"),
        (tanks.water_tank, "stuck-valve"),
        (tanks.three_tank, "clogged-pipe"),
        (tanks.three_tank, "pump-loss"),
    ],
)
def test_faults_change_only_the_true_plant(make, fault) -> None:  # type: ignore[no-untyped-def]
    """UADT never reads the plant: with a fault its twin, commands and perceived values are unchanged;
    only the true state departs, and only after the fault time."""
    m = make()
    dur = 20.0 if m.name == "water-tank" else 120.0
    t_f = dur / 2
    a = approach("UADT")
    clean = ml.run(_short(make, dur), a, 2, 5)
    bad = ml.run(_short(make, dur, fault=fault, fault_start_s=t_f), a, 2, 5)
    assert np.array_equal(clean.perceived_t, bad.perceived_t)
    assert np.array_equal(clean.command, bad.command)
    assert np.array_equal(clean.model_t, bad.model_t)
    before = clean.time_s < t_f
    assert np.array_equal(clean.true_t[:, before], bad.true_t[:, before])
    assert not np.allclose(clean.true_t[:, ~before], bad.true_t[:, ~before])


@pytest.mark.parametrize("make", [tanks.water_tank, tanks.three_tank])
def test_uncertainty_aware_controller_switches_at_the_documented_probability(make) -> None:  # type: ignore[no-untyped-def]
    """UAPT's controller state turns on only where P(X <= lower) >= 0.95, off only where
    P(X >= upper) >= 0.95, X ~ N(reading, sigma_reading^2): x <= lower - 1.645 sigma, x >= upper + 1.645 sigma."""
    m = make()
    tr = ml.run(_short(make, 30.0 if m.name == "water-tank" else 300.0), approach("UAPT"), 3, 2)
    s = m.sigma_reading
    on = (tr.command[:, 1:] == 1) & (tr.command[:, :-1] == 0)
    off = (tr.command[:, 1:] == 0) & (tr.command[:, :-1] == 1)
    x = tr.perceived_t[:, 1:]
    assert on.any() and off.any()
    assert np.all(norm.cdf((m.lower - x[on]) / s) >= 0.95)
    assert np.all(norm.sf((m.upper - x[off]) / s) >= 0.95)
    # and the valve plant's actuator is the inverse of the controller state
    assert (m.command(np.array([True]))[0] == 1.0) == m.command_raises


@pytest.mark.parametrize("name", ["MDTS", "EKF", "MDTS-L"])
def test_runs_do_not_depend_on_batching(name: str) -> None:
    sc = _short(tanks.water_tank, 10.0)
    a = approach(name)
    whole = ml.run(sc, a, 4, 9)
    if a.code is not None:
        part = ml.run_model(sc, a.name, a.code, None, np.array([2, 3]), 9, None, a.uncertainty_aware)
    else:
        part = ml.run_model(sc, a.name, None, a.make_model_estimator(sc.model), np.array([2, 3]), 9)
    assert np.array_equal(whole.perceived_t[2:], part.perceived_t)
    assert np.array_equal(whole.command[2:], part.command)


def test_mdts_resets_and_fuses_below_both() -> None:
    tr = ml.run(_short(tanks.three_tank, 200.0), approach("MDTS"), 2, 1)
    assert tr.syncs.sum() > 0
    ok = np.isfinite(tr.sigma_fused)
    assert np.all(tr.sigma_fused[ok] <= np.minimum(tr.sigma_model[ok], tr.sigma_reading[ok]))


def test_incubator_only_approaches_say_so_in_one_line() -> None:
    sc = _short(tanks.three_tank, 10.0)
    for name in ("KF", "EnKF", "PF", "BUKF"):
        with pytest.raises(TwinbenchError, match=f"approach {name} does not apply to plant three-tank"):
            ml.run(sc, approach(name), 1, 0)
    from twinbench.detectors import base as detectors

    with pytest.raises(TwinbenchError, match="has no model"):
        ml.run(sc, approach("PT"), 1, 0, detectors.detector("nis"))


def test_a_detector_latches_the_safe_state_after_a_fault() -> None:
    from twinbench.detectors import base as detectors

    sc = _short(tanks.water_tank, 60.0, fault="stuck-valve", fault_start_s=30.0)
    tr = ml.run(sc, approach("EKF"), 3, 4, detectors.detector("nis"))
    assert np.all(tr.alarm_tick >= 0)
    assert np.all(tr.alarm_tick * sc.model.control_period_s >= 30.0)
    for r in range(3):
        assert np.all(tr.command[r, tr.alarm_tick[r] :] == 0)  # raising off: the drain valve open


def test_bad_scenarios_are_one_line_errors() -> None:
    m = tanks.water_tank()
    with pytest.raises(TwinbenchError, match="unknown fault"):
        ml.ModelScenario(m, 10.0, 0.01, fault="flood")
    with pytest.raises(TwinbenchError, match="not inside the run"):
        ml.ModelScenario(m, 10.0, 0.01, fault="leak", fault_start_s=20.0)
    with pytest.raises(TwinbenchError, match="lower"):
        dataclasses.replace(m, lower=3.0)


@pytest.mark.parametrize("code_name", ["GT", "PT", "UAPT", "UADT", "MDTS"])
@pytest.mark.parametrize("make", [tanks.water_tank, tanks.three_tank])
def test_compiled_paper_loop_equals_the_stepwise_loop(make, code_name: str) -> None:  # type: ignore[no-untyped-def]
    from twinbench.detectors import base as detectors

    m = make()
    sc = _short(
        make,
        20.0 if m.name == "water-tank" else 200.0,
        fault=m.faults[0].name,
        fault_start_s=10.0 if m.name == "water-tank" else 100.0,
    )
    a = approach(code_name)
    det = detectors.detector("nis") if a.uses_twin else None
    fast = ml.run_model(sc, a.name, a.code, None, np.arange(3), 3, det, a.uncertainty_aware)
    slow = ml.run_model(sc, a.name, a.code, None, np.arange(3), 3, det, a.uncertainty_aware, stepwise=True)
    for f in ("true_t", "perceived_t", "perceived_sigma", "command", "syncs", "model_t", "alarm_tick", "reading"):
        assert np.allclose(getattr(fast, f), getattr(slow, f), rtol=1e-12, atol=1e-12, equal_nan=True), f
