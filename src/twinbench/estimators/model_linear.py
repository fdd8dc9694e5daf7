"""'linear' semantics on any plant model: the one-tick map, its Jacobians, and the linear twins.

The estimators' model of a :class:`~twinbench.system.model.PlantModel` over an interval Δ with the
command c held is forward Euler at h = Δ / n_sub (n_sub = ``substeps`` per control period; the
true plant runs at the much finer solver step, a model-form error the Kalman baselines' Q_model
covers)::

    x' = Φ(x, θ, c; Δ)                                                                    (G1)

Its Jacobians F = ∂Φ/∂x and G = ∂Φ/∂θ (θ restricted to the parameters with σ > 0) are analytic
where the plant's right-hand side is defined once (:mod:`twinbench.system.expr`): the chain rule
F = Π (I + h ∂f/∂x), G ← (I + h ∂f/∂x) G + h ∂f/∂θ over the Euler substeps, each factor at the
step's own state (:func:`twinbench.system.model_kernels.euler_jacobian_rows`). For a hand-written
plant they are central finite differences, step ε_i = 10⁻⁶ max(|z_i|, 10⁻⁶) in each coordinate
z_i, evaluated for all runs in one compiled call (:func:`twinbench.system.model_kernels.euler_rows`);
the two agree to ~1e-10 (F) and ~2e-8 (G) relative on the shipped tanks. The linear twin carries
z = [x, θ] ~ N(m, P) (parameters constant), the first-order propagation of the incubator's
:mod:`twinbench.estimators.linear_twin` for a nonlinear model::

    m_x' = Φ(m_x, m_θ, c),   P' = J P Jᵀ,   J = [[F, G], [0, I]]                           (G2)

``UADT-L`` feeds m_{x_m} ± √P_mm to the uncertainty-aware controller; ``MDTS-L`` applies the paper's
mitigation with these covariances (rule (R1)-(R2) of :class:`twinbench.estimators.linear_twin.MDTSLinear`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from twinbench.core.arith import fuse_weighted_arrays, mdtsl_reset_rows
from twinbench.estimators.base import PlantInputs, TickEstimate
from twinbench.system.model import PlantModel
from twinbench.system.model_kernels import euler_jacobian_rows, euler_rows

SUBSTEPS = 10
"""Euler steps of the estimators' model per control period (a choice: the tanks' time constants
are ≥ 30 control periods)."""


def n_sub(model: PlantModel, interval_s: float, substeps: int = SUBSTEPS) -> int:
    """Euler steps for an interval (≥ 1), ``substeps`` per control period."""
    return max(1, int(round(substeps * interval_s / model.control_period_s)))


def tick_map(
    model: PlantModel, x: np.ndarray, c: np.ndarray, theta: np.ndarray, interval_s: float, substeps: int = SUBSTEPS
) -> np.ndarray:
    """Φ of (G1) for every row: x (m, n_x), c (m,), theta (m, n_θ) -> (m, n_x)."""
    k = n_sub(model, interval_s, substeps)
    return euler_rows(
        model.derivative,
        np.ascontiguousarray(x, dtype=float),
        np.ascontiguousarray(c, dtype=float),
        np.ascontiguousarray(theta, dtype=float),
        k,
        interval_s / k,
    )


def active_params(model: PlantModel) -> np.ndarray:
    """Indices of the parameters the twin is uncertain about (σ > 0)."""
    return np.nonzero(model.twin_sigmas() > 0.0)[0]


def jacobians(
    model: PlantModel,
    x: np.ndarray,
    c: np.ndarray,
    theta: np.ndarray,
    interval_s: float,
    active: np.ndarray,
    substeps: int = SUBSTEPS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Φ, F, G) at every run: (n, n_x), (n, n_x, n_x), (n, n_x, len(active)): the chain rule on the
    plant's analytic Jacobians where its right-hand side is defined once (``model.rhs``,
    :func:`twinbench.system.model_kernels.euler_jacobian_rows`), else central differences."""
    fj = getattr(model.rhs, "jacobian", None)
    if fj is not None:
        k = n_sub(model, interval_s, substeps)
        return euler_jacobian_rows(
            fj,
            np.ascontiguousarray(x, dtype=float),
            np.ascontiguousarray(c, dtype=float),
            np.ascontiguousarray(theta, dtype=float),
            np.ascontiguousarray(active, dtype=np.int64),
            k,
            interval_s / k,
        )
    n, nx = x.shape
    na = len(active)
    nz = nx + na
    z = np.concatenate([x, theta[:, active]], axis=1)
    eps = 1e-6 * np.maximum(np.abs(z), 1e-6)
    rows_x = np.repeat(x[:, None, :], 2 * nz + 1, axis=1)
    rows_t = np.repeat(theta[:, None, :], 2 * nz + 1, axis=1)
    for i in range(nz):
        for s, sign in ((1 + 2 * i, 1.0), (2 + 2 * i, -1.0)):
            if i < nx:
                rows_x[:, s, i] += sign * eps[:, i]
            else:
                rows_t[:, s, active[i - nx]] += sign * eps[:, i]
    out = tick_map(
        model,
        rows_x.reshape(-1, nx),
        np.repeat(c, 2 * nz + 1),
        rows_t.reshape(n * (2 * nz + 1), -1),
        interval_s,
        substeps,
    ).reshape(n, 2 * nz + 1, nx)
    d = (out[:, 1::2, :] - out[:, 2::2, :]) / (2.0 * eps[:, :, None])  # (n, nz, nx)
    jac = np.transpose(d, (0, 2, 1))
    return out[:, 0, :], jac[:, :, :nx], jac[:, :, nx:]


