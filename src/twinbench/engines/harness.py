"""The closed-loop harness: seeds, per-run random streams, and one trace per approach.

The true plant is driven by the heater command of the approach under study (the paper's
error-measurement architecture, Fig. 10). All runs of a batch advance together.

Randomness: one :class:`numpy.random.SeedSequence` per experiment; run i uses its child
``SeedSequence(entropy, spawn_key=(i,))`` (what ``root.spawn(n)[i]`` returns) and, under it, one
stream per purpose (:data:`STREAM_TICK_READINGS`, :data:`STREAM_EVENT_READINGS`,
:data:`STREAM_ESTIMATOR`). Every approach of
run i reads the same streams, so the approaches see the same sensor errors at the same ticks
(common random numbers), and nothing depends on how runs are batched or on the number of workers.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from twinbench.core import arith
from twinbench.core.errors import TwinbenchError, require_non_negative
from twinbench.detectors import base as detectors
from twinbench.detectors.base import AnyDetector, Detector, DetectorSignals
from twinbench.engines import lockstep
from twinbench.estimators.approaches import Approach
from twinbench.estimators.base import KnownInputs, TickEstimate, TickEstimator, initial_state
from twinbench.system import controllers
from twinbench.system.faults import CompiledFaults, label
from twinbench.system.scenario import Scenario, paper_scenario  # noqa: F401 (re-exported: its former home)

STREAM_TICK_READINGS = 0
"""Per-run stream of the sensor uniforms read at control ticks, shape (n_ticks, n_sensors)."""
STREAM_EVENT_READINGS = 1
"""Per-run stream of the sensor uniforms read between ticks (MDTS resets), drawn in order."""
STREAM_ESTIMATOR = 2
"""Per-run stream handed to a stochastic estimator (``init_random``: ensemble, particle filters)."""


@dataclass(frozen=True)
class Trace:
    """What one approach did in every run: per control tick, run axis first."""

    approach: str
    time_s: np.ndarray
    """Tick times (n_ticks,), s."""
    true_t: np.ndarray
    perceived_t: np.ndarray
    perceived_sigma: np.ndarray
    command: np.ndarray
    """Heater command decided at the tick (0/1, int8)."""
    sigma_reading: np.ndarray
    """U′: σ of the reading the approach used (NaN where it uses none)."""
    sigma_model: np.ndarray
    """U: σ_T of the digital twin (NaN where there is none)."""
    sigma_fused: np.ndarray
    """μ: σ of the fused value (NaN where there is none)."""
    syncs: np.ndarray
    """Times the twin took information from the physical side in (tick n, tick n+1] (int)."""
    final_twin_sigma: np.ndarray
    """σ of the twin's (T, Th) after the last step, (n_runs, 2); NaN without a twin."""
    reading: np.ndarray
    """The averaged box reading at the tick (every approach has the sensor, used or not)."""
    model_t: np.ndarray
    """The twin's / filter's predicted T at the tick before using the reading (NaN: none)."""
    innovation_var: np.ndarray
    """Variance of (reading − model_t) as the approach models it: σ_model² + σ_reading² for a
    twin, H P⁻ Hᵀ + R for a Kalman filter (NaN: none)."""
    alarm_tick: np.ndarray
    """(n_runs,) tick index of the detector's (latching) alarm, -1 for none."""
    detector: str = "none"
    fault: str = "none"
    measured_state: int = 0
    """Column of ``final_twin_sigma`` that is the measured state (0: the incubator's T; a plant
    model's ``measured``)."""
    actuator: str = ""
    """Name of the actuator whose commands and controlled output this trace holds (blank: the
    incubator's engines, the one heater)."""
    channels: tuple[Trace, ...] = ()
    """A plant with several actuators: the traces of the others (each its actuator's commands and
    the output its controller watches; alarms, syncs and final σ's are the run's), this one the first's."""
    sigma_hidden: np.ndarray | None = None
    """(n_runs, n_ticks) σ of the twin's unmeasured state at the tick (the incubator's heater
    temperature Th; NaN without a twin); None: not recorded (per-tick estimators, plant models)."""

    @property
    def n_runs(self) -> int:
        return int(self.true_t.shape[0])


