"""Fault scenarios, applied to the *true* plant and its sensor only (the twin does not know).

Each fault is a frozen record; several combine (parameter factors multiply). None is the default.
A fault is active for the solver steps with t_k = k·dt ≥ ``start_s`` (and < ``end_s`` for a lid
opening). The paper's reference fault (``MitigatedControlFailureComparisonRun.java`` in
atenearesearchgroup/uncertainty-mitigation-dts: after 600 s, G_box 0.74 → 6 and
C_heater 243.46 → 153.46) is :func:`reference_fault`.

:func:`compile_faults` turns a tuple of faults into the arrays the engines read: a schedule of
true-parameter sets (change points in solver steps) and the sensor-fault steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np

from twinbench.core.errors import TwinbenchError, require_finite, require_non_negative, require_positive
from twinbench.system.plants import IncubatorParams

# parameter indices in IncubatorParams field order
_C_AIR, _G_BOX, _C_HEATER, _G_HEATER, _V, _I = range(6)


@dataclass(frozen=True)
class InsulationLoss:
    """From ``start_s`` on, G_box × ``g_box_factor`` (and C_heater × ``c_heater_factor``)."""

    start_s: float
    g_box_factor: float
    c_heater_factor: float = 1.0

    def __post_init__(self) -> None:
        require_non_negative("insulation_loss start_s", self.start_s)
        require_positive("insulation_loss g_box_factor", self.g_box_factor)
        require_positive("insulation_loss c_heater_factor", self.c_heater_factor)


@dataclass(frozen=True)
class LidOpen:
    """G_box × ``g_box_factor`` for t in [``start_s``, ``end_s``)."""

    start_s: float
    end_s: float
    g_box_factor: float

    def __post_init__(self) -> None:
        require_non_negative("lid_open start_s", self.start_s)
        require_finite("lid_open end_s", self.end_s)
        if not self.end_s > self.start_s:
            raise TwinbenchError(f"lid_open end_s={self.end_s} must be after start_s={self.start_s}")
        require_positive("lid_open g_box_factor", self.g_box_factor)


@dataclass(frozen=True)
class HeaterPowerLoss:
    """From ``start_s`` on, the heater delivers ``power_factor`` of its power (current × factor)."""

    start_s: float
    power_factor: float

    def __post_init__(self) -> None:
        require_non_negative("heater_power_loss start_s", self.start_s)
        require_non_negative("heater_power_loss power_factor", self.power_factor)
        if self.power_factor >= 1.0:
            raise TwinbenchError(f"heater_power_loss power_factor must be < 1, got {self.power_factor!r}")


@dataclass(frozen=True)
class SensorBias:
    """From ``start_s`` on, every reading is off by ``bias_c`` (°C)."""

    start_s: float
    bias_c: float

    def __post_init__(self) -> None:
        require_non_negative("sensor_bias start_s", self.start_s)
        require_finite("sensor_bias bias_c", self.bias_c)


@dataclass(frozen=True)
class StuckSensor:
    """From ``start_s`` on, the reading stays at the last value read before ``start_s``."""

    start_s: float

    def __post_init__(self) -> None:
        require_non_negative("stuck_sensor start_s", self.start_s)


Fault = Union[InsulationLoss, LidOpen, HeaterPowerLoss, SensorBias, StuckSensor]
FAULT_KINDS: dict[str, type] = {
    "insulation_loss": InsulationLoss,
    "lid_open": LidOpen,
    "heater_power_loss": HeaterPowerLoss,
    "sensor_bias": SensorBias,
    "stuck_sensor": StuckSensor,
}
FAULT_DESCRIPTIONS: dict[str, str] = {
    "insulation_loss": "G_box (and optionally C_heater) multiplied from a time on: the box breaks",
    "lid_open": "G_box multiplied over an interval: the lid is open",
    "heater_power_loss": "the heater delivers a fraction of its power from a time on",
    "sensor_bias": "every reading offset by a bias from a time on",
    "stuck_sensor": "the reading freezes at its last value from a time on",
}


def reference_fault() -> InsulationLoss:
    """The paper's failure: at 600 s, G_box 0.74 → 6 and C_heater 243.46 → 153.46 (reference code)."""
    return InsulationLoss(start_s=600.0, g_box_factor=6.0 / 0.74, c_heater_factor=153.46 / 243.46)


def first_fault_time(faults: tuple[Fault, ...]) -> float | None:
    """The earliest start time of the faults, or None for a fault-free run."""
    return min((f.start_s for f in faults), default=None)


def label(faults: tuple[Fault, ...]) -> str:
    """A short text naming the faults (``none`` when fault-free), for the ``fault`` column."""
    if not faults:
        return "none"
    names = {v: k for k, v in FAULT_KINDS.items()}
    return "+".join(names[type(f)] for f in faults)


@dataclass(frozen=True)
class CompiledFaults:
    """Arrays the engines read. Steps are solver-step indices; -1 means never."""

    change_steps: np.ndarray
    """(n_changes,) int64, increasing: at step k ≥ change_steps[c] the true parameters become ..."""
    change_params: np.ndarray
    """(n_changes, 6): ... change_params[c] (IncubatorParams order)."""
    bias_step: int
    bias_c: float
    stuck_step: int


def _step_of(t_s: float, dt_s: float) -> int:
    """First solver step k with k·dt ≥ t (to 1e-9 of a step)."""
    return int(np.ceil(t_s / dt_s - 1e-9))


def compile_faults(faults: tuple[Fault, ...], truth: IncubatorParams, dt_s: float) -> CompiledFaults:
    """The parameter schedule and sensor-fault steps of ``faults`` for the true plant ``truth``."""
    if sum(isinstance(f, SensorBias) for f in faults) > 1 or sum(isinstance(f, StuckSensor) for f in faults) > 1:
        raise TwinbenchError("at most one sensor_bias and one stuck_sensor fault per run")
    edges: set[int] = set()
    for f in faults:
        if isinstance(f, (InsulationLoss, HeaterPowerLoss)):
            edges.add(_step_of(f.start_s, dt_s))
        elif isinstance(f, LidOpen):
            edges.update({_step_of(f.start_s, dt_s), _step_of(f.end_s, dt_s)})
    steps = np.array(sorted(edges), dtype=np.int64)
    base = truth.as_array()
    params = np.empty((len(steps), 6))
    for c, k in enumerate(steps):
        p = base.copy()
        for f in faults:
            if isinstance(f, InsulationLoss) and k >= _step_of(f.start_s, dt_s):
                p[_G_BOX] *= f.g_box_factor
                p[_C_HEATER] *= f.c_heater_factor
            elif isinstance(f, LidOpen) and _step_of(f.start_s, dt_s) <= k < _step_of(f.end_s, dt_s):
                p[_G_BOX] *= f.g_box_factor
            elif isinstance(f, HeaterPowerLoss) and k >= _step_of(f.start_s, dt_s):
                p[_I] *= f.power_factor
        params[c] = p
    bias = next((f for f in faults if isinstance(f, SensorBias)), None)
    stuck = next((f for f in faults if isinstance(f, StuckSensor)), None)
    return CompiledFaults(
        change_steps=steps,
        change_params=params,
        bias_step=-1 if bias is None else _step_of(bias.start_s, dt_s),
        bias_c=0.0 if bias is None else float(bias.bias_c),
        stuck_step=-1 if stuck is None else _step_of(stuck.start_s, dt_s),
    )
