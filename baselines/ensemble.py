"""EnKF: the ensemble Kalman filter on the UKF's augmented model, batched over runs (and filterpy's as reference).

State s = [T, Th, G_box] (or with C_air, ``UKFConfig.augment_c_air``): the model, initial state
x0, P0 and Q of :mod:`twinbench.baselines.ukf`. The filter is filterpy 2.0.0's
``filterpy.kalman.EnsembleKalmanFilter`` (Evensen 1994; perturbed observations, Burgers, van
Leeuwen & Evensen 1998), step for step, for every run at once (ensemble E: (n_runs, N, n))::

    E₀ ~ N(x0, P0)                                                           (E0)
    predict:  E_i ← f(E_i, Δ) + w_i,  w_i ~ N(0, Q);  x⁻ = mean E;  P⁻ = Σ (E_i − x⁻)(E_i − x⁻)ᵀ / (N − 1)   (E1)
    update:   h_i = E_i[0];  S = Σ (h_i − h̄)² / (N − 1) + R;  P_xz = Σ (E_i − x⁻)(h_i − h̄) / (N − 1)       (E2)
              K = P_xz / S;  E_i ← E_i + K (y + v_i − h_i),  v_i ~ N(0, R)                                 (E3)
              x = mean E;  P = P⁻ − K S Kᵀ  (filterpy's P, reported as σ_T = √P₀₀)                       (E4)

f is the exact ZOH (U1)-(U2) of :mod:`twinbench.baselines.ukf` (compiled, ``batch_ukf._zoh``) with
the member's G_box; Q is built as the UKF's (``batch_ukf._q``, at the posterior mean). In (E2)
x⁻ is the filter's stored mean, as in filterpy: at the first tick (no predict) that is x0, not the
ensemble's mean. A draw N(m, C) of ``size`` rows is ``m + Z F`` with Z standard normal
(``size``, dim) read row by row from the run's generator and F the upper Cholesky factor of C
(:func:`factor`, Fᵀ F = C; zero pivots give zero rows). In order per run: (E0) N·n normals,
then per tick (E1) N·n (when Δ > 0) and (E3) N. :class:`FilterpyEnKF` routes filterpy's draws
(the module-level name ``multivariate_normal``) through the same rule, so the two agree to 1e-9
when fed the same generators (tests).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from twinbench.baselines import batch_ukf as bu
from twinbench.baselines.model import LinearModel
from twinbench.baselines.ukf import UKFConfig, measure, ukf_config, zoh_propagate
from twinbench.core.errors import TwinbenchError
from twinbench.estimators.base import KnownInputs, TickEstimate, heater_of
from twinbench.system.scenario import Scenario

DEFAULT_MEMBERS = 100
"""Ensemble members by default (the issue's benchmark size)."""


def check_count(what: str, n: object) -> int:
    """A member / particle count as an int >= 2, or a one-line error naming ``what``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or int(n) < 2:
        raise TwinbenchError(f"{what} must be a whole number >= 2, got {n!r}")
    return int(n)


@njit(cache=True, error_model="numpy")
def factor(c: np.ndarray) -> np.ndarray:
    """Upper Cholesky factor F of a symmetric PSD C (Fᵀ F = C); a pivot <= 0 gives a zero row."""
    n = c.shape[0]
    u = np.zeros((n, n))
    for j in range(n):
        s = c[j, j]
        for k in range(j):
            s -= u[k, j] * u[k, j]
        if s <= 0.0:
            continue
        d = math.sqrt(s)
        u[j, j] = d
        for i in range(j + 1, n):
            s = c[j, i]
            for k in range(j):
                s -= u[k, j] * u[k, i]
            u[j, i] = s / d
    return u


class NormalStreams:
    """Standard normals (or, with ``uniform``, uniforms on [0, 1)) of every run, read in order from
    its generator in blocks.

    ``take(k)`` returns the next k numbers of every run, (n_runs, k). A generator's numbers do not
    depend on how they are requested (``standard_normal(a)`` then ``(b)`` is ``(a + b)``'s
    values; the same for ``random``), so the blocks are an implementation detail: run j's numbers
    are its stream's.
    """

    def __init__(self, rngs: Sequence[np.random.Generator], block: int, uniform: bool = False) -> None:
        self.uniform = uniform
        self.rngs = list(rngs)
        self.block = max(int(block), 1)
        self.buf = np.empty((len(self.rngs), 0))
        self.pos = 0

    def take(self, k: int) -> np.ndarray:
        if self.pos + k > self.buf.shape[1]:
            rest = self.buf[:, self.pos :]
            more = max(self.block, k - rest.shape[1])
            self.buf = np.concatenate(
                [rest, np.stack([g.random(more) if self.uniform else g.standard_normal(more) for g in self.rngs])],
                axis=1,
            )
            self.pos = 0
        out = self.buf[:, self.pos : self.pos + k]
        self.pos += k
        return out


def draw(rng: np.random.Generator, mean: np.ndarray, cov: np.ndarray, size: int) -> np.ndarray:
    """N(mean, cov), ``size`` rows, by the module docstring's rule (the batched filter's draw)."""
    mean = np.atleast_1d(np.asarray(mean, dtype=float))
    cov = np.atleast_2d(np.asarray(cov, dtype=float))
    z = rng.standard_normal(size * mean.shape[0]).reshape(size, mean.shape[0])
    return mean + z @ factor(cov)


@dataclass(frozen=True)
class EnKFConfig:
    """Choices of the EnKF baseline."""

    ukf: UKFConfig = field(default_factory=UKFConfig)
    """Model, initial state and Q: the UKF's (G_box random walk, Q_param of the other parameters)."""
    members: int = DEFAULT_MEMBERS
    """Ensemble size N."""

    def __post_init__(self) -> None:
        check_count("members", self.members)


