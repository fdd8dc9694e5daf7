"""The interface a per-tick estimator implements (Kalman baselines and anything new).

An estimator runs once per control tick, for every run at once (run axis first). At tick n the
harness hands it the averaged box reading y_n (σ_reading known from the scenario) and the heater
command that was held over the interval that just ended; it returns the temperature the controller
perceives, with its σ, and what it did::

    state = estimator.init(n_runs)
    state, est = estimator.step(state, reading, heater, interval_s)

``interval_s`` is the time since the previous tick (0 at the first tick: no prediction).
``est.synced`` is True where the estimator took information from the physical side at this tick
(a Kalman update, say) — the "syncs" of every table. ``est.prior_x`` / ``est.prior_sigma`` are the
model's prediction of T before the reading was used and ``est.innovation_var`` the variance it
assigns to y - prior_x (for NIS and the detectors). An estimator is a frozen record of parameters;
its state is whatever ``init`` returns and is threaded through ``step`` by the harness.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np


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
    uncertainty_aware: bool

    def init(self, n_runs: int) -> Any: ...

    def step(self, state: Any, reading: np.ndarray, heater: np.ndarray, interval_s: float) -> tuple[Any, TickEstimate]: ...


@dataclass(frozen=True)
class ReadingEstimator:
    """The reading itself, ± σ_reading (the UAPT approach as a tick estimator; no model, no sync)."""

    sigma_reading_c: float
    name: str = "reading"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> None:
        return None

    def step(self, state: None, reading: np.ndarray, heater: np.ndarray, interval_s: float) -> tuple[None, TickEstimate]:
        nan = np.full(reading.shape, np.nan)
        return None, TickEstimate(
            x=reading.copy(),
            sigma=np.full(reading.shape, self.sigma_reading_c),
            synced=np.zeros(reading.shape, dtype=bool),
            prior_x=nan,
            prior_sigma=nan,
            innovation_var=nan,
        )
