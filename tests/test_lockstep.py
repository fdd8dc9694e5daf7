"""The compiled lock-step kernel, checked against the same loop written out in Python.

The twin's step is recomputed with :class:`twinbench.core.uncertain.PaperUncertain` arithmetic,
following the reference's ``UncertainPlantModel`` (see the :mod:`twinbench.engines.lockstep` docstring):

    power_in = V * I if on, else 0
    pth = Gh * (Th - T);  tph = power_in - pth
    pob = Gb * (T - T_room);  tpb = pth - pob
    T'  = T  + (1 / Ca) * tpb * dt,  then σ += dt²
    Th' = Th + (1 / Ch) * tph * dt,  then σ += dt²

The truth is a crisp forward-Euler step. One loop iteration: truth step, twin step, then (on a
control tick) the controller decides the heater for the following steps.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twinbench.core.uncertain import PaperUncertain
from twinbench.engines import harness
from twinbench.estimators.approaches import approach
from twinbench.system import controllers, plants
from twinbench.system.scenario import Scenario, paper_scenario


def hand_uadt(scenario: Scenario, commands: np.ndarray):
    """The UADT twin of one run in PaperUncertain arithmetic.

    ``commands`` are the heater commands the kernel decided at each tick (the twin has no sensor,
    so its trajectory depends on nothing else). Returns the twin's (T, Th) after the step of every
    tick, the heater commands the controller takes from those, and the final (T, Th).
    """
    p = scenario.plant
    tw, sg = p.twin, p.twin_sigma
    dt = p.solver_step_s
    ne = dt * dt if scenario.numerical_error else 0.0
    ca = PaperUncertain(tw.c_air_j_per_k, sg.c_air_j_per_k)
    gb = PaperUncertain(tw.g_box_w_per_k, sg.g_box_w_per_k)
    ch = PaperUncertain(tw.c_heater_j_per_k, sg.c_heater_j_per_k)
    gh = PaperUncertain(tw.g_heater_w_per_k, sg.g_heater_w_per_k)
    power = PaperUncertain(tw.v_heater_v, sg.v_heater_v) * PaperUncertain(tw.i_heater_a, sg.i_heater_a)
    inv_ca = 1.0 / ca  # UReal quirk: sigma = sigma_C / C^2
    inv_ch = 1.0 / ch
    t = PaperUncertain(p.twin_initial.t_c, p.twin_initial.t_sigma_c)
    th = t if p.shared_initial_object else PaperUncertain(p.twin_initial.th_c, p.twin_initial.th_sigma_c)
    heat = False
    at_ticks, decided = [], []
    heating = np.array([False])
    for k in range(scenario.n_steps):
        power_in = power if heat else PaperUncertain(0.0, 0.0)
        pth = gh * (th - t)
        tph = power_in - pth
        pob = gb * (t - p.t_room_c)
        tpb = pth - pob
        d_t = inv_ca * tpb * dt
        d_th = inv_ch * tph * dt
        t_new = t + d_t
        th_new = th + d_th
        t = PaperUncertain(t_new.x, t_new.sigma + ne)
        th = PaperUncertain(th_new.x, th_new.sigma + ne)
        if k % scenario.steps_per_tick == 0:
            n = k // scenario.steps_per_tick
            at_ticks.append((float(t.x), float(t.sigma)))
            heating = controllers.step(heating, t.x.reshape(1), t.sigma.reshape(1), scenario.controller, True)
            decided.append(int(heating[0]))
            heat = bool(commands[n])
    return np.array(at_ticks), np.array(decided), (t, th)


def custom_plant(shared: bool) -> plants.PlantPreset:
    """Coarse steps and large parameter σ's, so every term of the σ propagation matters."""
    base = plants.paper()
    sigma = plants.ParamUncertainty(0.5, 0.05, 5.0, 0.08, 0.2, 0.3)
    initial = plants.InitialState(20.0, 20.0, 0.1, 0.1) if shared else plants.InitialState(22.0, 30.0, 0.05, 0.2)
    return dataclasses.replace(
        base,
        solver_step_s=0.5,
        control_period_s=1.0,
        duration_s=20.0,
        twin_sigma=sigma,
        twin_initial=initial,
        shared_initial_object=shared,
    )