class EnKFState(NamedTuple):
    """Every run's filter: ensemble (n_runs, N, n), stored mean x (n_runs, n) and P (n_runs, n, n)."""

    ens: np.ndarray
    x: np.ndarray
    p: np.ndarray
    normals: NormalStreams


@njit(cache=True, error_model="numpy")
def enkf_tick(
    ens: np.ndarray,
    x: np.ndarray,
    p: np.ndarray,
    qm: bu.QModel,
    heater: np.ndarray,
    reading: np.ndarray,
    theta: np.ndarray,
    t_room: float,
    dt: float,
    augment_c_air: bool,
    r: float,
    zq: np.ndarray,
    zr: np.ndarray,
    prior_x: np.ndarray,
    prior_var: np.ndarray,
    innov_var: np.ndarray,
) -> None:
    """One tick for every run, in place: (E1) when ``dt`` > 0 (normals ``zq`` (m, N·n)), then
    (E2)-(E4) (normals ``zr`` (m, N)); writes the prior T, its variance and P⁻₀₀ + R."""
    m, nm, n = ens.shape
    q = np.empty((n, n))
    sr = math.sqrt(r)
    for run in range(m):
        e = ens[run]
        xr = x[run]
        pr = p[run]
        if dt > 0.0:
            bu._q(xr, heater[run], t_room, qm, q)
            f = factor(q)
            for i in range(nm):
                ca = e[i, 3] if augment_c_air else theta[0]
                t, th = bu._zoh(
                    e[i, 0], e[i, 1], heater[run], t_room, ca, e[i, 2], theta[2], theta[3], theta[4] * theta[5], dt
                )
                e[i, 0] = t
                e[i, 1] = th
                for b in range(n):
                    w = 0.0
                    for a in range(n):
                        w += zq[run, i * n + a] * f[a, b]
                    e[i, b] += w
            for a in range(n):
                acc = 0.0
                for i in range(nm):
                    acc += e[i, a]
                xr[a] = acc / nm
            for a in range(n):
                for b in range(n):
                    acc = 0.0
                    for i in range(nm):
                        acc += (e[i, a] - xr[a]) * (e[i, b] - xr[b])
                    pr[a, b] = acc / (nm - 1)
        prior_x[run] = xr[0]
        prior_var[run] = pr[0, 0]
        innov_var[run] = pr[0, 0] + r
        hm = 0.0
        for i in range(nm):
            hm += e[i, 0]
        hm /= nm
        s = 0.0
        for i in range(nm):
            s += (e[i, 0] - hm) * (e[i, 0] - hm)
        s = s / (nm - 1) + r
        gain = np.empty(n)
        for a in range(n):
            acc = 0.0
            for i in range(nm):
                acc += (e[i, a] - xr[a]) * (e[i, 0] - hm)
            gain[a] = (acc / (nm - 1)) * (1.0 / s)
        for i in range(nm):
            innov = reading[run] + sr * zr[run, i] - e[i, 0]
            for a in range(n):
                e[i, a] += gain[a] * innov
        for a in range(n):
            acc = 0.0
            for i in range(nm):
                acc += e[i, a]
            xr[a] = acc / nm
        for a in range(n):
            for b in range(n):
                pr[a, b] = pr[a, b] - gain[a] * s * gain[b]


