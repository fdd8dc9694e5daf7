"""twinbench.analysis.alarms: detection metrics computed from hand-made traces."""

from __future__ import annotations

import csv
import dataclasses
import io

import numpy as np
import pytest

from twinbench.analysis import alarms
from twinbench.detectors import base as detectors
from twinbench.engines import harness
from twinbench.estimators.approaches import approach
from twinbench.system import plants
from twinbench.system.faults import HeaterPowerLoss, InsulationLoss
from twinbench.system.scenario import Scenario, paper_scenario

PERIOD = 3.0
N_TICKS = 10  # ticks at 0, 3, ..., 27 s
FAULT_S = 9.0  # tick 3
HEADER = "approach,detector,run,fault,fault_time_s,alarm_time_s,latency_s"


def scenario(*faults) -> Scenario:
    """The paper's plant over 27 s (10 ticks), with the given faults."""
    sc = paper_scenario(plants.paper(), 27.0)
    assert sc.n_ticks == N_TICKS
    return dataclasses.replace(sc, faults=tuple(faults))


def trace(trace_factory, alarm_tick, command=None, **more) -> harness.Trace:
    n = len(alarm_tick)
    if command is None:
        command = np.ones((n, N_TICKS), dtype=np.int8)
    true_t = more.pop("true_t", np.tile(np.linspace(30.0, 39.0, N_TICKS), (n, 1)))
    tr = trace_factory(
        command=command,
        alarm_tick=np.asarray(alarm_tick, dtype=np.int64),
        true_t=true_t,
        time_s=np.arange(N_TICKS) * PERIOD,
        **more,
    )
    return tr


# ---------------------------------------------------------------------------------------------
# latency, misses, early alarms


def test_alarm_times(trace_factory):
    tr = trace(trace_factory, [5, -1, 0])
    got = alarms.alarm_times_s(tr)
    assert got[0] == 15.0 and np.isnan(got[1]) and got[2] == 0.0


def test_detection_summary_latency_missed_early(trace_factory):
    # run 0: alarm at tick 5 (15 s): latency 6 s
    # run 1: no alarm: missed
    # run 2: alarm at tick 1 (3 s), before the fault: early (a false alarm), not missed
    # run 3: alarm at tick 9 (27 s): latency 18 s > deadline 10 s: missed
    # run 4: alarm at tick 3 (9 s), the fault's own tick: latency 0, detected
    # run 5: alarm at tick 6 (18 s): latency 9 s
    tr = trace(trace_factory, [5, -1, 1, 9, 3, 6])
    s = alarms.detection_summary(tr, scenario(InsulationLoss(FAULT_S, 2.0)), deadline_s=10.0)
    assert s["runs"] == 6
    assert s["detected_within_deadline"] == 3
    assert s["missed"] == 2
    assert s["alarms_before_fault"] == 1
    assert s["deadline_s"] == 10.0
    assert s["latency_median_s"] == 6.0
    assert s["latency_mean_s"] == pytest.approx(5.0)
    assert s["latency_range_s"] == [0.0, 9.0]
    # a later deadline turns run 3 into a detection
    s = alarms.detection_summary(tr, scenario(InsulationLoss(FAULT_S, 2.0)), deadline_s=18.0)
    assert s["detected_within_deadline"] == 4 and s["missed"] == 1
    assert s["latency_range_s"] == [0.0, 18.0]


def test_detection_summary_nothing_detected(trace_factory):
    tr = trace(trace_factory, [-1, -1])
    s = alarms.detection_summary(tr, scenario(InsulationLoss(FAULT_S, 2.0)), 300.0)
    assert s["detected_within_deadline"] == 0 and s["missed"] == 2 and s["alarms_before_fault"] == 0
    assert s["latency_median_s"] is None and s["latency_mean_s"] is None and s["latency_range_s"] is None


def test_detection_summary_temperatures(trace_factory):
    true_t = np.array([np.arange(N_TICKS) + 30.0, 40.0 - np.arange(N_TICKS)])
    tr = trace(trace_factory, [4, -1], true_t=true_t)
    s = alarms.detection_summary(tr, scenario(InsulationLoss(FAULT_S, 2.0)), 300.0)
    # ticks from the fault on (t >= 9 s: ticks 3..9): max over runs, final mean
    assert s["max_true_t_after_fault_c"] == 39.0
    assert s["final_true_t_mean_c"] == pytest.approx((39.0 + 31.0) / 2)


def test_heater_energy_after_the_fault(trace_factory):
    p = plants.paper().truth
    p_on = p.v_heater_v * p.i_heater_a  # 12 V x 10.45 A
    assert p_on == p.heater_power_w
    command = np.zeros((2, N_TICKS), dtype=np.int8)
    command[0, [1, 2, 3, 5, 9]] = 1  # from the fault (tick 3) on: ticks 3, 5, 9
    command[1, :] = 1  # ticks 3..9: 7 ticks
    tr = trace(trace_factory, [-1, -1], command=command)
    s = alarms.detection_summary(tr, scenario(InsulationLoss(FAULT_S, 2.0)), 300.0)
    expected = np.array([3, 7]) * p_on * PERIOD / 1000.0
    assert s["heater_energy_after_fault_kj_mean"] == pytest.approx(expected.mean(), rel=1e-12)


