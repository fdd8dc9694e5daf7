"""Kalman baselines on any plant model: the extended KF and the unscented KF, batched over runs.

Both use the estimators' model (G1) of :mod:`twinbench.estimators.model_linear` at the twin's
parameter estimate θ̂, measurement y = x_m + v, R = σ_reading², and the process noise of the
incubator's KF (:mod:`twinbench.baselines.model`, (M2)-(M3)) for a nonlinear model::

    Q = G Σ_θ Gᵀ + diag(q_model),   G = ∂Φ/∂θ at the prior mean                              (E1)

(parameter error first-order and white per tick — the same stated approximation as the KF's).
P0 = diag(σ0²) from the model's initial-state σ's.

``EKF`` — filterpy's ``ExtendedKalmanFilter`` equations: x⁻ = Φ(x), P⁻ = F P Fᵀ + Q (F = ∂Φ/∂x);
K = P⁻Hᵀ S⁻¹, S = H P⁻ Hᵀ + R; x = x⁻ + K (y − x⁻_m); P = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ (Joseph).
:class:`FilterpyEKF` runs filterpy's object per run (``predict_x`` overridden by Φ) as the reference
the batched :class:`BatchEKF` is tested against (1e-9).

``UKF`` — filterpy's ``UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints`` (α = 0.5, β = 2,
κ = 0, as the incubator's UKF): sigma points x ± rows of chol_upper((n + λ) P); prior by the
unscented transform of Φ plus Q; the sigma points are redrawn from (x⁻, P⁻) before the update
(filterpy 2.0.0 does); x = x⁻ + K (y − ŷ), P = P⁻ − K S Kᵀ. Q at the prior mean (E1).
:class:`FilterpyUKF` is the per-run reference of :class:`BatchUKF`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from twinbench.core.errors import TwinbenchError
from twinbench.estimators.base import PlantInputs, TickEstimate
from twinbench.estimators.model_linear import SUBSTEPS, active_params, jacobians, tick_map
from twinbench.system.model import PlantModel


class FilterState(NamedTuple):
    x: np.ndarray
    """(n, n_x)"""
    p: np.ndarray
    """(n, n_x, n_x)"""


def _q(model: PlantModel, g: np.ndarray) -> np.ndarray:
    """(E1) for every run: G (n, n_x, n_a) -> Q (n, n_x, n_x)."""
    act = active_params(model)
    var = model.twin_sigmas()[act] ** 2
    q = np.einsum("nia,a,nja->nij", g, var, g)
    if model.q_model:
        q = q + np.diag(np.asarray(model.q_model, dtype=float))
    return q


def _theta(model: PlantModel, n: int) -> np.ndarray:
    return np.ascontiguousarray(np.tile(model.twin_params(), (n, 1)))


def _initial(model: PlantModel, n: int) -> FilterState:
    x0 = np.asarray(model.twin_x0, dtype=float)
    p0 = np.diag(np.asarray(model.twin_x0_sigma, dtype=float) ** 2)
    return FilterState(np.tile(x0, (n, 1)), np.tile(p0, (n, 1, 1)))


@dataclass(frozen=True)
class BatchEKF:
    """The extended Kalman filter on a plant model, all runs at once (see the module docstring)."""

    model: PlantModel
    substeps: int = SUBSTEPS
    name: str = "EKF"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> FilterState:
        return _initial(self.model, n_runs)

    def predict(self, state: FilterState, c: np.ndarray, interval_s: float) -> FilterState:
        m = self.model
        if interval_s <= 0.0:
            return state
        phi, f, g = jacobians(m, state.x, c, _theta(m, state.x.shape[0]), interval_s, active_params(m), self.substeps)
        p = f @ state.p @ np.transpose(f, (0, 2, 1)) + _q(m, g)
        return FilterState(phi, p)

    def update(self, prior: FilterState, reading: np.ndarray) -> tuple[FilterState, TickEstimate]:
        """The Joseph-form update of every run with its readings (the prior is not modified):
        ``reading`` (n,) for one output, (n, m) for m (every output y_j = x[o_j], R = σ_y² I)."""
        m = self.model
        idx = list(m.output_states)
        x, p = prior
        n, nm = x.shape[0], len(idx)
        r = m.sigma_reading**2
        s = p[:, idx][:, :, idx] + r * np.eye(nm)
        k = gain(p[:, :, idx], s)
        x_post = x + np.einsum("nim,nm->ni", k, np.reshape(reading, (n, nm)) - x[:, idx])
        ikh = np.tile(np.eye(m.n_x), (n, 1, 1))
        ikh[:, :, idx] -= k
        p_post = ikh @ p @ np.transpose(ikh, (0, 2, 1)) + (r * k) @ np.transpose(k, (0, 2, 1))
        est = outputs_estimate(
            x_post[:, idx], _diag(p_post, idx), np.ones(n, dtype=bool), x[:, idx], _diag(p, idx), _diag(s, range(nm))
        )
        return FilterState(x_post, p_post), est

    def step(
        self, state: FilterState, reading: np.ndarray, inputs: PlantInputs, interval_s: float
    ) -> tuple[FilterState, TickEstimate]:
        return self.update(self.predict(state, np.asarray(inputs.command, dtype=float), interval_s), reading)


def gain(pht: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The Kalman gain K = P Hᵀ S⁻¹ of every run: P Hᵀ (n, n_x, m), S (n, m, m) symmetric."""
    if s.shape[1] == 1:
        return pht / s[:, :, 0][:, None, :]
    return np.transpose(np.linalg.solve(s, np.transpose(pht, (0, 2, 1))), (0, 2, 1))