@dataclass(frozen=True)
class BatchEnKF:
    """The EnKF for all runs at once (TickEstimator protocol with ``init_random``)."""

    scenario: Scenario
    config: EnKFConfig
    model: LinearModel
    """The UKF's linear model (augmented parameters removed from Σ_θ, for Q_param)."""
    x0: np.ndarray
    p0: np.ndarray
    q_rw: np.ndarray
    name: str = "EnKF"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> EnKFState:
        raise TwinbenchError(f"{self.name} draws random numbers: it needs init_random(rngs), not init(n_runs)")

    def init_random(self, rngs: Sequence[np.random.Generator]) -> EnKFState:
        nm, n = self.config.members, self.x0.shape[0]
        normals = NormalStreams(rngs, 64 * nm * (n + 1))
        z = normals.take(nm * n).reshape(len(rngs), nm, n)
        ens = self.x0 + z @ factor(self.p0)  # (E0)
        m = len(rngs)
        return EnKFState(np.ascontiguousarray(ens), np.tile(self.x0, (m, 1)), np.tile(self.p0, (m, 1, 1)), normals)

    def step(
        self, state: EnKFState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[EnKFState, TickEstimate]:
        ens, x, p = state.ens.copy(), state.x.copy(), state.p.copy()
        n_runs, nm, n = ens.shape
        heater = np.asarray(heater_of(inputs), dtype=float)
        m = bu.model_over(self.scenario, self.config.ukf, self.model, interval_s)
        qm = bu.q_model(m, self.q_rw)
        zq = state.normals.take(nm * n) if interval_s > 0 else np.zeros((n_runs, 0))
        zr = state.normals.take(nm)
        prior_x, prior_var, s = np.empty(n_runs), np.empty(n_runs), np.empty(n_runs)
        enkf_tick(
            ens,
            x,
            p,
            qm,
            heater,
            np.asarray(reading, dtype=float),
            self.scenario.plant.twin.as_array(),
            float(m.t_room_c),
            float(interval_s),
            self.config.ukf.augment_c_air,
            float(self.model.r_c2),
            np.ascontiguousarray(zq),
            np.ascontiguousarray(zr),
            prior_x,
            prior_var,
            s,
        )
        est = TickEstimate(
            x=x[:, 0].copy(),
            sigma=np.sqrt(np.maximum(p[:, 0, 0], 0.0)),
            synced=np.ones(n_runs, dtype=bool),
            prior_x=prior_x,
            prior_sigma=np.sqrt(prior_var),
            innovation_var=s,
        )
        return EnKFState(ens, x, p, state.normals), est


def make_enkf_n(scenario: Scenario, members: int, ukf: UKFConfig | None = None) -> BatchEnKF:
    """The EnKF with ``members`` members on the UKF's model, initial state and noise (``ukf`` None:
    :func:`twinbench.baselines.ukf.ukf_config` of the scenario's preset)."""
    ukf = ukf_config(scenario.plant) if ukf is None else ukf
    cfg = EnKFConfig(ukf, check_count("members", members))
    start = bu.ukf_start(scenario, ukf)
    return BatchEnKF(scenario, cfg, start.model, start.x0, start.p0, start.q_rw)


def make_enkf(scenario: Scenario) -> BatchEnKF:
    """Ensemble Kalman filter (100 members, perturbed observations) estimating T, Th and G_box, batched."""
    return make_enkf_n(scenario, DEFAULT_MEMBERS)


# --- the filterpy reference -------------------------------------------------------------------


@contextmanager
def filterpy_draws_from(rng: np.random.Generator) -> Iterator[None]:
    """filterpy's EnKF module draws with the module-level ``multivariate_normal`` (numpy's global
    state): within this block it draws from ``rng`` by :func:`draw` instead. Not thread-safe."""
    from filterpy.kalman import ensemble_kalman_filter as ekf

    saved = ekf.multivariate_normal
    ekf.multivariate_normal = lambda mean, cov, size: draw(rng, mean, cov, int(size))
    try:
        yield
    finally:
        ekf.multivariate_normal = saved


class _RunFilter(NamedTuple):
    kf: Any
    rng: np.random.Generator


@dataclass(frozen=True)
class FilterpyEnKF:
    """filterpy's ``EnsembleKalmanFilter``, one per run, on the same model (the reference of BatchEnKF).

    Its draws are routed to the run's generator (:func:`filterpy_draws_from`), never numpy's global
    state; the swap of filterpy's module name makes it unfit for threads, so it is not a registered
    approach (tests and ``benchmarks/bench_ensemble.py`` use it).
    """

    batch: BatchEnKF
    name: str = "EnKF-filterpy"
    uncertainty_aware: bool = True

    def init(self, n_runs: int) -> list[_RunFilter]:
        raise TwinbenchError(f"{self.name} draws random numbers: it needs init_random(rngs), not init(n_runs)")

    def init_random(self, rngs: Sequence[np.random.Generator]) -> list[_RunFilter]:
        from filterpy.kalman import EnsembleKalmanFilter

        b = self.batch
        plant = b.scenario.plant
        out = []
        for g in rngs:
            with filterpy_draws_from(g):
                kf = EnsembleKalmanFilter(
                    x=b.x0.copy(),
                    P=b.p0.copy(),
                    dim_z=1,
                    dt=plant.control_period_s,
                    N=b.config.members,
                    hx=measure,
                    fx=lambda s, dt: s,
                )
            kf.R = np.array([[b.model.r_c2]])
            out.append(_RunFilter(kf, g))
        return out

    def step(
        self, state: list[_RunFilter], reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[list[_RunFilter], TickEstimate]:
        b = self.batch
        heater = np.asarray(heater_of(inputs), dtype=float)
        theta = b.scenario.plant.twin.as_array()
        t_room = float(b.scenario.plant.t_room_c)
        aug = b.config.ukf.augment_c_air
        n = len(state)
        prior_x, prior_var = np.empty(n), np.empty(n)
        m = bu.model_over(b.scenario, b.config.ukf, b.model, interval_s)
        for r, (kf, g) in enumerate(state):
            with filterpy_draws_from(g):
                if interval_s > 0:
                    q = np.zeros((b.x0.shape[0],) * 2)
                    q[:2, :2] = m.q(kf.x[None, :2], m.inputs(heater[r : r + 1]))[0]
                    q[2:, 2:] = np.diag(b.q_rw)
                    kf.Q = q
                    kf.dt = interval_s

                    def fx(s: np.ndarray, dt: float, h: float = float(heater[r])) -> np.ndarray:
                        ca = float(s[3]) if aug else float(theta[0])
                        out = s.copy()
                        out[0], out[1] = zoh_propagate(
                            float(s[0]),
                            float(s[1]),
                            h,
                            t_room,
                            ca,
                            float(s[2]),
                            float(theta[2]),
                            float(theta[3]),
                            float(theta[4] * theta[5]),
                            dt,
                        )
                        return out

                    kf.fx = fx
                    kf.predict()
                prior_x[r], prior_var[r] = kf.x[0], kf.P[0, 0]
                kf.update(np.array([float(reading[r])]))
        est = TickEstimate(
            x=np.array([f.kf.x[0] for f in state]),
            sigma=np.sqrt(np.maximum([f.kf.P[0, 0] for f in state], 0.0)),
            synced=np.ones(n, dtype=bool),
            prior_x=prior_x,
            prior_sigma=np.sqrt(prior_var),
            innovation_var=prior_var + b.model.r_c2,
        )
        return state, est


def make_enkf_filterpy(scenario: Scenario, members: int = DEFAULT_MEMBERS) -> FilterpyEnKF:
    """filterpy's EnsembleKalmanFilter (one per run) on the EnKF's model: the reference implementation."""
    return FilterpyEnKF(make_enkf_n(scenario, members))