class TwinState(NamedTuple):
    """m (n, n_x + n_a), P (n, n_x + n_a, n_x + n_a); the command of the last interval is an input."""

    mean: np.ndarray
    cov: np.ndarray


@dataclass(frozen=True)
class ModelLinearTwin:
    """UADT-L (``mitigate=False``) or MDTS-L on a plant model (see the module docstring)."""

    model: PlantModel
    mitigate: bool
    reliability_limit: float
    substeps: int = SUBSTEPS
    name: str = "UADT-L"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> TwinState:
        m = self.model
        act = active_params(m)
        mean = np.concatenate([np.asarray(m.twin_x0, dtype=float), m.twin_params()[act]])
        var = np.concatenate([np.asarray(m.twin_x0_sigma, dtype=float) ** 2, m.twin_sigmas()[act] ** 2])
        return TwinState(np.tile(mean, (n_runs, 1)), np.tile(np.diag(var), (n_runs, 1, 1)))

    def _predict(self, state: TwinState, c: np.ndarray, interval_s: float) -> TwinState:
        if interval_s <= 0.0:
            return TwinState(state.mean.copy(), state.cov.copy())
        m = self.model
        nx = m.n_x
        act = active_params(m)
        theta = np.tile(m.twin_params(), (state.mean.shape[0], 1))
        theta[:, act] = state.mean[:, nx:]
        phi, f, g = jacobians(m, state.mean[:, :nx], c, theta, interval_s, act, self.substeps)
        n, nz = state.mean.shape
        jac = np.tile(np.eye(nz), (n, 1, 1))
        jac[:, :nx, :nx] = f
        jac[:, :nx, nx:] = g
        mean = state.mean.copy()
        mean[:, :nx] = phi
        return TwinState(mean, jac @ state.cov @ np.transpose(jac, (0, 2, 1)))

    def step(
        self, state: TwinState, reading: np.ndarray, inputs: PlantInputs, interval_s: float
    ) -> tuple[TwinState, TickEstimate]:
        pred = self._predict(state, np.asarray(inputs.command, dtype=float), interval_s)
        idx = list(self.model.output_states)
        mean, cov = pred
        n, nm = mean.shape[0], len(idx)
        prior_x = mean[:, idx].copy()
        var_d = cov[:, idx, idx].copy()
        var_p = self.model.sigma_reading**2
        shape = (lambda a: a[:, 0].copy()) if nm == 1 else (lambda a: a)
        if not self.mitigate:
            est = TickEstimate(
                x=shape(prior_x),
                sigma=shape(np.sqrt(var_d)),
                synced=np.zeros(n, dtype=bool),
                prior_x=shape(prior_x),
                prior_sigma=shape(np.sqrt(var_d)),
                innovation_var=shape(var_d + var_p),
            )
            return pred, est
        y = np.reshape(reading, (n, nm))
        fused, fused_var, w = fuse_weighted_arrays(prior_x, var_d, y, var_p)  # (R1), per output
        reset = np.sqrt(var_d) > self.reliability_limit
        for j, i in enumerate(idx):  # (R2), output by output, every fusion from the prior
            r = np.nonzero(reset[:, j])[0]
            mdtsl_reset_rows(mean, cov, r, i, fused[r, j], w[r, j], var_p)
        est = TickEstimate(
            x=shape(fused),
            sigma=shape(np.sqrt(fused_var)),
            synced=reset.any(axis=1),
            prior_x=shape(prior_x),
            prior_sigma=shape(np.sqrt(var_d)),
            innovation_var=shape(var_d + var_p),
        )
        return TwinState(mean, cov), est


def make_uadt_l(model: PlantModel) -> ModelLinearTwin:
    """UADT-L on a plant model: the linear twin alone (no syncs)."""
    return ModelLinearTwin(model, False, model.reliability_limit, name="UADT-L")


def make_mdts_l(model: PlantModel) -> ModelLinearTwin:
    """MDTS-L on a plant model: the paper's mitigation with the linear twin's covariances."""
    return ModelLinearTwin(model, True, model.reliability_limit, name="MDTS-L")