def _diag(a: np.ndarray, idx: object) -> np.ndarray:
    """a[:, i, i] for i in ``idx``: (n, len(idx))."""
    ii = list(idx)  # type: ignore[call-overload]
    return a[:, ii, ii]


def outputs_estimate(
    x: np.ndarray, var: np.ndarray, synced: np.ndarray, prior_x: np.ndarray, prior_var: np.ndarray, innov: np.ndarray
) -> TickEstimate:
    """The estimate of every run's outputs from (n, m) arrays (variances; σ = √): (n,) each for one
    output (the protocol's single-output shape), else (n, m)."""
    one = x.shape[1] == 1
    shape = (lambda a: a[:, 0].copy()) if one else (lambda a: a.copy())
    return TickEstimate(
        x=shape(x),
        sigma=shape(np.sqrt(var)),
        synced=synced,
        prior_x=shape(prior_x),
        prior_sigma=shape(np.sqrt(prior_var)),
        innovation_var=shape(innov),
    )


def _unscented_measurement(
    sig: np.ndarray, x: np.ndarray, idx: list[int], wm: np.ndarray, wc: np.ndarray, r: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The unscented transform of y = x[idx] + v: predicted ẑ (n, m), S (n, m, m), P_xz (n, n_x, m).
    One output is summed in the order of the compiled tick loop (:mod:`twinbench.engines.tick_loop`),
    so the two agree to rounding."""
    if len(idx) == 1:
        h = sig[:, :, idx[0]]
        zp = h @ wm
        dz = h - zp[:, None]
        s = dz**2 @ wc + r
        pxz = np.einsum("k,nkj,nk->nj", wc, sig - x[:, None, :], dz)
        return zp[:, None], s[:, None, None], pxz[:, :, None]
    h = sig[:, :, idx]  # (n, points, m)
    zp = np.einsum("k,nkm->nm", wm, h)
    dz = h - zp[:, None, :]
    s = np.einsum("k,nki,nkj->nij", wc, dz, dz) + r * np.eye(len(idx))
    return zp, s, np.einsum("k,nkj,nkm->njm", wc, sig - x[:, None, :], dz)


def _merwe(n: int, alpha: float = 0.5, beta: float = 2.0, kappa: float = 0.0) -> tuple[float, np.ndarray, np.ndarray]:
    """(λ, Wm, Wc) of Merwe's scaled sigma points (filterpy's ``MerweScaledSigmaPoints``)."""
    lam = alpha**2 * (n + kappa) - n
    wm = np.full(2 * n + 1, 0.5 / (n + lam))
    wc = wm.copy()
    wm[0] = lam / (n + lam)
    wc[0] = lam / (n + lam) + (1.0 - alpha**2 + beta)
    return lam, wm, wc


def _sigmas(x: np.ndarray, p: np.ndarray, lam: float) -> np.ndarray:
    """(n, 2 n_x + 1, n_x): x, x + U_k, x − U_k with U = upper Cholesky of (n_x + λ) P."""
    nx = x.shape[1]
    u = np.transpose(np.linalg.cholesky((nx + lam) * p), (0, 2, 1))
    return np.concatenate([x[:, None, :], x[:, None, :] + u, x[:, None, :] - u], axis=1)


@dataclass(frozen=True)
class BatchUKF:
    """The unscented Kalman filter on a plant model, all runs at once (see the module docstring)."""

    model: PlantModel
    substeps: int = SUBSTEPS
    alpha: float = 0.5
    beta: float = 2.0
    kappa: float = 0.0
    name: str = "UKF"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> FilterState:
        return _initial(self.model, n_runs)

    def step(
        self, state: FilterState, reading: np.ndarray, inputs: PlantInputs, interval_s: float
    ) -> tuple[FilterState, TickEstimate]:
        m = self.model
        nx = m.n_x
        n = state.x.shape[0]
        lam, wm, wc = _merwe(nx, self.alpha, self.beta, self.kappa)
        c = np.asarray(inputs.command, dtype=float)
        if interval_s > 0.0:
            sig = _sigmas(state.x, state.p, lam)
            npts = sig.shape[1]
            sf = tick_map(
                m,
                sig.reshape(-1, nx),
                np.repeat(c, npts),
                np.repeat(_theta(m, n), npts, axis=0),
                interval_s,
                self.substeps,
            ).reshape(n, npts, nx)
            x = np.einsum("k,nkj->nj", wm, sf)
            y = sf - x[:, None, :]
            _, _, g = jacobians(m, x, c, _theta(m, n), interval_s, active_params(m), self.substeps)
            p = np.einsum("k,nki,nkj->nij", wc, y, y) + _q(m, g)
        else:
            x, p = state.x.copy(), state.p.copy()
        sig = _sigmas(x, p, lam)  # filterpy redraws from the prior before the update
        idx = list(m.output_states)
        zp, s, pxz = _unscented_measurement(sig, x, idx, wm, wc, m.sigma_reading**2)
        k = gain(pxz, s)
        x_post = x + np.einsum("njm,nm->nj", k, np.reshape(reading, zp.shape) - zp)
        p_post = p - k @ s @ np.transpose(k, (0, 2, 1))
        est = outputs_estimate(
            x_post[:, idx], _diag(p_post, idx), np.ones(n, dtype=bool), zp, _diag(p, idx), _diag(s, range(len(idx)))
        )
        return FilterState(x_post, p_post), est


# --- the filterpy references (one object per run) ----------------------------------------------


class _EKF(ExtendedKalmanFilter):  # type: ignore[misc]
    """filterpy's EKF with the model's Φ as its state prediction."""

    phi: object = None

    def predict_x(self, u: object = 0) -> None:
        self.x = self.phi(self.x[:, 0])[:, None]  # type: ignore[operator]


def _one_run_phi(model: PlantModel, x: np.ndarray, c: float, th: np.ndarray, dt: float, substeps: int) -> np.ndarray:
    """Φ(x) of one run (x (n_x,), command c, parameters ``th`` (1, n_θ)) over ``dt``."""
    return tick_map(model, x[None, :], np.array([c]), th, dt, substeps)[0]


def _one_run_fq(
    model: PlantModel, x: np.ndarray, c: float, th: np.ndarray, dt: float, substeps: int
) -> tuple[np.ndarray, np.ndarray]:
    """F = ∂Φ/∂x and Q (E1) of one run at x (n_x,) over ``dt``: the batched code's Jacobians."""
    _, jf, jg = jacobians(model, x[None, :], np.array([c]), th, dt, active_params(model), substeps)
    return jf[0], _q(model, jg)[0]


