"""The interface a per-tick estimator implements (Kalman baselines, linear twins, plug-ins).

An estimator runs once per control tick, for every run at once (run axis first). At tick n the
engine hands it the averaged box reading y_n (σ_reading known from the scenario), the plant's known
inputs held over the interval that just ended (:class:`KnownInputs`: for the incubator the heater
command and the room temperature) and the interval; it returns the temperature the controller
perceives, with its σ, and what it did::

    state = estimator.init(n_runs)
    state, est = estimator.step(state, reading, inputs, interval_s)
    state = estimator.resync(state, reading, sigma_reading, where)      # optional hook
    state = estimator.init_random(rngs)                                  # optional, instead of init

``interval_s`` is the time since the previous tick (0 at the first tick: no prediction).
``est.synced`` is True where the estimator took information from the physical side at this tick
(a Kalman update, say) — the "syncs" of every table. ``est.prior_x`` / ``est.prior_sigma`` are the
model's prediction of T before the reading was used and ``est.innovation_var`` the variance it
assigns to y - prior_x (for NIS and the detectors). An estimator is a frozen record of parameters;
its state is whatever ``init`` returns and is threaded through ``step`` by the engine.

``resync`` (optional) is replay's re-arm rule: after a detector alarm at a sample, the engine
calls it with the runs that alarmed (``where``, bool (n_runs,)) so the estimator can set its
perceived T to the reading ± σ_reading; an estimator without it keeps its state (only the
detector is re-armed).

``init_random`` (optional) is for an estimator that draws random numbers (the ensemble and particle
filters): the engine calls it *instead of* ``init`` with one :class:`numpy.random.Generator` per
run (``rngs[j]`` for the j-th run of the batch), the stream ``STREAM_ESTIMATOR`` of
:mod:`twinbench.engines.harness` keyed by the experiment seed and the run's *global* index. The
estimator keeps the generators in its state and draws only from them (never from numpy's global
state), so its numbers do not depend on batching or workers, and every stochastic approach of run
i sees the same stream (common random numbers). Replay (one run) passes run 0's stream of
``replay.ESTIMATOR_SEED``. :func:`initial_state` is the engines' dispatch.

Backwards compatibility: the built-in estimators also accept a bare heater array in place of the
record (what ``step`` took before :class:`KnownInputs`; the room temperature is then the
scenario's constant one); :func:`heater_of` is that adapter. Plug-ins always get the record.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from twinbench.core.errors import TwinbenchError
from twinbench.core.registry import PLUGIN_FAULTS


@dataclass(frozen=True)
class Inputs:
    """The plant's known inputs over the interval that just ended, each of shape (n_runs,): the one
    record every engine hands an estimator, on every plant (the incubator's engines build it as
    :class:`KnownInputs`, the plant-model engines as :class:`PlantInputs`; both are ``Inputs``)."""

    command: np.ndarray
    """The switched actuator's command held over the interval (0/1, float): the incubator's heater."""
    room_c: np.ndarray | None = None
    """The incubator's room temperature over the interval (°C): the scenario's constant in closed
    loop, the recorded (held) value in replay; None on a plant whose other inputs are constants of
    its model (its parameters)."""

    @property
    def heater(self) -> np.ndarray:
        """The incubator's name for :attr:`command`."""
        return self.command


class KnownInputs(Inputs):
    """:class:`Inputs` on the incubator, built as ``KnownInputs(heater=..., room_c=...)``."""

    def __init__(self, heater: np.ndarray, room_c: np.ndarray) -> None:
        super().__init__(command=heater, room_c=room_c)


class PlantInputs(Inputs):
    """:class:`Inputs` on a :class:`~twinbench.system.model.PlantModel`: the actuator command held
    (the plant's other inputs are constants of the model, its parameters)."""

    def __init__(self, command: np.ndarray) -> None:
        super().__init__(command=command, room_c=None)


def heater_of(inputs: Inputs | np.ndarray) -> np.ndarray:
    """The heater command of ``inputs`` (an :class:`Inputs`, or a bare heater array: the
    signature of ``step`` before the record, kept for the built-in estimators' callers)."""
    return inputs.command if isinstance(inputs, Inputs) else np.asarray(inputs)


class TickEstimate(NamedTuple):
    """What an estimator reports at one tick, each of shape (n_runs,)."""

    x: np.ndarray
    """Perceived temperature (°C), fed to the controller."""
    sigma: np.ndarray
    """Its standard uncertainty (°C)."""
    synced: np.ndarray
    """bool: the reading was used at this tick."""
    prior_x: np.ndarray
    """Predicted T before the reading (NaN if the estimator has no model)."""
    prior_sigma: np.ndarray
    """σ of the prediction (NaN if none)."""
    innovation_var: np.ndarray
    """Variance of reading - prior_x as the estimator models it (NaN if none)."""


