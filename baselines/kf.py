"""KF: a linear Kalman filter per run on the twin's ZOH model, with filterpy's ``KalmanFilter``.

One ``filterpy.kalman.KalmanFilter`` per run (dim_x = 2, dim_z = 1, dim_u = 2). Each tick, for
every run: if interval_s > 0, ``predict(u, B, F, Q)`` with u = [heater, T_room] and
Q = Q(x̂, u) of (M3) in :mod:`twinbench.baselines.model` (evaluated at the posterior mean before
the prediction); the prior T, its σ and S = H P⁻ Hᵀ + R are recorded; then ``update(z=reading)``
(filterpy's Joseph-form update). The reading is used at every tick, so synced is True throughout.

:class:`StackedKF` (the ``KF`` approach) does the same filterpy operations for every run at once:
each ``numpy.dot`` of filterpy's ``predict`` / ``update`` becomes one ``numpy.matmul`` over a
stack of the same (2, 2), (2, 1), (1, 2) operands, in the same order, with the same ``inv`` of
the 1 × 1 S. ``matmul`` runs the BLAS kernel of ``dot`` on each slice, so every run's numbers are
those of its own filterpy ``KalmanFilter`` to the last bit (``tests/baselines/test_kf.py`` checks
this step by step and in closed loop); :class:`FilterpyKF` stays as the reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from filterpy.kalman import KalmanFilter

from twinbench.baselines import model as mdl
from twinbench.baselines.model import KFConfig, LinearFilter, LinearModel
from twinbench.estimators.base import KnownInputs, TickEstimate, heater_of
from twinbench.system.scenario import Scenario


def new_filter(m: LinearModel) -> KalmanFilter:
    """A filterpy KF at the model's initial state (x0, P0), H = [1, 0], R = σ_reading²."""
    kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=2)
    kf.x = m.x0.reshape(2, 1).copy()
    kf.P = m.p0.copy()
    kf.F = m.f.copy()
    kf.B = m.b.copy()
    kf.Q = m.q_model.copy()
    kf.H = mdl.H.copy()
    kf.R = np.array([[m.r_c2]])
    return kf


@dataclass(frozen=True)
class FilterpyKF(LinearFilter):
    """The KF approach (TickEstimator protocol); its state is the list of per-run filters."""

    name: str = "KF"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> list[KalmanFilter]:
        return [new_filter(self.model) for _ in range(n_runs)]

    def step(
        self, state: list[KalmanFilter], reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[list[KalmanFilter], TickEstimate]:
        heater = heater_of(inputs)
        if interval_s > 0:
            m = self.model_for(interval_s)
            u = m.inputs(heater)
            q = m.q(np.stack([kf.x[:, 0] for kf in state]), u)
            for r, kf in enumerate(state):
                kf.predict(u=u[r].reshape(2, 1), B=m.b, F=m.f, Q=q[r])
        prior_x = np.array([kf.x[0, 0] for kf in state])
        prior_sigma = np.sqrt([kf.P[0, 0] for kf in state])
        s = np.array([kf.P[0, 0] + self.model.r_c2 for kf in state])
        for r, kf in enumerate(state):
            kf.update(z=float(reading[r]))
        est = mdl.every_tick(
            np.array([kf.x[0, 0] for kf in state]), np.sqrt([kf.P[0, 0] for kf in state]), prior_x, prior_sigma, s
        )
        return state, est


def make_kf(scenario: Scenario, config: KFConfig | None = None) -> FilterpyKF:
    """The reference KF: one filterpy ``KalmanFilter`` per run (``config`` None: :func:`~twinbench.baselines.model.kf_config`)."""
    config = mdl.kf_config(scenario.plant) if config is None else config
    return FilterpyKF(scenario, config, mdl.build(scenario, config))


class StackedState(NamedTuple):
    """Every run's filterpy state: x (n, 2, 1), P (n, 2, 2), as filterpy keeps them."""

    x: np.ndarray
    p: np.ndarray


@dataclass(frozen=True)
class StackedKF(LinearFilter):
    """The KF approach: filterpy's ``predict`` / ``update`` for all runs at once (see the module
    docstring); bit-identical to :class:`FilterpyKF` run by run."""

    name: str = "KF"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> StackedState:
        m = self.model
        return StackedState(np.tile(m.x0.reshape(2, 1), (n_runs, 1, 1)), np.tile(m.p0, (n_runs, 1, 1)))

    def step(
        self, state: StackedState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[StackedState, TickEstimate]:
        heater = heater_of(inputs)
        x, p = state
        n = x.shape[0]
        if interval_s > 0:  # filterpy predict(u, B, F, Q): x = F x + B u; P = 1.0 * (F P) Fᵀ + Q
            m = self.model_for(interval_s)
            u = m.inputs(heater)
            q = m.q(x[:, :, 0], u)
            x = np.matmul(m.f, x) + np.matmul(m.b, u[:, :, None])
            p = 1.0 * np.matmul(np.matmul(m.f, p), m.f.T) + q
        prior_x = x[:, 0, 0].copy()
        prior_sigma = np.sqrt(p[:, 0, 0])
        s_rec = p[:, 0, 0] + self.model.r_c2
        # filterpy update(z): y = z − H x; PHT = P Hᵀ; S = H PHT + R; K = PHT S⁻¹; x = x + K y;
        # P = (I − K H) P (I − K H)ᵀ + (K R) Kᵀ
        h = mdl.H
        r = np.array([[self.model.r_c2]])
        z = np.asarray(reading, dtype=float).reshape(n, 1, 1)
        y = z - np.matmul(h, x)
        pht = np.matmul(p, h.T)
        s = np.matmul(h, pht) + r
        k = np.matmul(pht, np.linalg.inv(s))
        x = x + np.matmul(k, y)
        i_kh = np.eye(2) - np.matmul(k, h)
        p = np.matmul(np.matmul(i_kh, p), np.swapaxes(i_kh, -1, -2)) + np.matmul(
            np.matmul(k, r), np.swapaxes(k, -1, -2)
        )
        est = mdl.every_tick(x[:, 0, 0].copy(), np.sqrt(p[:, 0, 0]), prior_x, prior_sigma, s_rec)
        return StackedState(x, p), est


def make_stacked_kf(
    scenario: Scenario, config: KFConfig | None = None, q_scale: float = 1.0, r_scale: float = 1.0
) -> StackedKF:
    """The KF approach's estimator for ``scenario`` (factory of ``approaches.APPROACHES['KF']``);
    ``q_scale`` / ``r_scale`` multiply its Q and R (:class:`~twinbench.baselines.model.KFConfig`;
    ``[approach_params.KF]``, ``twinbench tune``)."""
    config = mdl.scaled(mdl.kf_config(scenario.plant) if config is None else config, q_scale, r_scale)
    return StackedKF(scenario, config, mdl.build(scenario, config))