def _filterpy_filters(model: PlantModel, n_runs: int, new: Callable[[], Any], column: bool) -> list[Any]:
    """``n_runs`` filterpy filters from ``new()``, each at the model's initial state (x a column
    vector when ``column``), P0 and R = σ_reading²."""
    s0 = _initial(model, 1)
    out = []
    for _ in range(n_runs):
        f = new()
        f.x = s0.x[0][:, None].copy() if column else s0.x[0].copy()
        f.P = s0.p[0].copy()
        f.R = np.array([[model.sigma_reading**2]])
        out.append(f)
    return out


def _per_run(
    filters: list,
    reading: np.ndarray,
    inputs: PlantInputs,
    model: PlantModel,
    predict: Callable[[object, float], None],
    update: Callable[[object, float], None],
) -> TickEstimate:
    """One tick of a list of filterpy filters (one per run): ``predict(f, c)``, then ``update(f, y)``;
    the estimate read from each filter's x (1-D or column), P and S."""
    i = model.measured
    est = {k: np.empty(len(filters)) for k in ("x", "s", "px", "ps", "iv")}
    for r, f in enumerate(filters):
        predict(f, float(np.asarray(inputs.command)[r]))
        est["px"][r], est["ps"][r] = np.ravel(f.x)[i], np.sqrt(f.P[i, i])
        update(f, float(reading[r]))
        est["x"][r], est["s"][r], est["iv"][r] = np.ravel(f.x)[i], np.sqrt(f.P[i, i]), f.S[0, 0]
    return TickEstimate(
        x=est["x"],
        sigma=est["s"],
        synced=np.ones(len(filters), dtype=bool),
        prior_x=est["px"],
        prior_sigma=est["ps"],
        innovation_var=est["iv"],
    )


