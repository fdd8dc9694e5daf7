"""Detection metrics: pure functions of traces with a latching detector.

* latency = alarm time − fault time (an alarm before the fault is a false alarm);
* missed detection: no alarm within ``deadline_s`` of the fault;
* false alarms per hour on fault-free runs = alarms / hours monitored (a run is monitored until
  its alarm latches, or to the end), and the mean run length to a false alarm (hours monitored /
  alarms; reported as a lower bound, the hours monitored, when there was none);
* the safety argument after the fault: the highest and the final true temperature, and the heater
  energy spent (Σ command × P_on(t) × control period over the ticks from the fault on);
* whether MDTS stopped fusing once it alarmed (no reset and no fused value after the alarm).

``detections.csv`` columns (a contract): ``approach,detector,run,fault,fault_time_s,alarm_time_s,latency_s``,
then a writer's own columns (``reproduce failure``: ``case``; ``twinbench run``: the swept keys).
"""

from __future__ import annotations

import io

import numpy as np

from twinbench.engines.harness import Trace
from twinbench.system.faults import first_fault_time
from twinbench.system.scenario import Scenario

DETECTION_COLUMNS = ("approach", "detector", "run", "fault", "fault_time_s", "alarm_time_s", "latency_s")


def alarm_times_s(trace: Trace) -> np.ndarray:
    """Alarm time per run (s), NaN where there was none."""
    return np.where(trace.alarm_tick >= 0, trace.alarm_tick * _period(trace), np.nan)


def _period(trace: Trace) -> float:
    return float(trace.time_s[1] - trace.time_s[0]) if len(trace.time_s) > 1 else 0.0


def detections_csv(
    traces: list[tuple[Trace, float | None]],
    columns: tuple[str, ...] = (),
    values: list[tuple[str, ...]] | None = None,
) -> str:
    """The text of ``detections.csv`` for (trace, fault time) pairs (None: fault-free); ``columns``
    after :data:`DETECTION_COLUMNS`, with ``values[i]`` the cells of trace i's rows."""
    if values is not None and (len(values) != len(traces) or any(len(v) != len(columns) for v in values)):
        raise ValueError("detections_csv: one value per column for every trace")
    buf = io.StringIO()
    buf.write(",".join((*DETECTION_COLUMNS, *columns)) + "\n")
    for i, (tr, t_f) in enumerate(traces):
        alarms = alarm_times_s(tr)
        tail = "".join(f",{v}" for v in values[i]) if values is not None else ""
        for r in range(tr.n_runs):
            a = alarms[r]
            ft = "" if t_f is None else f"{t_f:g}"
            at = "" if np.isnan(a) else f"{a:g}"
            lat = "" if (np.isnan(a) or t_f is None) else f"{a - t_f:g}"
            buf.write(f"{tr.approach},{tr.detector},{r},{tr.fault},{ft},{at},{lat}{tail}\n")
    return buf.getvalue()


def _hours(trace: Trace, from_s: float = 0.0) -> np.ndarray:
    """Hours each run was monitored from ``from_s`` (until its alarm, or to the last tick)."""
    end = trace.time_s[-1] + _period(trace)
    stop = np.where(trace.alarm_tick >= 0, trace.alarm_tick * _period(trace), end)
    return np.clip(stop - from_s, 0.0, None) / 3600.0


def false_alarm_summary(trace: Trace) -> dict[str, object]:
    """False alarms of fault-free runs: count, per hour, mean run length to a false alarm."""
    alarms = int((trace.alarm_tick >= 0).sum())
    hours = float(_hours(trace).sum())
    return {
        "false_alarms": alarms,
        "hours_monitored": hours,
        "false_alarms_per_hour": alarms / hours if hours > 0 else None,
        "mean_run_length_h": hours / alarms if alarms else None,
        "mean_run_length_lower_bound_h": None if alarms else hours,
    }


def heater_power_w(scenario: Scenario) -> np.ndarray:
    """The true heater power at each tick (W), faults included."""
    cf = scenario.compiled_faults()
    steps = np.arange(scenario.n_ticks) * scenario.steps_per_tick
    power = np.full(scenario.n_ticks, scenario.plant.truth.heater_power_w)
    for c, k in enumerate(cf.change_steps):
        power[steps >= k] = cf.change_params[c, 4] * cf.change_params[c, 5]
    return power


def detection_summary(trace: Trace, scenario: Scenario, deadline_s: float) -> dict[str, object]:
    """Latency, misses and the safety figures of a trace of faulty runs of the incubator."""
    t_f = first_fault_time(scenario.faults)
    return detection_summary_at(trace, t_f, deadline_s, None if t_f is None else heater_power_w(scenario))


def detection_summary_at(
    trace: Trace, t_f: float | None, deadline_s: float, power_w: np.ndarray | None
) -> dict[str, object]:
    """:func:`detection_summary` for a fault at ``t_f`` (None: the false alarms of fault-free runs).

    ``power_w`` is the true actuator power per tick (the incubator's heater, W); None for a plant
    model, whose ``heater_energy_after_fault_kj_mean`` is then null and whose ``_c`` figures
    (``max_true_t_after_fault_c``, ``final_true_t_mean_c``) are its measured state, in its unit.
    """
    if t_f is None:
        return false_alarm_summary(trace)
    alarms = alarm_times_s(trace)
    before = alarms < t_f
    latency = alarms - t_f
    detected = (~np.isnan(alarms)) & ~before & (latency <= deadline_s)
    lat_ok = latency[detected]
    after = trace.time_s >= t_f
    period = _period(trace)
    energy = None if power_w is None else (trace.command[:, after] * power_w[after] * period).sum(axis=1)
    out: dict[str, object] = {
        "runs": trace.n_runs,
        "detected_within_deadline": int(detected.sum()),
        "missed": int((~detected & ~before).sum()),
        "alarms_before_fault": int(before.sum()),
        "deadline_s": deadline_s,
        "latency_median_s": float(np.median(lat_ok)) if lat_ok.size else None,
        "latency_mean_s": float(np.mean(lat_ok)) if lat_ok.size else None,
        "latency_range_s": [float(lat_ok.min()), float(lat_ok.max())] if lat_ok.size else None,
        "max_true_t_after_fault_c": float(trace.true_t[:, after].max()) if after.any() else None,
        "final_true_t_mean_c": float(trace.true_t[:, -1].mean()),
        "heater_energy_after_fault_kj_mean": None if energy is None else float(energy.mean() / 1000.0),
    }
    if np.isfinite(trace.sigma_fused).any() or trace.syncs.any():
        out["stopped_fusing_after_alarm"] = stopped_fusing(trace)
    return out


def stopped_fusing(trace: Trace) -> bool | None:
    """True if no run fused or reset after its alarm (None if no run alarmed)."""
    alarmed = np.nonzero(trace.alarm_tick >= 0)[0]
    if alarmed.size == 0:
        return None
    for r in alarmed:
        a = trace.alarm_tick[r]
        if trace.syncs[r, a:].any() or np.isfinite(trace.sigma_fused[r, a:]).any():
            return False
    return True