class TickEstimator(Protocol):
    """The per-tick estimator interface (see the module docstring)."""

    name: str
    """Label of the estimator (the engines label results with the approach's registered name)."""
    uncertainty_aware: bool
    """True: the uncertainty-aware controller uses x ± σ; False: the classical one uses x."""

    def init(self, n_runs: int) -> Any:
        """The state of ``n_runs`` runs before the first tick (any object; run axis first)."""
        ...

    def step(self, state: Any, reading: np.ndarray, inputs: KnownInputs, interval_s: float) -> tuple[Any, TickEstimate]:
        """One tick: readings (n_runs,), the known inputs held since the last tick, the interval (s)."""
        ...


class Resyncable(Protocol):
    """The optional re-synchronisation hook (replay's re-arm rule, see the module docstring)."""

    def resync(self, state: Any, reading: np.ndarray, sigma_reading: float, where: np.ndarray) -> Any:
        """The state with the runs ``where`` re-synchronised to ``reading`` ± ``sigma_reading``."""
        ...


class RandomInit(Protocol):
    """The optional initialisation with per-run random streams (see the module docstring)."""

    def init_random(self, rngs: Sequence[np.random.Generator]) -> Any:
        """The state of ``len(rngs)`` runs before the first tick; run j draws only from ``rngs[j]``."""
        ...


def initial_state(estimator: Any, n_runs: int, rngs: Callable[[], Sequence[np.random.Generator]]) -> Any:
    """``estimator.init_random(rngs())`` if the estimator has that hook, else ``estimator.init(n_runs)``.

    ``rngs`` builds the per-run generators only when they are needed.
    """
    hook = getattr(estimator, "init_random", None)
    if isinstance(estimator, PluginEstimator):
        hook = estimator.init_random if callable(getattr(estimator.impl, "init_random", None)) else None
    if hook is None:
        return estimator.init(n_runs)
    gens = list(rngs())
    if len(gens) != n_runs:
        raise TwinbenchError(f"{getattr(estimator, 'name', estimator)}: {len(gens)} random streams for {n_runs} runs")
    return hook(gens)


ESTIMATE_FIELDS = TickEstimate._fields


class PluginState(NamedTuple):
    """The state :class:`PluginEstimator` threads through the engine: the plug-in's own state and
    the index of the next tick (so that a bad value is reported with its tick)."""

    tick: int
    inner: Any


@dataclass(frozen=True)
class PluginEstimator:
    """A third-party estimator behind the protocol's checks: wrong return values give one line.

    ``name`` is the registered name (results are labelled with it), ``impl`` the plug-in's object.
    Every call into the plug-in is guarded (:data:`twinbench.core.registry.PLUGIN_FAULTS`) and
    every estimate it returns is validated (:func:`check_tick_estimate`); the state it returns is
    wrapped in :class:`PluginState` (the tick counter), unwrapped again before each call.
    """

    name: str
    impl: Any
    what: str
    """How error messages name the plug-in (its registered name and origin)."""

    @property
    def uncertainty_aware(self) -> bool:
        return bool(self.impl.uncertainty_aware)

    def _call(self, method: str, *args: Any) -> Any:
        try:
            return getattr(self.impl, method)(*args)
        except TwinbenchError:
            raise
        except PLUGIN_FAULTS as exc:
            raise TwinbenchError(f"{self.what}: {method} raised {type(exc).__name__}: {exc}") from None

    def init(self, n_runs: int) -> PluginState:
        return PluginState(0, self._call("init", n_runs))

    def init_random(self, rngs: Sequence[np.random.Generator]) -> PluginState:
        """The plug-in's ``init_random`` (or ``init(len(rngs))`` if it has none), errors in one line."""
        if getattr(self.impl, "init_random", None) is None:
            return self.init(len(rngs))
        return PluginState(0, self._call("init_random", rngs))

    def step(
        self, state: PluginState, reading: np.ndarray, inputs: KnownInputs, interval_s: float
    ) -> tuple[PluginState, TickEstimate]:
        out = self._call("step", state.inner, reading, inputs, interval_s)
        inner, est = out_state_estimate(out, reading.shape, self.what, state.tick)
        return PluginState(state.tick + 1, inner), est

    def resync(self, state: PluginState, reading: np.ndarray, sigma_reading: float, where: np.ndarray) -> PluginState:
        if getattr(self.impl, "resync", None) is None:
            return state
        return PluginState(state.tick, self._call("resync", state.inner, reading, sigma_reading, where))


FINITE_FIELDS = ("x", "sigma")
"""Estimate fields that must be finite at every tick (the controller acts on them)."""
SIGMA_FIELDS = ("sigma", "prior_sigma")
"""Estimate fields that are standard deviations (≥ 0)."""


