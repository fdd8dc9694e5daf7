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
from functools import partial
from typing import Any, NamedTuple, NoReturn

import numpy as np
from numba import njit

from twinbench.baselines import batch_ukf as bu
from twinbench.baselines import model as mdl
from twinbench.baselines.ukf import Transition, UKFConfig, measure, ukf_config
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


@njit(cache=True, inline="always", error_model="numpy")
def perturbed_predict(
    e: np.ndarray, xr: np.ndarray, z: np.ndarray, heater: float, tm: bu.TickModel, q: np.ndarray
) -> None:
    """(E1) / the PF's (B1) for one run in place: each member (row of ``e``, (N, n)) through the ZOH
    (:func:`twinbench.baselines.batch_ukf.zoh_member`), plus w = z_i F with z_i the i-th n normals
    of ``z`` (N·n,) and F the upper factor of Q (:func:`twinbench.baselines.batch_ukf._q` at ``xr``)."""
    nm, n = e.shape
    bu._q(xr, heater, tm.t_room, tm.qm, q)
    f = factor(q)
    for i in range(nm):
        t, th = bu.zoh_member(e, i, heater, tm.t_room, tm.dt, tm.theta, tm.augment_c_air)
        e[i, 0] = t
        e[i, 1] = th
        for b in range(n):
            w = 0.0
            for a in range(n):
                w += z[i * n + a] * f[a, b]
            e[i, b] += w


@njit(cache=True, inline="always", error_model="numpy")
def _mean_rows(e: np.ndarray, out: np.ndarray) -> None:
    """out = the mean of the rows of ``e`` (N, n)."""
    nm, n = e.shape
    for a in range(n):
        acc = 0.0
        for i in range(nm):
            acc += e[i, a]
        out[a] = acc / nm


@njit(cache=True, error_model="numpy")
def enkf_tick(
    ens: np.ndarray,
    x: np.ndarray,
    p: np.ndarray,
    tm: bu.TickModel,
    heater: np.ndarray,
    reading: np.ndarray,
    zq: np.ndarray,
    zr: np.ndarray,
    out: bu.TickOut,
) -> None:
    """One tick for every run, in place: (E1) when ``tm.dt`` > 0 (normals ``zq`` (m, N·n)), then
    (E2)-(E4) (normals ``zr`` (m, N)); writes the prior T, its variance and P⁻₀₀ + R into ``out``."""
    m, nm, n = ens.shape
    q = np.empty((n, n))
    gain = np.empty(n)
    r = tm.r
    sr = math.sqrt(r)
    for run in range(m):
        e = ens[run]
        xr = x[run]
        pr = p[run]
        if tm.dt > 0.0:
            perturbed_predict(e, xr, zq[run], heater[run], tm, q)
            _mean_rows(e, xr)
            for a in range(n):
                for b in range(n):
                    acc = 0.0
                    for i in range(nm):
                        acc += (e[i, a] - xr[a]) * (e[i, b] - xr[b])
                    pr[a, b] = acc / (nm - 1)
        out.prior_x[run] = xr[0]
        out.prior_var[run] = pr[0, 0]
        out.innov_var[run] = pr[0, 0] + r
        hm = 0.0
        for i in range(nm):
            hm += e[i, 0]
        hm /= nm
        s = 0.0
        for i in range(nm):
            s += (e[i, 0] - hm) * (e[i, 0] - hm)
        s = s / (nm - 1) + r
        for a in range(n):
            acc = 0.0
            for i in range(nm):
                acc += (e[i, a] - xr[a]) * (e[i, 0] - hm)
            gain[a] = (acc / (nm - 1)) * (1.0 / s)
        for i in range(nm):
            innov = reading[run] + sr * zr[run, i] - e[i, 0]
            for a in range(n):
                e[i, a] += gain[a] * innov
        _mean_rows(e, xr)
        for a in range(n):
            for b in range(n):
                pr[a, b] = pr[a, b] - gain[a] * s * gain[b]


