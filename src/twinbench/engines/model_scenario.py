"""The closed-loop set-up of a plant model and what its per-tick loops write: shared by the
paper-semantics loop (:mod:`twinbench.engines.model_loop`) and the compiled per-tick loop
(:mod:`twinbench.engines.tick_loop`), so neither imports the other for them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from twinbench.core.errors import TwinbenchError
from twinbench.engines.harness import Trace
from twinbench.system.controllers import BangBang
from twinbench.system.faults import SensorBias, StuckSensor
from twinbench.system.model import ParameterFault, PlantModel, StuckActuator, check_clock, check_fault_value
from twinbench.system.scenario import check_fuse_when


@dataclass(frozen=True)
class ModelScenario:
    """A closed-loop set-up of a plant model: its clock and limits, the faults of the run."""

    model: PlantModel
    duration_s: float
    reliability_limit: float
    numerical_error: bool = True
    """Paper semantics: add dt² to the twin's σ's after every Euler step (the authors' term)."""
    fault: str | None = None
    """Name of one of the plant's faults (:attr:`PlantModel.faults`), acting from ``fault_start_s``."""
    fault_start_s: float = 0.0
    sensor_faults: tuple[SensorBias | StuckSensor, ...] = ()
    fuse_when: str = "always"
    """When MDTS fuses reading and twin, as :attr:`twinbench.system.scenario.Scenario.fuse_when`."""

    def __post_init__(self) -> None:
        check_fuse_when(self.fuse_when)
        m = self.model
        check_clock(m.name, m.solver_step_s, m.control_period_s, self.duration_s)
        if m.sensor.period_s > 0:
            raise TwinbenchError(
                f"{m.name}: sensor period_s = {m.sensor.period_s:g}: a sensor period is modelled in the incubator "
                "presets' lock-step loop only (GT, PT, UAPT, UADT, MDTS); plant models read at every tick"
            )
        if self.model.reliability_limit != self.reliability_limit:
            # One home for the limit: the run's. Estimators built from ``model`` (MDTS-L's
            # ``make_mdts_l``, plug-ins) read the model's, so it carries the run's too.
            object.__setattr__(self, "model", dataclasses.replace(self.model, reliability_limit=self.reliability_limit))
        if self.fault is not None:
            check_fault_value(self.model, self.model.fault(self.fault))
            if not 0.0 <= self.fault_start_s < self.duration_s:
                raise TwinbenchError(
                    f"fault_start_s={self.fault_start_s:g} is not inside the run (0, {self.duration_s:g})"
                )

    @property
    def n_steps(self) -> int:
        return int(round(self.duration_s / self.model.solver_step_s)) + 1

    @property
    def n_ticks(self) -> int:
        return (self.n_steps - 1) // self.model.steps_per_tick + 1

    @property
    def tick_times_s(self) -> np.ndarray:
        return np.arange(self.n_ticks) * self.model.control_period_s

    @property
    def controller(self) -> BangBang:
        m = self.model
        return BangBang(lower_c=m.lower, upper_c=m.upper, confidence=m.confidence)

    @property
    def controllers(self) -> tuple[BangBang, ...]:
        """The controller of each actuator (its band on its output, the model's confidence)."""
        m = self.model
        return tuple(BangBang(lower_c=a.lower, upper_c=a.upper, confidence=m.confidence) for a in m.actuator_list)

    @property
    def label(self) -> str:
        parts = [self.fault] if self.fault else []
        parts += [type(f).__name__ for f in self.sensor_faults]
        return "+".join(parts) or "none"


def default_scenario(model: PlantModel, fault: str | None = None) -> ModelScenario:
    """The model's own run length and limit; a fault at the model's ``fault_time_s``."""
    return ModelScenario(
        model,
        model.duration_s,
        model.reliability_limit,
        fault=fault,
        fault_start_s=model.fault_time_s if fault else 0.0,
    )


class TruthSpec(NamedTuple):
    """The true plant of every run and its fault schedule (solver-step indices; −1: never)."""

    theta: np.ndarray
    change_steps: np.ndarray
    change_params: np.ndarray
    stuck_step: int
    stuck_cmd: float
    """The stuck actuators' bits of the command code (:func:`twinbench.system.model_kernels.stuck_command`)."""
    stuck_mask: int = 1
    """Bits of the command code that stick (1: the first or only actuator)."""


def schedule(sc: ModelScenario, n: int) -> TruthSpec:
    """The true plant of ``n`` runs and its fault schedule (solver-step indices)."""
    m = sc.model
    theta = np.ascontiguousarray(np.tile(m.truth_params(), (n, 1)))
    steps = np.zeros(0, dtype=np.int64)
    params = np.zeros((n, 0, len(m.parameters)))
    stuck_step, stuck_cmd, stuck_mask = -1, 0.0, 1
    if sc.fault is not None:
        f = m.fault(sc.fault)
        k = int(np.ceil(sc.fault_start_s / m.solver_step_s - 1e-9))
        if isinstance(f, ParameterFault):
            p = m.truth_params()
            i = m.param_names.index(f.param)
            p[i] = f.value if f.value is not None else p[i] * float(f.factor)  # type: ignore[arg-type]
            steps = np.array([k], dtype=np.int64)
            params = np.ascontiguousarray(np.tile(p, (n, 1, 1)))
        elif isinstance(f, StuckActuator):
            names = [a.name for a in m.actuator_list]
            stuck_mask = 2 ** (names.index(f.actuator) if f.actuator else 0)
            stuck_step, stuck_cmd = k, float(f.command * stuck_mask)
    return TruthSpec(theta, steps, params, stuck_step, stuck_cmd, stuck_mask)


def sensor_steps(sc: ModelScenario) -> tuple[int, float, int]:
    """(bias step, bias, stuck step) of the run's sensor faults (solver-step indices; −1: never)."""
    dt = sc.model.solver_step_s
    bias = next((f for f in sc.sensor_faults if isinstance(f, SensorBias)), None)
    stuck = next((f for f in sc.sensor_faults if isinstance(f, StuckSensor)), None)
    return (
        -1 if bias is None else int(np.ceil(bias.start_s / dt - 1e-9)),
        0.0 if bias is None else float(bias.bias_c),
        -1 if stuck is None else int(np.ceil(stuck.start_s / dt - 1e-9)),
    )


class TickOutputs(NamedTuple):
    """What the closed loops of a plant model write (the numpy reference, the paper kernel of
    :mod:`twinbench.engines.model_loop`, :mod:`twinbench.engines.tick_loop`): (n_runs, n_ticks)
    per tick unless said; the columns of their trace. Written, never read, by the kernels."""

    true_x: np.ndarray
    perceived: np.ndarray
    sigma: np.ndarray
    reading: np.ndarray
    model: np.ndarray
    model_sigma: np.ndarray
    fused: np.ndarray
    innovation_var: np.ndarray
    command: np.ndarray
    syncs: np.ndarray
    alarm_tick: np.ndarray
    """(n_runs,): the tick of the detector's first alarm, -1 for none."""
    final_sigma: np.ndarray
    """(n_runs, n_x): the paper twin's σ's at the end (NaN: no such twin)."""
    events_used: np.ndarray
    """(n_runs,): the paper kernel's readings between ticks (MDTS resets)."""


def tick_outputs(n: int, nt: int, nx: int) -> TickOutputs:
    """:class:`TickOutputs` for ``n`` runs of ``nt`` ticks of a plant of ``nx`` states: NaN values,
    zero commands and syncs, no alarm, no between-tick reading."""
    return TickOutputs(
        *(np.full((n, nt), np.nan) for _ in range(8)),
        np.zeros((n, nt), dtype=np.int8),
        np.zeros((n, nt), dtype=np.int64),
        np.full(n, -1, dtype=np.int64),
        np.full((n, nx), np.nan),
        np.zeros(n, dtype=np.int64),
    )


def trace_of(
    sc: ModelScenario, name: str, out: TickOutputs, detector: str, actuator: str, sigma_reading: float
) -> Trace:
    """The :class:`~twinbench.engines.harness.Trace` of one actuator's channel of a closed loop's
    outputs (``sigma_reading``: the reading's σ where the approach uses it, else NaN)."""
    n, nt = out.true_x.shape
    return Trace(
        approach=name,
        time_s=sc.tick_times_s,
        true_t=out.true_x,
        perceived_t=out.perceived,
        perceived_sigma=out.sigma,
        command=out.command,
        sigma_reading=np.full((n, nt), sigma_reading),
        sigma_model=out.model_sigma,
        sigma_fused=out.fused,
        syncs=out.syncs,
        final_twin_sigma=out.final_sigma,
        reading=out.reading,
        model_t=out.model,
        innovation_var=out.innovation_var,
        alarm_tick=out.alarm_tick,
        detector=detector,
        fault=sc.label,
        measured_state=sc.model.measured,
        actuator=actuator,
    )