def _kind(v: np.ndarray) -> str:
    """How a message names what an array holds: its dtype and first value, e.g. ``<U5 ('yes')``."""
    if not v.size:
        return f"{v.dtype} values"
    first = v.flat[0]
    first = first.item() if isinstance(first, np.generic) else first
    return f"{v.dtype} values ({str(first)[:40]!r}, ...)"


def check_tick_estimate(est: object, shape: tuple[int, ...], what: str, tick: int | None = None) -> TickEstimate:
    """The one validation of what a plug-in estimator returns at a tick (every engine and study
    calls plug-ins through :class:`PluginEstimator`, which calls this): the six fields of
    :class:`TickEstimate`, each of shape ``shape``; ``synced`` booleans (bool dtype, not 0/1, text
    or NaN); the others real numbers (no complex, text or objects); ``x`` and ``sigma`` finite;
    ``prior_x``, ``prior_sigma`` and ``innovation_var`` finite or NaN ("no model"); σ's and the
    innovation variance ≥ 0. A violation is a one-line error naming the plug-in, the field and the
    tick. Built-in estimators are not checked (their outputs are tested)."""
    at = f" at tick {tick}" if tick is not None else ""
    missing = [f for f in ESTIMATE_FIELDS if not hasattr(est, f)]
    if missing:
        raise TwinbenchError(f"{what}: step's estimate has no {', '.join(missing)} (expected a TickEstimate){at}")
    values = {}
    for f in ESTIMATE_FIELDS:
        raw = getattr(est, f)
        try:
            v = np.asarray(raw)
        except Exception:  # an object numpy cannot hold as an array
            raise TwinbenchError(f"{what}: step's {f} is not an array ({type(raw).__name__}){at}") from None
        if v.shape != shape:
            raise TwinbenchError(f"{what}: step's {f} has shape {v.shape}, expected {shape}{at}")
        if f == "synced":
            if v.dtype.kind != "b":
                raise TwinbenchError(f"{what}: step's synced must be booleans, got {_kind(v)}{at}")
            values[f] = v
            continue
        if v.dtype.kind not in "biuf":
            raise TwinbenchError(f"{what}: step's {f} must be real numbers, got {_kind(v)}{at}")
        v = v.astype(float, copy=False)
        nan = np.isnan(v)
        if f in FINITE_FIELDS and nan.any():
            raise TwinbenchError(f"{what}: step's {f} is NaN (run {int(np.argmax(nan))}){at}")
        if np.isinf(v).any():
            raise TwinbenchError(f"{what}: step's {f} is infinite (run {int(np.argmax(np.isinf(v)))}){at}")
        if (f in SIGMA_FIELDS or f == "innovation_var") and (v < 0).any():
            raise TwinbenchError(f"{what}: step's {f} is negative ({float(v[v < 0].flat[0])!r}, must be >= 0){at}")
        values[f] = v
    return TickEstimate(**values)


def out_state_estimate(
    out: object, shape: tuple[int, ...], what: str, tick: int | None = None
) -> tuple[Any, TickEstimate]:
    """``step``'s return value checked: (state, estimate) with the estimate validated by
    :func:`check_tick_estimate`."""
    at = f" at tick {tick}" if tick is not None else ""
    if not isinstance(out, tuple) or len(out) != 2:
        raise TwinbenchError(f"{what}: step must return (state, TickEstimate), got {type(out).__name__}{at}")
    state, est = out
    return state, check_tick_estimate(est, shape, what, tick)


def check_estimator(obj: object, what: str) -> object:
    """``obj`` if it has the protocol's attributes and methods, else a one-line error naming ``what``."""
    problems = [m for m in ("init", "step") if not callable(getattr(obj, m, None))]
    if not isinstance(getattr(obj, "name", None), str):
        problems.append("name (str)")
    if not isinstance(getattr(obj, "uncertainty_aware", None), (bool, np.bool_)):
        problems.append("uncertainty_aware (bool)")
    if getattr(obj, "resync", None) is not None and not callable(obj.resync):  # type: ignore[attr-defined]
        problems.append("resync (callable)")
    if getattr(obj, "init_random", None) is not None and not callable(obj.init_random):  # type: ignore[attr-defined]
        problems.append("init_random (callable)")
    if problems:
        raise TwinbenchError(f"{what}: {type(obj).__name__} is not a TickEstimator (missing {', '.join(problems)})")
    return obj


@dataclass(frozen=True)
class ReadingEstimator:
    """The reading itself, ± σ_reading (the UAPT approach as a tick estimator; no model, no sync)."""

    sigma_reading_c: float
    name: str = "reading"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> None:
        return None

    def step(
        self, state: None, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[None, TickEstimate]:
        nan = np.full(reading.shape, np.nan)
        return None, TickEstimate(
            x=reading.copy(),
            sigma=np.full(reading.shape, self.sigma_reading_c),
            synced=np.zeros(reading.shape, dtype=bool),
            prior_x=nan,
            prior_sigma=nan,
            innovation_var=nan,
        )