def initial_draw(normals: NormalStreams, count: int, x0: np.ndarray, p0: np.ndarray) -> np.ndarray:
    """(E0) / the PF's (B0): ``count`` members of every run from N(x0, P0) by :func:`draw`'s rule,
    (n_runs, count, n), the normals the next count·n of each run's stream."""
    n = x0.shape[0]
    z = normals.take(count * n).reshape(len(normals.rngs), count, n)
    return np.ascontiguousarray(x0 + z @ factor(p0))


def prediction_normals(normals: NormalStreams, count: int, interval_s: float) -> np.ndarray:
    """The next ``count`` normals of every run for a prediction over ``interval_s`` (none at 0)."""
    if interval_s > 0:
        return np.ascontiguousarray(normals.take(count))
    return np.zeros((len(normals.rngs), 0))


class DrawsRandom:
    """A filter that draws random numbers (EnKF, PF): it starts from ``init_random(rngs)`` only."""

    name: str

    def init(self, n_runs: int) -> NoReturn:
        raise TwinbenchError(f"{self.name} draws random numbers: it needs init_random(rngs), not init(n_runs)")


@dataclass(frozen=True)
class BatchEnKF(DrawsRandom, bu.OnUKFModel[EnKFConfig]):
    """The EnKF for all runs at once (TickEstimator protocol with ``init_random``)."""

    name: str = "EnKF"
    uncertainty_aware: bool = True

    def init_random(self, rngs: Sequence[np.random.Generator]) -> EnKFState:
        nm, n = self.config.members, self.x0.shape[0]
        normals = NormalStreams(rngs, 64 * nm * (n + 1))
        ens = initial_draw(normals, nm, self.x0, self.p0)  # (E0)
        m = len(rngs)
        return EnKFState(ens, np.tile(self.x0, (m, 1)), np.tile(self.p0, (m, 1, 1)), normals)

    def step(
        self, state: EnKFState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[EnKFState, TickEstimate]:
        ens, x, p = state.ens.copy(), state.x.copy(), state.p.copy()
        n_runs, nm, n = ens.shape
        heater = np.asarray(heater_of(inputs), dtype=float)
        tm = bu.tick_model(self.scenario, self.config.ukf, self.model, self.q_rw, interval_s)
        zq = prediction_normals(state.normals, nm * n, interval_s)
        zr = state.normals.take(nm)
        out = bu.TickOut(np.empty(n_runs), np.empty(n_runs), np.empty(n_runs))
        enkf_tick(ens, x, p, tm, heater, np.asarray(reading, dtype=float), zq, np.ascontiguousarray(zr), out)
        sigma = np.sqrt(np.maximum(p[:, 0, 0], 0.0))
        est = mdl.every_tick(x[:, 0].copy(), sigma, out.prior_x, np.sqrt(out.prior_var), out.innov_var)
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
class FilterpyEnKF(DrawsRandom):
    """filterpy's ``EnsembleKalmanFilter``, one per run, on the same model (the reference of BatchEnKF).

    Its draws are routed to the run's generator (:func:`filterpy_draws_from`), never numpy's global
    state; the swap of filterpy's module name makes it unfit for threads, so it is not a registered
    approach (tests and ``benchmarks/bench_ensemble.py`` use it).
    """

    batch: BatchEnKF
    name: str = "EnKF-filterpy"
    uncertainty_aware: bool = True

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
        fx = Transition(b.scenario.plant.twin.as_array(), float(b.scenario.plant.t_room_c), b.config.ukf.augment_c_air)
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
                    kf.fx = partial(fx, heater=float(heater[r]))
                    kf.predict()
                prior_x[r], prior_var[r] = kf.x[0], kf.P[0, 0]
                kf.update(np.array([float(reading[r])]))
        est = mdl.every_tick(
            np.array([f.kf.x[0] for f in state]),
            np.sqrt(np.maximum([f.kf.P[0, 0] for f in state], 0.0)),
            prior_x,
            np.sqrt(prior_var),
            prior_var + b.model.r_c2,
        )
        return state, est


def make_enkf_filterpy(scenario: Scenario, members: int = DEFAULT_MEMBERS) -> FilterpyEnKF:
    """filterpy's EnsembleKalmanFilter (one per run) on the EnKF's model: the reference implementation."""
    return FilterpyEnKF(make_enkf_n(scenario, members))