@dataclass(frozen=True)
class FilterpyEKF:
    """filterpy's ``ExtendedKalmanFilter`` per run, F and Q from the batched code's Jacobians (reference)."""

    model: PlantModel
    substeps: int = SUBSTEPS
    name: str = "EKF-filterpy"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> list[_EKF]:
        return _filterpy_filters(self.model, n_runs, lambda: _EKF(dim_x=self.model.n_x, dim_z=1), column=True)

    def step(
        self, state: list[_EKF], reading: np.ndarray, inputs: PlantInputs, interval_s: float
    ) -> tuple[list[_EKF], TickEstimate]:
        m = self.model
        hm = np.zeros((1, m.n_x))
        hm[0, m.measured] = 1.0
        th = _theta(m, 1)

        def predict(f: _EKF, c: float) -> None:
            if interval_s > 0.0:
                f.F, f.Q = _one_run_fq(m, f.x[:, 0], c, th, interval_s, self.substeps)
                f.phi = lambda x: _one_run_phi(m, x, c, th, interval_s, self.substeps)
                f.predict()

        def update(f: _EKF, y: float) -> None:
            f.update(np.array([y]), HJacobian=lambda _x: hm, Hx=lambda x: x[[m.measured]])

        return state, _per_run(state, reading, inputs, m, predict, update)


@dataclass(frozen=True)
class FilterpyUKF:
    """filterpy's ``UnscentedKalmanFilter`` per run, Q from the batched code's Jacobians (reference)."""

    model: PlantModel
    substeps: int = SUBSTEPS
    name: str = "UKF-filterpy"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> list[UnscentedKalmanFilter]:
        m = self.model

        def new() -> UnscentedKalmanFilter:
            pts = MerweScaledSigmaPoints(m.n_x, alpha=0.5, beta=2.0, kappa=0.0)
            return UnscentedKalmanFilter(
                dim_x=m.n_x,
                dim_z=1,
                dt=m.control_period_s,
                fx=lambda x, dt: x,
                hx=lambda x: x[[m.measured]],
                points=pts,
            )

        return _filterpy_filters(m, n_runs, new, column=False)

    def step(
        self, state: list[UnscentedKalmanFilter], reading: np.ndarray, inputs: PlantInputs, interval_s: float
    ) -> tuple[list[UnscentedKalmanFilter], TickEstimate]:
        m = self.model
        th = _theta(m, 1)

        def predict(f: UnscentedKalmanFilter, c: float) -> None:
            if interval_s <= 0.0:  # no prediction at the first tick: filterpy's update reads sigmas_f
                f.sigmas_f = f.points_fn.sigma_points(f.x, f.P)
                return

            def fx(x: np.ndarray, dt: float) -> np.ndarray:
                return _one_run_phi(m, x, c, th, dt, self.substeps)

            # Q at the prior mean, as the batched filter: the mean of the propagated points first
            prior = np.array([fx(p, interval_s) for p in f.points_fn.sigma_points(f.x, f.P)]).T @ f.Wm
            f.Q = _one_run_fq(m, prior, c, th, interval_s, self.substeps)[1]
            f.predict(dt=interval_s, fx=fx)

        def update(f: UnscentedKalmanFilter, y: float) -> None:
            f.update(np.array([y]))

        return state, _per_run(state, reading, inputs, m, predict, update)