def check_runs(n_runs: int) -> int:
    """The number of runs as an int >= 1, or a one-line error."""
    whole = isinstance(n_runs, (int, np.integer)) or (
        isinstance(n_runs, float) and np.isfinite(n_runs) and float(n_runs).is_integer()
    )
    if isinstance(n_runs, bool) or not whole or n_runs < 1:
        raise TwinbenchError(f"runs must be a whole number >= 1, got {n_runs!r}")
    return int(n_runs)


def run_stream(entropy: int, run: int, purpose: int) -> np.random.Generator:
    """The generator of one run's stream for one purpose (see the module docstring)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy, spawn_key=(run, purpose))))


def tick_uniforms(entropy: int, runs: np.ndarray, n_ticks: int, n_sensors: int) -> np.ndarray:
    """Sensor uniforms at every tick for the given run indices: (len(runs), n_ticks, n_sensors)."""
    return np.stack([run_stream(entropy, int(r), STREAM_TICK_READINGS).random((n_ticks, n_sensors)) for r in runs])


def event_uniforms(entropy: int, runs: np.ndarray, n_events: int, n_sensors: int) -> np.ndarray:
    """The first ``n_events`` between-tick readings' uniforms of each run (a prefix of one stream)."""
    return np.stack([run_stream(entropy, int(r), STREAM_EVENT_READINGS).random((n_events, n_sensors)) for r in runs])


def estimator_streams(entropy: int, runs: np.ndarray) -> list[np.random.Generator]:
    """The :data:`STREAM_ESTIMATOR` generators of the given (global) run indices, in order."""
    return [run_stream(entropy, int(r), STREAM_ESTIMATOR) for r in runs]


def _tile(v: np.ndarray, n: int) -> np.ndarray:
    return np.ascontiguousarray(np.tile(np.asarray(v, dtype=float), (n, 1)))


