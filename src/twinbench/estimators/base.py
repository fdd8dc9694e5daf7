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


@dataclass(frozen=True)
class PluginEstimator:
    """A third-party estimator behind the protocol's checks: wrong return values give one line.

    ``name`` is the registered name (results are labelled with it), ``impl`` the plug-in's object.
    """

    name: str
    impl: Any
    what: str
    """How error messages name the plug-in (its registered name and origin)."""

    @property
    def uncertainty_aware(self) -> bool:
        return bool(self.impl.uncertainty_aware)

    def init(self, n_runs: int) -> Any:
        try:
            return self.impl.init(n_runs)
        except TwinbenchError:
            raise
        except Exception as exc:
            raise TwinbenchError(f"{self.what}: init raised {type(exc).__name__}: {exc}") from None

    def init_random(self, rngs: Sequence[np.random.Generator]) -> Any:
        """The plug-in's ``init_random`` (or ``init(len(rngs))`` if it has none), errors in one line."""
        hook = getattr(self.impl, "init_random", None)
        if hook is None:
            return self.init(len(rngs))
        try:
            return hook(rngs)
        except TwinbenchError:
            raise
        except Exception as exc:
            raise TwinbenchError(f"{self.what}: init_random raised {type(exc).__name__}: {exc}") from None

    def step(self, state: Any, reading: np.ndarray, inputs: KnownInputs, interval_s: float) -> tuple[Any, TickEstimate]:
        try:
            out = self.impl.step(state, reading, inputs, interval_s)
        except TwinbenchError:
            raise
        except Exception as exc:
            raise TwinbenchError(f"{self.what}: step raised {type(exc).__name__}: {exc}") from None
        return out_state_estimate(out, reading.shape, self.what)

    def resync(self, state: Any, reading: np.ndarray, sigma_reading: float, where: np.ndarray) -> Any:
        hook = getattr(self.impl, "resync", None)
        if hook is None:
            return state
        try:
            return hook(state, reading, sigma_reading, where)
        except Exception as exc:
            raise TwinbenchError(f"{self.what}: resync raised {type(exc).__name__}: {exc}") from None


def out_state_estimate(out: object, shape: tuple[int, ...], what: str) -> tuple[Any, TickEstimate]:
    """``step``'s return value checked: (state, estimate with the six fields of shape ``shape``)."""
    if not isinstance(out, tuple) or len(out) != 2:
        raise TwinbenchError(f"{what}: step must return (state, TickEstimate), got {type(out).__name__}")
    state, est = out
    missing = [f for f in ESTIMATE_FIELDS if not hasattr(est, f)]
    if missing:
        raise TwinbenchError(f"{what}: step's estimate has no {', '.join(missing)} (expected a TickEstimate)")
    values = {}
    for f in ESTIMATE_FIELDS:
        v = np.asarray(getattr(est, f), dtype=bool if f == "synced" else float)
        if v.shape != shape:
            raise TwinbenchError(f"{what}: step's {f} has shape {v.shape}, expected {shape}")
        values[f] = v
    return state, TickEstimate(**values)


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