CASES = {
    # the paper preset itself, 11 steps of 1 ms, ticking at every step (a run is at least one control period)
    "paper-0.01s": lambda: paper_scenario(dataclasses.replace(plants.paper(), control_period_s=0.001), 0.01),
    "coarse-shared": lambda: Scenario(plant=custom_plant(True), duration_s=20.0),
    "coarse-separate": lambda: Scenario(plant=custom_plant(False), duration_s=20.0),
    "coarse-no-numerical-error": lambda: Scenario(plant=custom_plant(False), duration_s=20.0, numerical_error=False),
    # a band the twin reaches, so the heater switches off again
    "coarse-switching": lambda: Scenario(
        plant=custom_plant(False),
        duration_s=20.0,
        numerical_error=False,
        controller=controllers.BangBang(lower_c=22.5, upper_c=23.5, confidence=0.9),
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_uadt_twin_matches_paper_uncertain_arithmetic(case):
    sc = CASES[case]()
    tr = harness.run(sc, approach("UADT"), 1, 0)
    at_ticks, decided, (t, th) = hand_uadt(sc, tr.command[0])
    assert tr.perceived_t.shape == (1, sc.n_ticks)
    assert np.allclose(tr.perceived_t[0], at_ticks[:, 0], rtol=1e-12, atol=0)
    assert np.allclose(tr.perceived_sigma[0], at_ticks[:, 1], rtol=1e-12, atol=0)
    assert np.allclose(tr.sigma_model[0], at_ticks[:, 1], rtol=1e-12, atol=0)
    final = tr.final_twin_sigma[0]
    assert final[0] == pytest.approx(float(t.sigma), rel=1e-12)
    assert final[1] == pytest.approx(float(th.sigma), rel=1e-12)
    # the kernel's controller decided what controllers.step decides on the same T ± σ
    assert np.array_equal(tr.command[0], decided)


def test_switching_case_really_switches():
    sc = CASES["coarse-switching"]()
    tr = harness.run(sc, approach("UADT"), 1, 0)
    assert set(np.unique(tr.command[0])) == {0, 1}


def test_shared_initial_object_changes_the_first_step():
    """The paper's quirk: Th - T at the first step is the same object, so it has σ = 0."""
    sc = paper_scenario(dataclasses.replace(plants.paper(), control_period_s=0.001), 0.001)  # one step, one tick
    shared = harness.run(sc, approach("UADT"), 1, 0).final_twin_sigma[0]
    sc2 = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, shared_initial_object=False))
    separate = harness.run(sc2, approach("UADT"), 1, 0).final_twin_sigma[0]
    assert shared[0] < separate[0]


def test_truth_is_forward_euler_under_the_recorded_commands():
    """GT with ticks at every step: the recorded true T is the Euler trajectory of plants."""
    plant = dataclasses.replace(plants.paper(), solver_step_s=0.5, control_period_s=0.5)
    sc = Scenario(plant=plant, duration_s=300.0, controller=controllers.BangBang(22.0, 24.0, 0.95))
    tr = harness.run(sc, approach("GT"), 1, 0)
    ad, bd = plants.euler_matrices(plant.truth, 0.5)
    heater = np.concatenate([[0], tr.command[0, :-1]])  # the step at tick n uses tick n-1's command
    x0 = np.array([[plant.truth_initial.t_c, plant.truth_initial.th_c]])
    expected = plants.simulate(x0, heater, plant.t_room_c, ad, bd)[0, :, 0]
    assert set(np.unique(tr.command[0])) == {0, 1}  # it switched, so the commands matter
    assert np.allclose(tr.true_t[0], expected, rtol=1e-12, atol=1e-12)


def test_blocked_and_threaded_truth_equal_the_per_run_loop_bit_for_bit() -> None:
    """advance_truth's blocked (interleaved) kernel, on one thread and its runs split over two or three
    threads (shares that end inside a block), = the per-run reference loop, across parameter changes (two at the same step,
    one inside the interval, one before it)."""
    from twinbench.engines import lockstep as ls
    from twinbench.engines.threads import run_split

    rng = np.random.default_rng(0)
    n = 19
    truth = np.tile([243.45, 0.74, 243.46, 0.87, 12.16, 10.45], (n, 1)) * (1 + 0.01 * rng.random((n, 6)))
    cs = np.array([50, 400, 400, 700], dtype=np.int64)
    cp = truth[:, None, :] * (1 + 0.2 * rng.random((n, 4, 6)))
    x0 = 21.0 + rng.random((n, 2))
    heat = rng.integers(0, 2, n).astype(float)
    for k0 in (0, 1, 301, 399, 400, 601, 1000):
        ref = x0.copy()
        ls._advance_truth_serial(ref, heat, truth, cs, cp, k0, 300, 21.0, 1e-3)
        for threads in (1, 2, 3):
            x = x0.copy()
            run_split(
                n,
                threads,
                lambda a, b, x=x, k0=k0: ls._advance_truth_runs(a, b, x, heat, truth, cs, cp, k0, 300, 21.0, 1e-3),
            )
            assert np.array_equal(x, ref), (threads, k0)
        x = x0.copy()
        ls.advance_truth(x, heat, truth, cs, cp, k0, 300, 21.0, 1e-3)
        assert np.array_equal(x, ref), k0