def make_ekf(model: PlantModel) -> BatchEKF:
    """EKF on a plant model (batched; filterpy's equations)."""
    return BatchEKF(model)


def make_ukf(model: PlantModel) -> BatchUKF:
    """UKF on a plant model (batched; filterpy's equations)."""
    return BatchUKF(model)


# --- the event-triggered Kalman filters on a plant model ---------------------------------------


@dataclass(frozen=True)
class TriggeredEKF:
    """The EKF taking the reading only where a trigger fires (:mod:`twinbench.baselines.triggered_kf`'s
    (T1) VKF: P⁻_mm ≥ threshold²; (T2) IKF: |y − x⁻_m| ≥ threshold; (T4) PKF: every ``period``-th tick).

    The update is computed for every run and selected, so a trigger that always fires is the EKF
    bit for bit; elsewhere the posterior is the prior (no "no news" correction).
    """

    model: PlantModel
    trigger: str
    """"VKF", "IKF" or "PKF"."""
    threshold: float
    period: int = 10
    name: str = "VKF"
    uncertainty_aware: bool = True

    def __post_init__(self) -> None:
        if self.model.n_outputs != 1:
            raise TwinbenchError(
                f"approach {self.name} triggers on one output; plant {self.model.name} has {self.model.n_outputs}"
            )

    def init(self, n_runs: int) -> tuple[FilterState, int]:
        return _initial(self.model, n_runs), 0

    def step(
        self, state: tuple[FilterState, int], reading: np.ndarray, inputs: PlantInputs, interval_s: float
    ) -> tuple[tuple[FilterState, int], TickEstimate]:
        ekf = BatchEKF(self.model)
        fs, tick = state
        prior = ekf.predict(fs, np.asarray(inputs.command, dtype=float), interval_s)
        post, est = ekf.update(prior, reading)
        i = self.model.measured
        if self.trigger == "VKF":
            fire = prior.p[:, i, i] >= self.threshold**2
        elif self.trigger == "IKF":
            fire = np.abs(reading - prior.x[:, i]) >= self.threshold
        else:
            fire = np.full(reading.shape, (tick + 1) % self.period == 0)
        x = np.where(fire[:, None], post.x, prior.x)
        p = np.where(fire[:, None, None], post.p, prior.p)
        out = TickEstimate(
            x=x[:, i].copy(),
            sigma=np.sqrt(p[:, i, i]),
            synced=fire,
            prior_x=est.prior_x,
            prior_sigma=est.prior_sigma,
            innovation_var=est.innovation_var,
        )
        return (FilterState(x, p), tick + 1), out


def make_vkf(model: PlantModel) -> TriggeredEKF:
    """Variance-triggered EKF: updated when its prior σ of the measured state reaches MDTS's limit."""
    return TriggeredEKF(model, "VKF", model.reliability_limit, name="VKF")


def make_ikf(model: PlantModel) -> TriggeredEKF:
    """Innovation-triggered EKF: updated when |y − x⁻| ≥ 2.45 σ_reading (the incubator's 0.5 °C over 0.204 °C)."""
    return TriggeredEKF(model, "IKF", 2.45 * model.sigma_reading, name="IKF")


def make_pkf(model: PlantModel) -> TriggeredEKF:
    """Periodic EKF: updated every 10th tick."""
    return TriggeredEKF(model, "PKF", 0.0, period=10, name="PKF")
