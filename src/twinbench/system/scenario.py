"""The closed-loop system a run simulates: plant, sensor, controller, faults and clock.

A :class:`Scenario` is the description every engine and every estimator factory reads; the
engines (:mod:`twinbench.engines.harness`) run it, the approaches (:mod:`twinbench.estimators`)
are built from it. It lives with the system's roles so that both can use it without importing
each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twinbench.core.arith import FUSE_WHEN
from twinbench.core.errors import TwinbenchError, require_positive
from twinbench.system.controllers import BangBang
from twinbench.system.faults import CompiledFaults, Fault, compile_faults
from twinbench.system.plants import RELIABILITY_LIMIT_C, PlantPreset
from twinbench.system.sensors import AveragedSensor


def check_fuse_when(value: str) -> None:
    """One-line error unless ``value`` is one of :data:`~twinbench.core.arith.FUSE_WHEN`."""
    if value not in FUSE_WHEN:
        raise TwinbenchError(f"fuse_when must be one of {', '.join(FUSE_WHEN)}, got {value!r}")


@dataclass(frozen=True)
class Scenario:
    """Everything a closed-loop run needs except the approach, the number of runs and the seed."""

    plant: PlantPreset
    sensor: AveragedSensor = field(default_factory=AveragedSensor)
    controller: BangBang = field(default_factory=BangBang)
    reliability_limit_c: float = RELIABILITY_LIMIT_C
    """MDTS resets its twin when the twin's σ_T exceeds this (°C); paper: 0.3."""
    duration_s: float = 2500.0
    numerical_error: bool = True
    """Paper semantics: add dt² to the twin's σ after every Euler step (the authors' term)."""
    faults: tuple[Fault, ...] = ()
    """Faults of the true plant and its sensor (none by default)."""
    fuse_when: str = "always"
    """When MDTS fuses reading and twin (:data:`~twinbench.core.arith.FUSE_WHEN`): ``always`` (the
    authors' code) or ``consistent`` (the paper's text: check first, Secs. 4.2, 4.3.2)."""

    def __post_init__(self) -> None:
        require_positive("reliability_limit_c", self.reliability_limit_c)
        check_fuse_when(self.fuse_when)
        require_positive("duration_s", self.duration_s)
        if self.duration_s < self.plant.solver_step_s:
            raise TwinbenchError(f"duration_s={self.duration_s} is shorter than one solver step")
        if self.duration_s < self.plant.control_period_s:
            raise TwinbenchError(
                f"duration_s={self.duration_s:g} is shorter than one control period "
                f"({self.plant.control_period_s:g} s): the run would have no switch and no table row"
            )
        period = self.sensor.period_s
        if period > 0:
            steps = period / self.plant.solver_step_s
            if period > self.plant.control_period_s or abs(steps - round(steps)) > 1e-9 * steps:
                raise TwinbenchError(
                    f"sensor period_s={period:g} must be at most the control period "
                    f"({self.plant.control_period_s:g} s) and a whole number of solver steps "
                    f"({self.plant.solver_step_s:g} s)"
                )
        for i, f in enumerate(self.faults):
            if f.start_s >= self.duration_s:
                raise TwinbenchError(
                    f"faults[{i}].start_s={f.start_s:g} is not before the end of the run "
                    f"(duration_s={self.duration_s:g}): the fault would never act"
                )

    @property
    def steps_per_tick(self) -> int:
        return int(round(self.plant.control_period_s / self.plant.solver_step_s))

    @property
    def n_steps(self) -> int:
        """Solver steps: t = 0, dt, ..., duration (the reference's ``while (time <= simulationTime)``)."""
        return int(round(self.duration_s / self.plant.solver_step_s)) + 1

    @property
    def sample_steps(self) -> int:
        """Solver steps between the sensor's samples; 0: no sensor period (read when asked)."""
        return int(round(self.sensor.period_s / self.plant.solver_step_s)) if self.sensor.period_s > 0 else 0

    @property
    def n_samples(self) -> int:
        """The sensor's samples in a run with a sensor period (steps 0, p, 2p, ...)."""
        return (self.n_steps - 1) // self.sample_steps + 1 if self.sample_steps else 0

    @property
    def n_ticks(self) -> int:
        return (self.n_steps - 1) // self.steps_per_tick + 1

    @property
    def tick_times_s(self) -> np.ndarray:
        return np.arange(self.n_ticks) * self.plant.control_period_s

    def compiled_faults(self) -> CompiledFaults:
        return compile_faults(self.faults, self.plant.truth, self.plant.solver_step_s)


def paper_scenario(plant: PlantPreset, duration_s: float | None = None) -> Scenario:
    """The paper's set-up for a plant preset: averaged DS18S20 pair, band from the preset, c = 0.95."""
    return Scenario(
        plant=plant,
        sensor=AveragedSensor(half_width_c=0.5, n_sensors=2, quantisation_c=0.0),
        controller=BangBang(lower_c=plant.lower_c, upper_c=plant.upper_c, confidence=0.95),
        reliability_limit_c=RELIABILITY_LIMIT_C,
        duration_s=plant.duration_s if duration_s is None else duration_s,
    )
