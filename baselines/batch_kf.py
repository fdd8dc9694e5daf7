"""BKF: the Kalman filter of :mod:`twinbench.baselines.kf`, vectorised over runs in numpy.

Same model and the same arithmetic as filterpy's ``KalmanFilter`` (predict, then update with the
Joseph form), for every run at once; x has shape (n_runs, 2), P (n_runs, 2, 2), batch axis first::

    x⁻ = F x + B u,            P⁻ = F P Fᵀ + Q(x, u)                          (K1)
    S  = H P⁻ Hᵀ + R = P⁻₀₀ + R,   K = P⁻ Hᵀ / S = P⁻[:, 0] / S               (K2)
    x  = x⁻ + K (y − x⁻₀),     P  = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ          (K3)

Q(x, u) is (M3) of :mod:`twinbench.baselines.model`, evaluated at the posterior mean before (K1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from twinbench.baselines import model as mdl
from twinbench.baselines.model import KFConfig, LinearFilter, LinearModel
from twinbench.core import batchops
from twinbench.estimators.base import KnownInputs, TickEstimate, heater_of
from twinbench.system.scenario import Scenario


class BatchState(NamedTuple):
    """Posterior of every run: x (n, 2), P (n, 2, 2)."""

    x: np.ndarray
    p: np.ndarray


def predict(x: np.ndarray, p: np.ndarray, u: np.ndarray, m: LinearModel) -> tuple[np.ndarray, np.ndarray]:
    """(K1) for a batch: x (n, 2), P (n, 2, 2), u (n, 2) -> prior (x⁻, P⁻)."""
    q = m.q(x, u)
    return batchops.mv(m.f, x) + batchops.mv(m.b, u), batchops.sandwich(m.f, p) + q


def update(x: np.ndarray, p: np.ndarray, z: np.ndarray, r_c2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K2)-(K3) for a batch with scalar readings z (n,): returns posterior x, P and S (n,)."""
    s = p[:, 0, 0] + r_c2
    k = p[:, :, 0] / s[:, None]
    x = x + k * (z - x[:, 0])[:, None]
    ikh = np.broadcast_to(np.eye(2), p.shape).copy()
    ikh[:, :, 0] -= k
    p = batchops.sandwich(ikh, p) + r_c2 * k[:, :, None] * k[:, None, :]
    return x, p, s


@dataclass(frozen=True)
class BatchKF(LinearFilter):
    """The KF for all runs at once (TickEstimator protocol)."""

    name: str = "BKF"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> BatchState:
        return BatchState(np.tile(self.model.x0, (n_runs, 1)), np.tile(self.model.p0, (n_runs, 1, 1)))

    def step(
        self, state: BatchState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[BatchState, TickEstimate]:
        heater = heater_of(inputs)
        x, p = state
        if interval_s > 0:
            m = self.model_for(interval_s)
            x, p = predict(x, p, m.inputs(heater), m)
        prior_x = x[:, 0].copy()
        prior_sigma = np.sqrt(p[:, 0, 0])
        x, p, s = update(x, p, np.asarray(reading, dtype=float), self.model.r_c2)
        est = mdl.every_tick(x[:, 0].copy(), np.sqrt(p[:, 0, 0]), prior_x, prior_sigma, s)
        return BatchState(x, p), est


def make_batch_kf(
    scenario: Scenario, config: KFConfig | None = None, q_scale: float = 1.0, r_scale: float = 1.0
) -> BatchKF:
    """The BKF approach's estimator for ``scenario`` (factory of ``approaches.APPROACHES['BKF']``;
    ``config`` None: :func:`~twinbench.baselines.model.kf_config`; ``q_scale`` / ``r_scale`` multiply
    its Q and R)."""
    config = mdl.scaled(mdl.kf_config(scenario.plant) if config is None else config, q_scale, r_scale)
    return BatchKF(scenario, config, mdl.build(scenario, config))