def test_heater_energy_counts_the_lost_power(trace_factory):
    """With a heater power loss the energy is the power actually delivered after the fault."""
    p_on = plants.paper().truth.v_heater_v * plants.paper().truth.i_heater_a
    command = np.ones((1, N_TICKS), dtype=np.int8)
    tr = trace(trace_factory, [-1], command=command)
    sc = scenario(HeaterPowerLoss(FAULT_S, 0.5))
    power = alarms.heater_power_w(sc)
    assert power.shape == (N_TICKS,)
    assert np.all(power[:3] == p_on) and np.allclose(power[3:], 0.5 * p_on, rtol=1e-15)
    s = alarms.detection_summary(tr, sc, 300.0)
    assert s["heater_energy_after_fault_kj_mean"] == pytest.approx(7 * 0.5 * p_on * PERIOD / 1000.0, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# false alarms on fault-free runs


def test_false_alarm_summary_by_hand(trace_factory):
    # monitored until the alarm (12 s, 0 s) or to the end (10 ticks x 3 s = 30 s)
    tr = trace(trace_factory, [4, -1, 0])
    s = alarms.false_alarm_summary(tr)
    hours = (12.0 + 30.0 + 0.0) / 3600.0
    assert s["false_alarms"] == 2
    assert s["hours_monitored"] == pytest.approx(hours, rel=1e-12)
    assert s["false_alarms_per_hour"] == pytest.approx(2 / hours, rel=1e-12)
    assert s["mean_run_length_h"] == pytest.approx(hours / 2, rel=1e-12)
    assert s["mean_run_length_lower_bound_h"] is None
    # a fault-free scenario: detection_summary is the false-alarm summary
    assert alarms.detection_summary(tr, scenario(), 300.0) == s


def test_false_alarm_summary_without_alarms(trace_factory):
    tr = trace(trace_factory, [-1, -1, -1, -1])
    s = alarms.false_alarm_summary(tr)
    hours = 4 * 30.0 / 3600.0
    assert s["false_alarms"] == 0
    assert s["false_alarms_per_hour"] == 0.0
    assert s["mean_run_length_h"] is None
    assert s["mean_run_length_lower_bound_h"] == pytest.approx(hours, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# stopped fusing


def test_stopped_fusing(trace_factory):
    sigma_fused = np.full((2, N_TICKS), 0.1)
    sigma_fused[:, 4:] = np.nan
    syncs = np.zeros((2, N_TICKS), dtype=np.int64)
    syncs[:, 2] = 1
    tr = trace(trace_factory, [4, -1], sigma_fused=sigma_fused, syncs=syncs)
    assert alarms.stopped_fusing(tr) is True
    # a reset after the alarm
    late = syncs.copy()
    late[0, 6] = 1
    assert alarms.stopped_fusing(trace(trace_factory, [4, -1], sigma_fused=sigma_fused, syncs=late)) is False
    # a fused value at the alarm tick itself
    fused = sigma_fused.copy()
    fused[0, 4] = 0.1
    assert alarms.stopped_fusing(trace(trace_factory, [4, -1], sigma_fused=fused, syncs=syncs)) is False
    # no alarm at all
    assert alarms.stopped_fusing(trace(trace_factory, [-1, -1], sigma_fused=sigma_fused, syncs=syncs)) is None
    # the summary reports it for a fusing approach
    s = alarms.detection_summary(tr, scenario(InsulationLoss(FAULT_S, 2.0)), 300.0)
    assert s["stopped_fusing_after_alarm"] is True
    # and leaves it out for one that never fused
    s = alarms.detection_summary(trace(trace_factory, [4, -1]), scenario(InsulationLoss(FAULT_S, 2.0)), 300.0)
    assert "stopped_fusing_after_alarm" not in s


# ---------------------------------------------------------------------------------------------
# detections.csv


def test_detections_csv_by_hand(trace_factory):
    faulty = dataclasses.replace(
        trace(trace_factory, [5, -1, 1]), approach="MDTS", detector="consistency", fault="insulation_loss"
    )
    clean = dataclasses.replace(trace(trace_factory, [-1, 2]), approach="KF", detector="nis")
    text = alarms.detections_csv([(faulty, FAULT_S), (clean, None)])
    lines = text.splitlines()
    assert lines[0] == HEADER
    assert ",".join(alarms.DETECTION_COLUMNS) == HEADER
    assert lines[1:] == [
        "MDTS,consistency,0,insulation_loss,9,15,6",
        "MDTS,consistency,1,insulation_loss,9,,",
        "MDTS,consistency,2,insulation_loss,9,3,-6",
        "KF,nis,0,none,,,",
        "KF,nis,1,none,,6,",
    ]
    rows = list(csv.DictReader(io.StringIO(text)))
    assert all(len(r) == 7 for r in rows)
    assert text.endswith("\n")


def test_detections_csv_empty():
    assert alarms.detections_csv([]) == HEADER + "\n"


def test_detections_csv_from_a_real_run():
    sc = paper_scenario(plants.paper(), 60.0)
    tr = harness.run(sc, approach("MDTS"), 2, 0, detectors.detector("consistency"))
    lines = alarms.detections_csv([(tr, None)]).splitlines()
    assert lines[0] == HEADER
    assert lines[1:] == ["MDTS,consistency,0,none,,,", "MDTS,consistency,1,none,,,"]
