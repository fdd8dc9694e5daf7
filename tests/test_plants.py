"""twinbench.system.plants: the two-state incubator model, its presets and solvers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from twinbench.core.errors import TwinbenchError
from twinbench.system import plants

TRUTH = plants.paper().truth
X0 = np.array([[20.0, 20.0]])
T_ROOM = 21.0


def exact_after(p: plants.IncubatorParams, seconds: float, heater: float = 1.0) -> np.ndarray:
    ad, bd = plants.zoh_matrices(p, seconds)
    return plants.simulate(X0, np.array([heater]), T_ROOM, ad, bd)[0, -1]


def euler_after(p: plants.IncubatorParams, seconds: float, dt: float, heater: float = 1.0) -> np.ndarray:
    n = int(round(seconds / dt))
    ad, bd = plants.euler_matrices(p, dt)
    return plants.simulate(X0, np.full(n, heater), T_ROOM, ad, bd)[0, -1]


def test_zoh_is_exact_whatever_the_step():
    once = exact_after(TRUTH, 100.0)
    ad, bd = plants.zoh_matrices(TRUTH, 1.0)
    stepped = plants.simulate(X0, np.ones(100), T_ROOM, ad, bd)[0, -1]
    assert np.allclose(stepped, once, rtol=0.0, atol=1e-9)
    # and the heater really heated: both states well above their start
    assert once[0] > 25.0 and once[1] > once[0]


def test_euler_converges_linearly_to_zoh():
    exact = exact_after(TRUTH, 100.0)
    dts = [0.1, 0.05, 0.025, 0.0125]
    errors = [float(np.max(np.abs(euler_after(TRUTH, 100.0, dt) - exact))) for dt in dts]
    assert errors[0] > 1e-4  # Euler at 0.1 s is visibly off, so the ratios mean something
    for coarse, fine in zip(errors, errors[1:]):
        assert 1.8 <= coarse / fine <= 2.2, errors


def test_zoh_matches_expm_of_augmented_matrix():
    for p in (TRUTH, plants.incubator().truth):
        for dt in (0.001, 3.0, 250.0):
            a, b = plants.continuous_matrices(p)
            m = np.zeros((4, 4))
            m[:2, :2] = a
            m[:2, 2:] = b
            e = scipy.linalg.expm(m * dt)
            ad, bd = plants.zoh_matrices(p, dt)
            assert np.allclose(ad, e[:2, :2], rtol=1e-10, atol=1e-14)
            assert np.allclose(bd, e[:2, 2:], rtol=1e-10, atol=1e-14)


def test_continuous_matrices_follow_equations():
    p = TRUTH
    a, b = plants.continuous_matrices(p)
    x = np.array([30.0, 50.0])
    u = np.array([1.0, T_ROOM])
    dx = a @ x + b @ u
    t, th = x
    assert np.isclose(
        dx[0], (p.g_heater_w_per_k * (th - t) - p.g_box_w_per_k * (t - T_ROOM)) / p.c_air_j_per_k, rtol=1e-14
    )
    assert np.isclose(
        dx[1], (p.v_heater_v * p.i_heater_a - p.g_heater_w_per_k * (th - t)) / p.c_heater_j_per_k, rtol=1e-14
    )
    # heater off: the room temperature is the equilibrium
    assert np.allclose(a @ np.array([T_ROOM, T_ROOM]) + b @ np.array([0.0, T_ROOM]), 0.0, atol=1e-14)


def test_euler_matrices_are_one_euler_step():
    a, b = plants.continuous_matrices(TRUTH)
    ad, bd = plants.euler_matrices(TRUTH, 0.01)
    assert np.array_equal(ad, np.eye(2) + a * 0.01)
    assert np.array_equal(bd, b * 0.01)


def test_steady_state_with_heater_on():
    """T_ss: G_box (T - T_room) = P and G_heater (Th - T) = P."""
    p = TRUTH
    final = exact_after(p, 1e6)
    power = p.heater_power_w
    assert np.isclose(final[0], T_ROOM + power / p.g_box_w_per_k, rtol=1e-9)
    assert np.isclose(final[1], final[0] + power / p.g_heater_w_per_k, rtol=1e-9)


def test_simulate_batches_and_per_run_heater():
    ad, bd = plants.euler_matrices(TRUTH, 1.0)
    x0 = np.array([[20.0, 20.0], [30.0, 40.0]])
    heater = np.array([[1, 1, 1], [0, 0, 0]])
    out = plants.simulate(x0, heater, T_ROOM, ad, bd)
    assert out.shape == (2, 3, 2)
    for r in range(2):
        x = x0[r]
        for k in range(3):
            x = ad @ x + bd @ np.array([heater[r, k], T_ROOM])
            assert np.allclose(out[r, k], x, rtol=1e-14)
    one = plants.simulate(x0[1], heater[1], T_ROOM, ad, bd)
    assert np.allclose(one[0], out[1], rtol=1e-14)


def test_state_space_has_named_signals():
    sys = plants.state_space(TRUTH)
    assert list(sys.input_labels) == ["heater", "T_room"]
    assert list(sys.output_labels) == ["T", "Th"]


def test_preset_lookup():
    assert plants.preset("paper") == plants.paper()
    assert plants.preset("incubator") == plants.incubator()
    with pytest.raises(TwinbenchError) as info:
        plants.preset("nope")
    msg = str(info.value)
    assert "nope" in msg and "paper" in msg and "incubator" in msg


def test_paper_preset_numbers():
    p = plants.paper()
    assert p.truth.as_array().tolist() == [20.0, 0.74, 243.46, 0.87, 12.0, 10.45]
    assert p.twin.as_array().tolist() == [20.01, 0.76, 243.40, 0.91, 12.01, 10.46]
    assert p.twin_sigma.as_array().tolist() == [0.006, 0.015, 0.035, 0.04, 0.005, 0.005]
    assert (p.solver_step_s, p.duration_s, p.control_period_s) == (0.001, 2500.0, 3.0)
    assert (p.lower_c, p.upper_c, p.t_room_c) == (35.0, 55.0, 21.0)
    assert p.shared_initial_object
    assert p.truth.heater_power_w == pytest.approx(125.4)


@pytest.mark.parametrize("field", plants.PARAM_NAMES)
@pytest.mark.parametrize("bad", [-1.0, 0.0, float("nan"), float("inf")])
def test_incubator_params_reject_non_positive(field, bad):
    with pytest.raises(TwinbenchError, match=field):
        dataclasses.replace(TRUTH, **{field: bad})


def test_param_uncertainty_allows_zero_but_not_negative():
    s = plants.paper().twin_sigma
    assert dataclasses.replace(s, c_air_j_per_k=0.0).c_air_j_per_k == 0.0
    with pytest.raises(TwinbenchError):
        dataclasses.replace(s, c_air_j_per_k=-0.001)


def test_initial_state_validation():
    with pytest.raises(TwinbenchError):
        plants.InitialState(float("nan"), 20.0)
    with pytest.raises(TwinbenchError):
        plants.InitialState(20.0, 20.0, t_sigma_c=-0.1)


def test_plant_preset_validation():
    p = plants.paper()
    with pytest.raises(TwinbenchError):
        dataclasses.replace(p, lower_c=60.0)
    with pytest.raises(TwinbenchError):
        dataclasses.replace(p, control_period_s=3.0005, solver_step_s=0.001)
    with pytest.raises(TwinbenchError):
        dataclasses.replace(p, solver_step_s=0.0)
    with pytest.raises(TwinbenchError):
        dataclasses.replace(p, t_room_c=float("nan"))
    ok = dataclasses.replace(p, control_period_s=0.5, solver_step_s=0.25)
    assert ok.control_period_s == 0.5


def test_zoh_rejects_bad_step():
    with pytest.raises(TwinbenchError):
        plants.zoh_matrices(TRUTH, 0.0)