def _per_run(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` repeated for n runs, shape (n, *a.shape): a writable C-ordered copy for any n and
    shape, so the kernels see one array type (``np.array`` of a broadcast keeps its strides' order:
    F or non-contiguous for n > 1, read-only views for n = 1 — each another compile)."""
    return np.broadcast_to(a, (n, *np.shape(a))).copy(order="C")


def _loop_inputs(
    scenario: Scenario, runs: np.ndarray, entropy: int, detector: AnyDetector | None
) -> tuple[AnyDetector, CompiledFaults, np.ndarray, np.ndarray]:
    """What both incubator loops start from: the detector (none: :func:`~twinbench.detectors.base.no_detector`),
    the compiled faults, the run indices (int64) and their sensor uniforms per tick."""
    det = detectors.no_detector() if detector is None else detector
    runs = np.asarray(runs, dtype=np.int64)
    return (
        det,
        scenario.compiled_faults(),
        runs,
        tick_uniforms(entropy, runs, scenario.n_ticks, scenario.sensor.n_sensors),
    )


def run_paper(
    scenario: Scenario, approach: Approach, runs: np.ndarray, entropy: int, detector: Detector | None = None
) -> Trace:
    """Run one approach in the paper's lock-step semantics for the given run indices."""
    det, cf, runs, ticks = _loop_inputs(scenario, runs, entropy, detector)
    n, p, sensor, nt = len(runs), scenario.plant, scenario.sensor, scenario.n_ticks
    tw = p.twin_initial
    plant = lockstep.TruePlant(
        _tile(p.truth.as_array(), n),
        _tile([p.truth_initial.t_c, p.truth_initial.th_c], n),
        cf.change_steps,
        _per_run(cf.change_params, n),
        float(p.t_room_c),
    )
    twin = lockstep.PaperTwin(
        _tile(p.twin.as_array(), n),
        _tile(p.twin_sigma.as_array(), n),
        _tile([tw.t_c, tw.th_c], n),
        _tile([tw.t_sigma_c, tw.th_sigma_c], n),
        bool(p.shared_initial_object),
        float(p.solver_step_s**2) if scenario.numerical_error else 0.0,
    )
    ctl = scenario.controller
    loop = lockstep.LoopSpec(
        approach.code,
        float(p.solver_step_s),
        scenario.n_steps,
        scenario.steps_per_tick,
        float(ctl.lower_c),
        float(ctl.upper_c),
        bool(approach.uncertainty_aware),
        float(ctl.confidence),
        float(scenario.reliability_limit_c),
        scenario.fuse_when == "consistent",
    )
    spec = lockstep.DetectorSpec(int(det.kind), float(det.p1), float(det.p2), int(det.n_consecutive))
    pool = 64
    while True:
        sens = lockstep.SensorSpec(
            float(sensor.half_width_c),
            float(sensor.quantisation_c),
            float(sensor.sigma_c),
            int(cf.bias_step),
            float(cf.bias_c),
            int(cf.stuck_step),
            ticks if not scenario.sample_steps else tick_uniforms(entropy, runs, scenario.n_samples, sensor.n_sensors),
            event_uniforms(entropy, runs, pool, sensor.n_sensors),
            scenario.sample_steps,
        )
        out = lockstep.LockstepOut(
            np.empty((n, nt)),
            np.empty((n, nt)),
            np.empty((n, nt)),
            np.zeros((n, nt), dtype=np.int8),
            np.empty((n, nt)),
            np.empty((n, nt)),
            np.zeros((n, nt), dtype=np.int32),
            np.empty((n, 2)),
            np.zeros(n, dtype=np.int64),
            np.empty((n, nt)),
            np.empty((n, nt)),
            np.empty(n, dtype=np.int64),
            np.empty((n, nt)),
        )
        lockstep.run_lockstep(plant, twin, loop, sens, spec, out)
        if out.events_used.max(initial=0) <= pool:
            break
        pool = int(out.events_used.max()) * 2
    sig_reading = np.full((n, nt), sensor.sigma_c if approach.uses_reading else np.nan)
    return Trace(
        approach=approach.name,
        time_s=scenario.tick_times_s,
        true_t=out.true_t,
        perceived_t=out.perceived,
        perceived_sigma=out.perceived_sigma,
        command=out.command,
        sigma_reading=sig_reading,
        sigma_model=out.sigma_model,
        sigma_fused=out.sigma_fused,
        syncs=out.resets.astype(np.int64),
        final_twin_sigma=out.final_sigma,
        reading=out.reading,
        model_t=out.model_t,
        innovation_var=out.sigma_model**2 + sensor.sigma_c**2,
        alarm_tick=out.alarm_tick,
        detector=det.name,
        fault=label(scenario.faults),
        sigma_hidden=out.sigma_hidden,
    )


def _record_tick(
    out: dict[str, np.ndarray], k: int, true_t: np.ndarray, reading: np.ndarray, est: TickEstimate
) -> None:
    """Tick k's columns of :func:`run_tick`'s per-tick outputs (fused: the σ where the estimator synced)."""
    out["true"][:, k] = true_t
    out["perceived"][:, k] = est.x
    out["sigma"][:, k] = est.sigma
    out["reading"][:, k] = reading
    out["model"][:, k] = est.prior_x
    out["model_sigma"][:, k] = est.prior_sigma
    out["fused"][:, k] = np.where(est.synced, est.sigma, np.nan)
    out["innovation_var"][:, k] = est.innovation_var


def run_tick(
    scenario: Scenario, estimator: TickEstimator, runs: np.ndarray, entropy: int, detector: AnyDetector | None = None
) -> Trace:
    """Run a per-tick estimator in the same closed loop, for the given run indices.

    The estimator gets the known inputs as :class:`~twinbench.estimators.base.KnownInputs` (heater
    command held since the last tick, the scenario's room temperature); the detector (built-in or
    plug-in) gets :class:`~twinbench.detectors.base.DetectorSignals` through its ``step``.

    The true plant advances between ticks with the very Euler arithmetic of the lock-step kernel
    (:func:`twinbench.engines.lockstep.advance_truth`: one solver step before the first tick, then one
    control period of steps between ticks, as in the reference loop), and the sensor errors come
    from the same per-run streams, so a tick estimator and a lock-step approach of the same run see
    the same truth under the same commands and the same readings.
    """
    det, cf, runs, ticks = _loop_inputs(scenario, runs, entropy, detector)
    n, p, sensor, nt = len(runs), scenario.plant, scenario.sensor, scenario.n_ticks
    spt = scenario.steps_per_tick
    truth = _tile(p.truth.as_array(), n)
    change_params = _per_run(cf.change_params, n)
    det_state = det.init(n)
    room = np.full(n, float(p.t_room_c))
    alarmed = np.zeros(n, dtype=bool)
    alarm_tick = np.full(n, -1, dtype=np.int64)
    last_reading = np.full(n, np.nan)
    x = _tile([p.truth_initial.t_c, p.truth_initial.th_c], n)
    heat = np.zeros(n)
    heating = np.zeros(n, dtype=bool)
    state = initial_state(estimator, n, lambda: estimator_streams(entropy, runs))
    names = ("true", "perceived", "sigma", "reading", "model", "model_sigma", "fused", "innovation_var")
    out = {k: np.empty((n, nt)) for k in names}
    command = np.zeros((n, nt), dtype=np.int8)
    syncs = np.zeros((n, nt), dtype=np.int64)
    for k in range(nt):
        k0 = 0 if k == 0 else (k - 1) * spt + 1
        lockstep.advance_truth(
            x,
            heat,
            truth,
            cf.change_steps,
            change_params,
            k0,
            1 if k == 0 else spt,
            float(p.t_room_c),
            float(p.solver_step_s),
        )
        step_k = k * spt
        reading = arith.sensor_fault_arrays(
            sensor.read(x[:, 0], ticks[:, k]), step_k, cf.bias_step, cf.bias_c, cf.stuck_step, last_reading
        )
        inputs = KnownInputs(heater=heat.copy(), room_c=room.copy())
        state, est = estimator.step(state, reading, inputs, 0.0 if k == 0 else float(p.control_period_s))
        signals = DetectorSignals(
            tick=k,
            time_s=float(k * p.control_period_s),
            reading=reading,
            sigma_reading=float(sensor.sigma_c),
            prior_x=est.prior_x,
            prior_sigma=est.prior_sigma,
            innovation_var=est.innovation_var,
        )
        det_state, alarm_now = det.step(det_state, signals)
        fresh = alarm_now & ~alarmed
        alarm_tick[fresh] = k
        alarmed |= fresh
        heating = controllers.step(heating, est.x, est.sigma, scenario.controller, estimator.uncertainty_aware)
        heating &= ~alarmed
        heat = heating.astype(float)
        _record_tick(out, k, x[:, 0], reading, est)
        command[:, k] = heating
        syncs[:, k] = est.synced
    return Trace(
        approach=estimator.name,
        time_s=scenario.tick_times_s,
        true_t=out["true"],
        perceived_t=out["perceived"],
        perceived_sigma=out["sigma"],
        command=command,
        sigma_reading=np.full((n, nt), sensor.sigma_c),
        sigma_model=out["model_sigma"],
        sigma_fused=out["fused"],
        syncs=syncs,
        final_twin_sigma=np.full((n, 2), np.nan),
        reading=out["reading"],
        model_t=out["model"],
        innovation_var=out["innovation_var"],
        alarm_tick=alarm_tick,
        detector=det.name,
        fault=label(scenario.faults),
    )


def run(
    scenario: Scenario, approach: Approach, n_runs: int, entropy: int, detector: AnyDetector | None = None
) -> Trace:
    """All ``n_runs`` runs of one approach, seeded by ``entropy`` (the experiment's SeedSequence).

    ``detector`` (default none) watches the approach's model and reading; its alarm latches safe
    mode. An approach without a model (GT, PT, UAPT) cannot run a detector.
    """
    return run_indices(scenario, approach, np.arange(check_runs(n_runs)), entropy, detector)


def run_indices(
    scenario: Scenario, approach: Approach, runs: np.ndarray, entropy: int, detector: AnyDetector | None = None
) -> Trace:
    """The given runs (indices into the experiment's runs) of one approach; see :func:`run`.

    Run i's numbers depend only on (entropy, i), so any split of the runs into blocks, computed
    anywhere, concatenates (:func:`concat`) to exactly the trace of :func:`run`.
    """
    require_non_negative("seed", entropy)
    runs = np.asarray(runs, dtype=np.int64)
    if runs.ndim != 1 or runs.size == 0 or np.any(runs < 0):
        raise TwinbenchError("runs must be a non-empty list of run indices >= 0")
    if detector is not None and not (isinstance(detector, Detector) and detector.kind == detectors.NONE):
        if not approach.uses_twin:
            raise TwinbenchError(f"approach {approach.name} has no model for detector {detector.name} to watch")
    if approach.code is not None:
        if detector is not None and not isinstance(detector, Detector):
            raise TwinbenchError(
                f"detector {detector.name} is a plug-in: it runs on per-tick estimators, not on {approach.name}'s "
                "compiled lock-step kernel (paper semantics); use a per-tick approach (e.g. MDTS-L, KF)"
            )
        return run_paper(scenario, approach, runs, int(entropy), detector)
    if scenario.sensor.period_s > 0:
        raise TwinbenchError(
            f"sensor period_s = {scenario.sensor.period_s:g}: a sensor period is modelled in the lock-step loop "
            f"of GT, PT, UAPT, UADT and MDTS only, not for {approach.name}"
        )
    tr = run_tick(scenario, approach.make_estimator(scenario), runs, int(entropy), detector)
    return tr if tr.approach == approach.name else dataclasses.replace(tr, approach=approach.name)


def split(trace: Trace, names: list[str]) -> list[Trace]:
    """A trace of ``len(names)`` equal row blocks (estimators run side by side) cut into one trace
    per block, named ``names``: the inverse of :func:`concat` for equal blocks."""
    n = trace.n_runs // len(names)
    if n * len(names) != trace.n_runs:
        raise TwinbenchError(f"{trace.n_runs} rows do not split into {len(names)} equal blocks")
    out: list[Trace] = []
    for i, name in enumerate(names):
        part: dict[str, object] = {}
        for f in dataclasses.fields(Trace):
            v = getattr(trace, f.name)
            part[f.name] = v[i * n : (i + 1) * n].copy() if isinstance(v, np.ndarray) and f.name != "time_s" else v
        part["approach"] = name
        part["channels"] = tuple(split(c, names)[i] for c in trace.channels)
        out.append(Trace(**part))  # type: ignore[arg-type]
    return out


def concat(traces: list[Trace]) -> Trace:
    """Traces of consecutive run blocks of one approach joined along the run axis."""
    first = traces[0]
    if len(traces) == 1:
        return first
    joined: dict[str, object] = {}
    for f in dataclasses.fields(Trace):
        v = getattr(first, f.name)
        if isinstance(v, np.ndarray) and f.name != "time_s":
            joined[f.name] = np.concatenate([getattr(t, f.name) for t in traces], axis=0)
        else:
            joined[f.name] = v
    joined["channels"] = tuple(concat([t.channels[i] for t in traces]) for i in range(len(first.channels)))
    return Trace(**joined)  # type: ignore[arg-type]
