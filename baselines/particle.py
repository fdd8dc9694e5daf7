"""PF: a bootstrap particle filter on the parameter-uncertain model, batched over runs and compiled.

Particles s = [T, Th, G_box] (or with C_air, ``UKFConfig.augment_c_air``) on the UKF's model of
:mod:`twinbench.baselines.ukf` (Gordon, Salmond & Smith 1993, the bootstrap filter)::

    s⁽ⁱ⁾₀ ~ N(x0, P0)                                              (the UKF's x0, P0)      (B0)
    predict:  s⁽ⁱ⁾ ← f(s⁽ⁱ⁾, Δ) + w⁽ⁱ⁾,  w⁽ⁱ⁾ ~ N(0, Q)                                      (B1)
    weight:   w̃ᵢ ∝ exp(−(y − T⁽ⁱ⁾)² / (2 σ_y²))                (Gaussian reading likelihood) (B2)
    estimate: T̂ = Σ w̃ᵢ T⁽ⁱ⁾,  σ_T² = Σ w̃ᵢ (T⁽ⁱ⁾ − T̂)²          (weighted mean ± std)        (B3)
    resample: systematic, every tick (Kitagawa 1996): u ~ U[0, 1), the j-th copy is the particle
              i with c_{i−1} ≤ (u + j)/N < c_i, c the cumulative weights                         (B4)

f is the exact ZOH (U1)-(U2) with the particle's own G_box (compiled, ``batch_ukf._zoh``). Q is
the UKF's (``batch_ukf._q`` at the posterior mean): Q_param of the non-augmented parameters plus
Q_model on [T, Th]; on G_box a jitter of σ ``PFConfig.g_box_jitter_w_per_k`` per tick (C_air, if
augmented: the UKF's random walk). The choice: G_box *jittered* (artificial parameter evolution,
Liu & West 2001), by 1e-3 W/K per tick, ten times the UKF's random walk: with the UKF's 1e-4 the
resampled G_box values collapse onto a few (sample impoverishment) and 100 particles lose the
temperature (RMSE 0.43 °C over 10 runs × 2500 s, against 0.14 with 1000 and 0.13 with 3000
particles), with 1e-3 100 particles give 0.092 °C (the UKF 0.097; ``benchmarks/bench_ensemble.py``).
``g_box_jitter_w_per_k=None`` is the UKF's random walk (the UKF's very model); 0 makes the
parameter particles static.
(B4) leaves particle i with ⌊N w̃ᵢ⌋ or
⌈N w̃ᵢ⌉ copies. The prior (before the reading) is the predicted particles' mean and variance of T
(uniform weights after (B4)); the innovation variance is that variance + σ_y².

Random numbers, per run from its generator ``g`` (``init_random``): ``g.spawn(2)`` gives a normal
stream — N·n for (B0), then N·n per prediction — and a uniform stream, one u per tick for (B4).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from twinbench.baselines import batch_ukf as bu
from twinbench.baselines import model as mdl
from twinbench.baselines.ensemble import (
    DrawsRandom,
    NormalStreams,
    check_count,
    initial_draw,
    perturbed_predict,
    prediction_normals,
)
from twinbench.baselines.ukf import UKFConfig, ukf_config
from twinbench.core.errors import require_non_negative
from twinbench.estimators.base import KnownInputs, TickEstimate, heater_of
from twinbench.system.scenario import Scenario

DEFAULT_PARTICLES = 100
"""Particles by default (the issue's benchmark size)."""


@dataclass(frozen=True)
class PFConfig:
    """Choices of the particle filter baseline."""

    ukf: UKFConfig = field(default_factory=UKFConfig)
    """Model, initial state and Q: the UKF's (its G_box random walk is the particles' jitter)."""
    particles: int = DEFAULT_PARTICLES
    """Particle count N."""
    g_box_jitter_w_per_k: float | None = 1e-3
    """σ of the G_box jitter per control tick, W/K (see the module docstring: a choice, measured);
    None: the UKF's random walk ``ukf.g_box_rw_w_per_k``."""

    def __post_init__(self) -> None:
        check_count("particles", self.particles)
        if self.g_box_jitter_w_per_k is not None:
            require_non_negative("g_box_jitter_w_per_k", self.g_box_jitter_w_per_k)

    def q_rw(self, ukf_q_rw: np.ndarray) -> np.ndarray:
        """The jitter variances per tick: G_box's, then (augmented) C_air's random walk."""
        out = np.array(ukf_q_rw, dtype=float)
        if self.g_box_jitter_w_per_k is not None:
            out[0] = self.g_box_jitter_w_per_k**2
        return out


class PFState(NamedTuple):
    """Every run's particles (n_runs, N, n) and posterior mean (n_runs, n), and its streams."""

    particles: np.ndarray
    x: np.ndarray
    normals: NormalStreams
    uniforms: NormalStreams


@njit(cache=True, error_model="numpy")
def systematic_indices(w: np.ndarray, u: float, out: np.ndarray) -> None:
    """(B4): ``out[j]`` = the i with c_{i−1} ≤ (u + j)/N < c_i for normalised weights ``w``."""
    n = w.shape[0]
    i = 0
    c = w[0]
    for j in range(out.shape[0]):
        pos = (u + j) / out.shape[0]
        while pos >= c and i < n - 1:
            i += 1
            c += w[i]
        out[j] = i


class PFOut(NamedTuple):
    """What :func:`pf_tick` writes per run (m,): the posterior and prior T and their variances."""

    post_x: np.ndarray
    post_var: np.ndarray
    prior_x: np.ndarray
    prior_var: np.ndarray


@njit(cache=True, inline="always", error_model="numpy")
def _weights(p: np.ndarray, reading: float, r: float, logw: np.ndarray, w: np.ndarray) -> None:
    """(B2): the normalised weights ``w`` of the particles ``p`` (N, n) given the reading."""
    npt = p.shape[0]
    top = -np.inf
    for i in range(npt):
        d = reading - p[i, 0]
        logw[i] = -0.5 * d * d / r
        top = max(top, logw[i])
    tot = 0.0
    for i in range(npt):
        w[i] = math.exp(logw[i] - top)
        tot += w[i]
    for i in range(npt):
        w[i] /= tot


@njit(cache=True, inline="always", error_model="numpy")
def _resample(p: np.ndarray, w: np.ndarray, u: float, idx: np.ndarray, tmp: np.ndarray) -> None:
    """(B4) in place: the particles ``p`` (N, n) systematically resampled by the weights ``w``."""
    npt, n = p.shape
    systematic_indices(w, u, idx)
    for j in range(npt):
        for a in range(n):
            tmp[j, a] = p[idx[j], a]
    for j in range(npt):
        for a in range(n):
            p[j, a] = tmp[j, a]


@njit(cache=True, error_model="numpy")
def pf_tick(
    parts: np.ndarray,
    x: np.ndarray,
    tm: bu.TickModel,
    heater: np.ndarray,
    reading: np.ndarray,
    zq: np.ndarray,
    u: np.ndarray,
    out: PFOut,
) -> None:
    """One tick for every run, in place: (B1) when ``tm.dt`` > 0 (normals ``zq`` (m, N·n)), (B2)-(B4)
    (uniform ``u`` (m,)); writes the posterior and prior T and their variances into ``out``."""
    m, npt, n = parts.shape
    q = np.empty((n, n))
    logw = np.empty(npt)
    w = np.empty(npt)
    idx = np.empty(npt, dtype=np.int64)
    tmp = np.empty((npt, n))
    for run in range(m):
        p = parts[run]
        if tm.dt > 0.0:
            perturbed_predict(p, x[run], zq[run], heater[run], tm, q)
        mean = 0.0
        for i in range(npt):
            mean += p[i, 0]
        mean /= npt
        var = 0.0
        for i in range(npt):
            var += (p[i, 0] - mean) * (p[i, 0] - mean)
        out.prior_x[run] = mean
        out.prior_var[run] = var / npt
        _weights(p, reading[run], tm.r, logw, w)
        for a in range(n):
            acc = 0.0
            for i in range(npt):
                acc += w[i] * p[i, a]
            x[run, a] = acc
        acc = 0.0
        for i in range(npt):
            acc += w[i] * (p[i, 0] - x[run, 0]) * (p[i, 0] - x[run, 0])
        out.post_x[run] = x[run, 0]
        out.post_var[run] = acc
        _resample(p, w, u[run], idx, tmp)


@dataclass(frozen=True)
class BatchPF(DrawsRandom, bu.OnUKFModel[PFConfig]):
    """The bootstrap particle filter for all runs at once (TickEstimator protocol with ``init_random``)."""

    name: str = "PF"
    uncertainty_aware: bool = True

    def init_random(self, rngs: Sequence[np.random.Generator]) -> PFState:
        npt, n = self.config.particles, self.x0.shape[0]
        pairs = [g.spawn(2) for g in rngs]
        normals = NormalStreams([a for a, _ in pairs], 64 * npt * n)
        uniforms = NormalStreams([b for _, b in pairs], 256, uniform=True)
        parts = initial_draw(normals, npt, self.x0, self.p0)  # (B0)
        return PFState(parts, np.tile(self.x0, (len(rngs), 1)), normals, uniforms)

    def step(
        self, state: PFState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[PFState, TickEstimate]:
        parts, x = state.particles.copy(), state.x.copy()
        n_runs, npt, n = parts.shape
        heater = np.asarray(heater_of(inputs), dtype=float)
        tm = bu.tick_model(self.scenario, self.config.ukf, self.model, self.q_rw, interval_s)
        zq = prediction_normals(state.normals, npt * n, interval_s)
        u = state.uniforms.take(1)[:, 0]
        out = PFOut(*(np.empty(n_runs) for _ in range(4)))
        pf_tick(parts, x, tm, heater, np.asarray(reading, dtype=float), zq, np.ascontiguousarray(u), out)
        est = mdl.every_tick(
            out.post_x, np.sqrt(out.post_var), out.prior_x, np.sqrt(out.prior_var), out.prior_var + self.model.r_c2
        )
        return PFState(parts, x, state.normals, state.uniforms), est


def make_pf_n(
    scenario: Scenario,
    particles: int,
    ukf: UKFConfig | None = None,
    g_box_jitter_w_per_k: float | None = PFConfig.g_box_jitter_w_per_k,
) -> BatchPF:
    """The bootstrap PF with ``particles`` particles on the UKF's model, initial state and noise
    (G_box jittered by ``g_box_jitter_w_per_k`` per tick; None: the UKF's random walk; ``ukf`` None:
    :func:`twinbench.baselines.ukf.ukf_config` of the scenario's preset)."""
    ukf = ukf_config(scenario.plant) if ukf is None else ukf
    cfg = PFConfig(ukf, check_count("particles", particles), g_box_jitter_w_per_k)
    start = bu.ukf_start(scenario, ukf)
    return BatchPF(scenario, cfg, start.model, start.x0, start.p0, cfg.q_rw(start.q_rw))


def make_pf(scenario: Scenario) -> BatchPF:
    """Bootstrap particle filter (100 particles, systematic resampling) over T, Th and a jittered G_box, batched."""
    return make_pf_n(scenario, DEFAULT_PARTICLES)
