"""EWMA: exponential smoothing of the reading, with the σ of its steady-state noise.

The estimator keeps one number per run, the smoothed temperature x, and at every tick::

    x_n = x_{n-1} + α (y_n − x_{n-1}),     x_0 = y_0                                     (E1)

Its σ. With readings y_n = T + e_n, e_n white with variance σ_y² (T constant), x_n − T =
α Σ_k (1 − α)^k e_{n−k}, so in the steady state::

    Var(x) = α² σ_y² Σ_k (1 − α)^{2k} = α² σ_y² / (1 − (1 − α)²) = σ_y² α / (2 − α)         (E2)

and σ_x = σ_y √(α / (2 − α)): with α = 0.3, σ_x = 0.42 σ_y ≈ 0.086 °C. (E2) ignores the lag of
(E1) behind a changing T: ≈ (1 − α)/α · ΔT for a rise of ΔT per tick, 1.6 °C during the paper
incubator's warm-up (~0.7 °C per 3 s tick) against σ_x ≈ 0.09 °C — which is why its ±2σ coverage
falls short and its detectors false-alarm while heating: the point of benchmarking it.

For the detectors, the prediction of y_n is the last smoothed value (a random-walk model): prior
x⁻ = x_{n−1}, σ⁻ = σ_x, and ν = y_n − x_{n−1} has variance S = σ_y² + σ_x² = 2σ_y² / (2 − α).
It uses the reading at every tick (``synced``), ignores the known inputs (no model), and its
``resync`` (replay's re-arm rule) sets x to the reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinbench.estimators import KnownInputs, TickEstimate
from twinbench.system.scenario import Scenario


@dataclass(frozen=True)
class EWMA:
    """Exponential smoothing of the reading (TickEstimator protocol)."""

    alpha: float
    """Smoothing weight of the new reading, 0 < α ≤ 1 (1: the reading itself)."""
    sigma_reading_c: float
    """σ_y of one reading, °C."""
    name: str = "EWMA"
    uncertainty_aware: bool = True

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f"EWMA alpha must be in (0, 1], got {self.alpha!r}")

    @property
    def sigma_c(self) -> float:
        """(E2): the steady-state σ of x."""
        return self.sigma_reading_c * math.sqrt(self.alpha / (2.0 - self.alpha))

    def init(self, n_runs: int) -> np.ndarray:
        return np.full(n_runs, np.nan)  # no reading yet

    def step(
        self, state: np.ndarray, reading: np.ndarray, inputs: KnownInputs, interval_s: float
    ) -> tuple[np.ndarray, TickEstimate]:
        y = np.asarray(reading, dtype=float)
        first = np.isnan(state)
        prior = np.where(first, np.nan, state)
        x = np.where(first, y, state + self.alpha * (y - state))  # (E1)
        sx = np.full(y.shape, self.sigma_c)
        return x, TickEstimate(
            x=x,
            sigma=sx,
            synced=np.ones(y.shape, dtype=bool),
            prior_x=prior,
            prior_sigma=np.where(first, np.nan, sx),
            innovation_var=np.full(y.shape, self.sigma_reading_c**2 + self.sigma_c**2),
        )

    def resync(self, state: np.ndarray, reading: np.ndarray, sigma_reading: float, where: np.ndarray) -> np.ndarray:
        return np.where(where, np.asarray(reading, dtype=float), state)


def make_ewma(scenario: Scenario, alpha: float = 0.3) -> EWMA:
    """exponential smoothing of the reading (α = 0.3), σ from the smoother's steady-state noise variance

    ``alpha`` is set from an experiment file by ``[approach_params.EWMA] alpha = 0.5`` (and swept
    by ``"approach_params.EWMA.alpha" = [...]`` in ``[sweep]``)."""
    return EWMA(alpha=alpha, sigma_reading_c=scenario.sensor.sigma_c)
