"""The DT approach (paper Fig. 7): the twin's crisp mean with σ = 0 and the classical controller.

Its twin is UADT's mean: same parameter means, same Euler arithmetic; checked against the paper
kernel's UADT under the same heater commands (open loop) and in closed loop up to the first tick
where UADT's uncertainty-aware controller decides differently."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twinbench.engines import harness, lockstep
from twinbench.estimators import crisp_twin
from twinbench.estimators.approaches import approach
from twinbench.estimators.base import KnownInputs
from twinbench.system import controllers, plants
from twinbench.system.scenario import paper_scenario

SC = paper_scenario(plants.paper(), 900.0)


@settings(max_examples=30, deadline=None)
@given(st.floats(15.0, 60.0), st.floats(15.0, 80.0), st.sampled_from([0.0, 1.0]), st.integers(1, 50))
def test_euler_steps_are_the_reference_crisp_step(t: float, th: float, heat: float, n: int) -> None:
    p = plants.paper().twin.as_array()
    got_t, got_th = np.array([t]), np.array([th])
    crisp_twin._euler_steps(got_t, got_th, np.array([heat]), np.array([21.0]), p, n, 0.001)
    x, xh = t, th
    for _ in range(n):
        x, xh = lockstep._truth_step(x, xh, heat, 1.0 / p[0], p[1], 1.0 / p[2], p[3], p[4] * p[5], 21.0, 0.001)
    assert (got_t[0], got_th[0]) == (x, xh)


@pytest.fixture(scope="module")
def uadt() -> harness.Trace:
    return harness.run(SC, approach("UADT"), 2, 5)


def test_dt_open_loop_equals_uadt_mean(uadt: harness.Trace) -> None:
    est = approach("DT").make_estimator(SC)
    state = est.init(2)
    heat = np.zeros(2)
    for k in range(SC.n_ticks):
        inputs = KnownInputs(heater=heat.copy(), room_c=np.full(2, 21.0))
        state, out = est.step(state, uadt.reading[:, k], inputs, 0.0 if k == 0 else 3.0)
        np.testing.assert_allclose(out.x, uadt.model_t[:, k], rtol=0, atol=1e-9)
        assert np.all(out.sigma == 0.0) and not out.synced.any()
        heat = uadt.command[:, k].astype(float)


def test_dt_closed_loop_is_classical_on_the_crisp_twin(uadt: harness.Trace) -> None:
    a = approach("DT")
    assert a.code is None and not a.uncertainty_aware and a.uses_twin and not a.uses_reading
    tr = harness.run(SC, a, 2, 5)
    assert np.all(tr.perceived_sigma == 0.0) and np.all(tr.syncs == 0)
    assert np.array_equal(tr.perceived_t, tr.model_t)
    # the classical bang-bang on the perceived value, tick by tick
    heating = np.zeros(2, dtype=bool)
    for k in range(SC.n_ticks):
        heating = controllers.step(heating, tr.perceived_t[:, k], tr.perceived_sigma[:, k], SC.controller, False)
        assert np.array_equal(heating, tr.command[:, k].astype(bool))
    # UADT's mean until the controllers first disagree (the aware one switches off later)
    differ = np.flatnonzero(np.any(tr.command != uadt.command, axis=0))
    assert differ.size > 0
    upto = differ[0] + 1
    np.testing.assert_allclose(tr.perceived_t[:, :upto], uadt.model_t[:, :upto], rtol=0, atol=1e-9)
