"""twinbench.system.faults: fault records, their compiled schedule, and faults in the closed loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness
from twinbench.estimators.approaches import approach
from twinbench.estimators.base import ReadingEstimator
from twinbench.system import faults, plants
from twinbench.system.faults import HeaterPowerLoss, InsulationLoss, LidOpen, SensorBias, StuckSensor

DT = 0.001
TRUTH = plants.paper().truth
BASE = TRUTH.as_array()
C_AIR, G_BOX, C_HEATER, G_HEATER, V, I = range(6)


pytestmark = pytest.mark.usefixtures("one_numba_thread")


# ---------------------------------------------------------------------------------------------
# validation of the records


@pytest.mark.parametrize(
    "make",
    [
        lambda: InsulationLoss(start_s=-1.0, g_box_factor=2.0),
        lambda: InsulationLoss(start_s=0.0, g_box_factor=0.0),
        lambda: InsulationLoss(start_s=0.0, g_box_factor=-2.0),
        lambda: InsulationLoss(start_s=0.0, g_box_factor=2.0, c_heater_factor=0.0),
        lambda: InsulationLoss(start_s=float("nan"), g_box_factor=2.0),
        lambda: InsulationLoss(start_s=0.0, g_box_factor=float("inf")),
        lambda: LidOpen(start_s=-0.5, end_s=10.0, g_box_factor=2.0),
        lambda: LidOpen(start_s=10.0, end_s=10.0, g_box_factor=2.0),
        lambda: LidOpen(start_s=10.0, end_s=5.0, g_box_factor=2.0),
        lambda: LidOpen(start_s=0.0, end_s=float("inf"), g_box_factor=2.0),
        lambda: LidOpen(start_s=0.0, end_s=10.0, g_box_factor=0.0),
        lambda: HeaterPowerLoss(start_s=-1.0, power_factor=0.5),
        lambda: HeaterPowerLoss(start_s=0.0, power_factor=1.0),
        lambda: HeaterPowerLoss(start_s=0.0, power_factor=1.5),
        lambda: HeaterPowerLoss(start_s=0.0, power_factor=-0.1),
        lambda: SensorBias(start_s=-3.0, bias_c=1.0),
        lambda: SensorBias(start_s=0.0, bias_c=float("nan")),
        lambda: StuckSensor(start_s=-1.0),
    ],
    ids=[
        "ins-neg-start",
        "ins-g0",
        "ins-gneg",
        "ins-c0",
        "ins-nan-start",
        "ins-inf-g",
        "lid-neg-start",
        "lid-end-eq-start",
        "lid-end-before",
        "lid-inf-end",
        "lid-g0",
        "power-neg-start",
        "power-1",
        "power-1.5",
        "power-neg",
        "bias-neg-start",
        "bias-nan",
        "stuck-neg-start",
    ],
)
def test_fault_records_validate(make):
    with pytest.raises(TwinbenchError) as info:
        make()
    assert "\n" not in str(info.value)


def test_valid_fault_records():
    InsulationLoss(start_s=0.0, g_box_factor=0.5)  # a better insulation is allowed
    HeaterPowerLoss(start_s=0.0, power_factor=0.0)  # heater dead
    SensorBias(start_s=0.0, bias_c=-2.0)
    StuckSensor(start_s=0.0)
    LidOpen(start_s=0.0, end_s=0.001, g_box_factor=3.0)


def test_label_and_first_fault_time():
    assert faults.label(()) == "none"
    assert faults.first_fault_time(()) is None
    fs = (SensorBias(30.0, 1.0), InsulationLoss(12.0, 2.0))
    assert faults.label(fs) == "sensor_bias+insulation_loss"
    assert faults.first_fault_time(fs) == 12.0
    assert set(faults.FAULT_KINDS) == set(faults.FAULT_DESCRIPTIONS)


# ---------------------------------------------------------------------------------------------
# compile_faults


def test_compile_no_faults():
    cf = faults.compile_faults((), TRUTH, DT)
    assert cf.change_steps.shape == (0,) and cf.change_steps.dtype == np.int64
    assert cf.change_params.shape == (0, 6)
    assert cf.bias_step == -1 and cf.bias_c == 0.0 and cf.stuck_step == -1


def test_compile_insulation_loss():
    cf = faults.compile_faults((InsulationLoss(600.0, 2.0, 0.5),), TRUTH, DT)
    assert cf.change_steps.tolist() == [600_000]
    expected = BASE.copy()
    expected[G_BOX] *= 2.0
    expected[C_HEATER] *= 0.5
    assert np.array_equal(cf.change_params[0], expected)
    # only G_box and C_heater change
    others = [C_AIR, G_HEATER, V, I]
    assert np.array_equal(cf.change_params[0, others], BASE[others])
    assert cf.bias_step == -1 and cf.stuck_step == -1


def test_compile_lid_open_restores():
    cf = faults.compile_faults((LidOpen(100.0, 200.0, 3.0),), TRUTH, DT)
    assert cf.change_steps.tolist() == [100_000, 200_000]
    assert cf.change_params[0, G_BOX] == BASE[G_BOX] * 3.0
    assert np.array_equal(cf.change_params[1], BASE)  # restored after end_s


def test_compile_heater_power_loss():
    cf = faults.compile_faults((HeaterPowerLoss(5.0, 0.25),), TRUTH, DT)
    assert cf.change_steps.tolist() == [5000]
    expected = BASE.copy()
    expected[I] *= 0.25
    assert np.array_equal(cf.change_params[0], expected)


def test_compile_two_faults_combine_multiplicatively():
    fs = (InsulationLoss(100.0, 2.0, 0.5), LidOpen(150.0, 250.0, 3.0))
    cf = faults.compile_faults(fs, TRUTH, DT)
    assert cf.change_steps.tolist() == [100_000, 150_000, 250_000]
    assert cf.change_params[0, G_BOX] == pytest.approx(BASE[G_BOX] * 2.0, rel=1e-15)
    assert cf.change_params[1, G_BOX] == pytest.approx(BASE[G_BOX] * 6.0, rel=1e-15)
    assert cf.change_params[2, G_BOX] == pytest.approx(BASE[G_BOX] * 2.0, rel=1e-15)
    assert np.all(cf.change_params[:, C_HEATER] == BASE[C_HEATER] * 0.5)
    # a lid opened *before* the insulation loss: the loss multiplies only from its own step
    fs = (LidOpen(10.0, 20.0, 3.0), InsulationLoss(15.0, 2.0))
    cf = faults.compile_faults(fs, TRUTH, DT)
    assert cf.change_steps.tolist() == [10_000, 15_000, 20_000]
    assert cf.change_params[:, G_BOX] == pytest.approx(BASE[G_BOX] * np.array([3.0, 6.0, 2.0]), rel=1e-15)
    # same start: one change point
    fs = (InsulationLoss(7.0, 2.0), HeaterPowerLoss(7.0, 0.5))
    cf = faults.compile_faults(fs, TRUTH, DT)
    assert cf.change_steps.tolist() == [7000]
    assert cf.change_params[0, G_BOX] == BASE[G_BOX] * 2.0 and cf.change_params[0, I] == BASE[I] * 0.5


def test_compile_steps_round_up_to_the_solver_grid():
    cf = faults.compile_faults((InsulationLoss(0.0005, 2.0),), TRUTH, DT)
    assert cf.change_steps.tolist() == [1]  # first k with k·dt ≥ t
    cf = faults.compile_faults((InsulationLoss(0.0, 2.0),), TRUTH, DT)
    assert cf.change_steps.tolist() == [0]
    # a start that is a whole number of steps up to float noise stays on that step
    cf = faults.compile_faults((InsulationLoss(0.3, 2.0),), TRUTH, 0.1)
    assert cf.change_steps.tolist() == [3]


def test_compile_sensor_faults():
    cf = faults.compile_faults((SensorBias(1.5, 0.7),), TRUTH, DT)
    assert cf.bias_step == 1500 and cf.bias_c == 0.7 and cf.stuck_step == -1
    assert cf.change_steps.shape == (0,)  # sensor faults do not touch the plant
    cf = faults.compile_faults((StuckSensor(2.0), SensorBias(0.0, -1.0)), TRUTH, DT)
    assert cf.stuck_step == 2000 and cf.bias_step == 0 and cf.bias_c == -1.0
    with pytest.raises(TwinbenchError):
        faults.compile_faults((SensorBias(1.0, 1.0), SensorBias(2.0, 1.0)), TRUTH, DT)
    with pytest.raises(TwinbenchError):
        faults.compile_faults((StuckSensor(1.0), StuckSensor(2.0)), TRUTH, DT)


def test_reference_fault_on_the_paper_truth():
    ref = faults.reference_fault()
    assert ref.start_s == 600.0
    cf = faults.compile_faults((ref,), plants.paper().truth, plants.paper().solver_step_s)
    assert cf.change_steps.tolist() == [600_000]
    assert abs(cf.change_params[0, G_BOX] - 6.0) <= 1e-12
    assert abs(cf.change_params[0, C_HEATER] - 153.46) <= 1e-12
    assert np.array_equal(cf.change_params[0, [C_AIR, G_HEATER, V, I]], BASE[[C_AIR, G_HEATER, V, I]])


# ---------------------------------------------------------------------------------------------
# faults in the closed loop


def hand_truth(command: np.ndarray, params_at, n_steps: int, spt: int, p: plants.PlantPreset) -> np.ndarray:
    """The true T at every tick by a plain-Python forward Euler, heater from the trace's commands.

    Step k (t = k·dt) uses the parameters ``params_at(k)`` and the command decided at the last
    tick before it (off during step 0); the tick n reading is taken after step n·spt.
    """
    t, th = p.truth_initial.t_c, p.truth_initial.th_c
    out = []
    heat = 0.0
    for k in range(n_steps):
        c_air, g_box, c_heater, g_heater, v, i = params_at(k)
        pth = g_heater * (th - t)
        pob = g_box * (t - p.t_room_c)
        t, th = (
            t + (1.0 / c_air) * (pth - pob) * p.solver_step_s,
            th + (1.0 / c_heater) * (heat * (v * i) - pth) * p.solver_step_s,
        )
        if k % spt == 0:
            out.append(t)
            heat = float(command[k // spt])
    return np.array(out)


@pytest.mark.parametrize("name", ["GT", "PT"])
def test_true_plant_follows_the_faulty_parameters(short_paper_scenario, name):
    fault = InsulationLoss(45.0, 8.0, 0.6)
    sc = short_paper_scenario(120.0, faults=(fault,))
    tr = harness.run(sc, approach(name), 1, 3)
    assert tr.fault == "insulation_loss"
    faulty = BASE.copy()
    faulty[G_BOX] *= 8.0
    faulty[C_HEATER] *= 0.6
    k_f = 45_000

    def with_fault(k):
        return faulty if k >= k_f else BASE

    expected = hand_truth(tr.command[0], with_fault, sc.n_steps, sc.steps_per_tick, sc.plant)
    nominal = hand_truth(tr.command[0], lambda k: BASE, sc.n_steps, sc.steps_per_tick, sc.plant)
    assert expected.shape == tr.true_t[0].shape
    assert np.allclose(tr.true_t[0], expected, rtol=0, atol=1e-9)
    before = sc.tick_times_s < 45.0
    assert np.array_equal(expected[before], nominal[before])
    # after the fault the box loses heat faster than the fault-free plant under the same commands
    assert np.all(expected[~before][1:] < nominal[~before][1:] - 1e-3)


def test_broken_box_warms_slower_under_the_same_commands(short_paper_scenario):
    """The heater stays on for the first 60 s in both runs; after the fault the broken box is cooler."""
    sc = short_paper_scenario(60.0)
    clean = harness.run(sc, approach("GT"), 1, 0)
    broken = harness.run(dataclasses.replace(sc, faults=(InsulationLoss(30.0, 8.0),)), approach("GT"), 1, 0)
    assert np.array_equal(clean.command, broken.command)  # the band is not reached in 60 s
    assert np.array_equal(clean.true_t[0, :10], broken.true_t[0, :10])  # tick 10 is after the first faulty step
    assert np.all(broken.true_t[0, 10:] < clean.true_t[0, 10:])


@pytest.mark.parametrize("start_s, first_tick", [(30.0, 10), (31.5, 11)])
def test_sensor_bias_shifts_reading_by_exactly_bias(short_paper_scenario, start_s, first_tick):
    bias = 1.75
    sc = short_paper_scenario(90.0)
    clean = harness.run(sc, approach("PT"), 4, 8)
    biased = harness.run(dataclasses.replace(sc, faults=(SensorBias(start_s, bias),)), approach("PT"), 4, 8)
    # reading - true_t does not depend on the commands: the same uniforms in both runs
    shift = (biased.reading - biased.true_t) - (clean.reading - clean.true_t)
    assert np.allclose(shift[:, :first_tick], 0.0, rtol=0, atol=1e-12)
    assert np.allclose(shift[:, first_tick:], bias, rtol=0, atol=1e-12)
    # before the fault everything is the same run
    assert np.array_equal(clean.reading[:, :first_tick], biased.reading[:, :first_tick])
    # PT perceives the (biased) reading
    assert np.array_equal(biased.perceived_t, biased.reading)


def test_sensor_bias_uapt_equal_commands(short_paper_scenario):
    """UAPT over 30 s: the heater stays on in both runs, so true T is identical and the readings
    differ by exactly the bias from its tick on."""
    sc = short_paper_scenario(30.0)
    clean = harness.run(sc, approach("UAPT"), 3, 2)
    biased = harness.run(dataclasses.replace(sc, faults=(SensorBias(12.0, -0.8),)), approach("UAPT"), 3, 2)
    assert np.array_equal(clean.command, biased.command)
    assert np.array_equal(clean.true_t, biased.true_t)
    assert np.array_equal(clean.reading[:, :4], biased.reading[:, :4])
    assert np.allclose(biased.reading[:, 4:] - clean.reading[:, 4:], -0.8, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["PT", "UADT"])
def test_stuck_sensor_freezes_the_reading(short_paper_scenario, name):
    sc = short_paper_scenario(90.0)
    clean = harness.run(sc, approach(name), 3, 4)
    stuck = harness.run(dataclasses.replace(sc, faults=(StuckSensor(30.0),)), approach(name), 3, 4)
    assert stuck.fault == "stuck_sensor"
    # from tick 10 (30 s) on the reading is the one of tick 9
    assert np.all(stuck.reading[:, 10:] == stuck.reading[:, 9:10])
    assert np.array_equal(stuck.reading[:, :10], clean.reading[:, :10])
    assert not np.array_equal(stuck.reading[:, 10:], clean.reading[:, 10:])
    # the plant itself keeps moving
    assert np.all(np.diff(stuck.true_t[:, 10:], axis=1) != 0.0)


def test_stuck_sensor_from_t0_freezes_first_reading(short_paper_scenario):
    sc = short_paper_scenario(30.0, faults=(StuckSensor(0.0),))
    tr = harness.run(sc, approach("PT"), 2, 1)
    assert np.all(np.isfinite(tr.reading))
    assert np.all(tr.reading == tr.reading[:, :1])


def test_mdts_stuck_sensor_freezes_from_its_start(short_paper_scenario):
    """MDTS also reads between ticks (resets); the frozen value is the last one read before."""
    sc = short_paper_scenario(300.0, faults=(StuckSensor(150.0),))
    tr = harness.run(sc, approach("MDTS"), 3, 0)
    assert np.all(tr.reading[:, 50:] == tr.reading[:, 50:51])


FAULT_SETS = {
    "insulation+bias": (InsulationLoss(150.0, 6.0, 0.7), SensorBias(90.0, 0.9)),
    "lid+stuck": (LidOpen(100.0, 220.0, 4.0), StuckSensor(250.0)),
    "power+bias": (HeaterPowerLoss(60.0, 0.6), SensorBias(200.0, -1.2)),
}


@pytest.mark.parametrize("case", sorted(FAULT_SETS))
def test_tick_engine_and_lockstep_agree_under_faults(short_paper_scenario, case):
    """UAPT in the lock-step kernel and the reading as a tick estimator are the same system:
    the same truth, readings and commands, bit for bit, faults included."""
    sc = short_paper_scenario(450.0, faults=FAULT_SETS[case])
    runs = np.arange(5)
    lock = harness.run_paper(sc, approach("UAPT"), runs, 17)
    tick = harness.run_tick(sc, ReadingEstimator(sc.sensor.sigma_c), runs, 17)
    assert lock.command.sum() > 0 and (np.diff(lock.command, axis=1) != 0).any()  # it controls
    for name in ("true_t", "reading", "command", "perceived_t", "perceived_sigma", "time_s", "alarm_tick"):
        a, b = getattr(lock, name), getattr(tick, name)
        assert a.shape == b.shape, name
        assert np.array_equal(a, b), name
    assert lock.fault == tick.fault == faults.label(FAULT_SETS[case])


def test_tick_engine_fault_free_differs_from_faulty(short_paper_scenario):
    """Sanity of the comparison above: the fault really changes the truth of the tick engine."""
    sc = short_paper_scenario(300.0)
    runs = np.arange(2)
    est = ReadingEstimator(sc.sensor.sigma_c)
    clean = harness.run_tick(sc, est, runs, 17)
    broken = harness.run_tick(dataclasses.replace(sc, faults=(InsulationLoss(150.0, 6.0),)), est, runs, 17)
    assert np.array_equal(clean.true_t[:, :50], broken.true_t[:, :50])
    assert not np.array_equal(clean.true_t[:, 51:], broken.true_t[:, 51:])
