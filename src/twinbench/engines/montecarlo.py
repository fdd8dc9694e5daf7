"""Monte Carlo reference of the digital twin: sample its belief, simulate every sample, take moments.

A sample is a parameter set θ ~ N(θ̂, diag σ_θ²) (the preset's ``twin``/``twin_sigma``) and an
initial state x0 ~ N(x̂0, diag σ0²) (``twin_initial``; T and Th independent, as in
:mod:`twinbench.estimators.linear_twin`). Each sample is simulated open loop under a given heater schedule,
exactly (zero-order hold, ``[[Ad, Bd], [0, I]] = exp(M Δ)``) or by forward Euler at a step h
(``(I + M h)^(Δ/h)``, the same map as Δ/h Euler steps), vectorised over samples (axis 0). The
empirical mean and σ at every time are the ground truth for any first-order propagation rule:
nothing is linearised. The standard error of the sample σ is σ / √(2 (n − 1)) (normal samples).

Randomness: one explicit :class:`numpy.random.SeedSequence` per call, nothing global.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinbench.core.arith import incubator_ab
from twinbench.core.errors import TwinbenchError, require_positive
from twinbench.estimators.linear_twin import SOLVERS, Solver, euler_steps
from twinbench.system.plants import PlantPreset

MC_STREAM = 0x4D43
"""Spawn key of the Monte Carlo sample stream under the experiment's entropy ("MC")."""


def mc_seed(entropy: int) -> np.random.SeedSequence:
    """The SeedSequence of the MC samples of experiment ``entropy`` (separate from run streams)."""
    return np.random.SeedSequence(int(entropy), spawn_key=(MC_STREAM,))


def expm_batch(m: np.ndarray) -> np.ndarray:
    """exp(M) for a stack (n, d, d): scaling and squaring with an 18-term Taylor series.

    The scaling makes ‖M / 2^s‖₁ ≤ 1/2, where the truncated series' relative error is below
    0.5^19 / 19! < 1e-22, so the result is accurate to rounding (compared with scipy's expm in
    the tests).
    """
    m = np.asarray(m, dtype=float)
    norm = float(np.max(np.abs(m).sum(axis=-2), initial=0.0))
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0 else 0
    x = m / 2.0**s
    eye = np.broadcast_to(np.eye(m.shape[-1]), m.shape)
    out = eye.copy()
    term = eye.copy()
    for j in range(1, 19):
        term = term @ x / j
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


@dataclass(frozen=True)
class Ensemble:
    """Samples of the twin's belief: parameters (n, 6) in PARAM_NAMES order and x0 (n, 2)."""

    params: np.ndarray
    x0: np.ndarray

    @property
    def n(self) -> int:
        return int(self.params.shape[0])


def sample_twin(preset: PlantPreset, n: int, seed: np.random.SeedSequence) -> Ensemble:
    """n samples of the twin's parameters and initial state (see module docstring)."""
    if int(n) != n or n < 2:
        raise TwinbenchError(f"Monte Carlo needs a whole number of samples >= 2, got {n!r}")
    rng = np.random.Generator(np.random.PCG64(seed))
    theta = preset.twin.as_array() + preset.twin_sigma.as_array() * rng.standard_normal((int(n), 6))
    tw = preset.twin_initial
    x0 = np.array([tw.t_c, tw.th_c]) + np.array([tw.t_sigma_c, tw.th_sigma_c]) * rng.standard_normal((int(n), 2))
    if np.any(theta <= 0):
        raise TwinbenchError("a Monte Carlo parameter sample is <= 0; the Gaussian belief is too wide")
    return Ensemble(theta, x0)


def augmented_batch(params: np.ndarray) -> np.ndarray:
    """M = [[A, B], [0, 0]] of equations (1)-(2) for every parameter row: (n, 6) -> (n, 4, 4).

    The entries are :func:`twinbench.core.arith.incubator_ab` (the one definition), on arrays.
    """
    ca, gb, ch, gh, v, i = (params[:, k] for k in range(6))
    m = np.zeros((params.shape[0], 4, 4))
    m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1], m[:, 0, 3], m[:, 1, 2] = incubator_ab.py_func(ca, gb, ch, gh, v * i)
    return m


def discretise_batch(
    params: np.ndarray, period_s: float, solver: Solver = "zoh", solver_step_s: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd), each (n, 2, 2), over ``period_s`` for every parameter row.

    zoh: (Z1) of :func:`twinbench.system.plants.zoh` with the exponential of :func:`expm_batch` (one
    batched Taylor series for every sample: this is not a second ZOH but a batched matrix
    exponential; ``scipy.linalg.expm`` per sample agrees to rounding, tests/test_montecarlo.py).
    """
    require_positive("period_s", period_s)
    m = augmented_batch(np.atleast_2d(np.asarray(params, dtype=float)))
    if solver == "zoh":
        e = expm_batch(m * period_s)
    elif solver == "euler":
        if solver_step_s is None:
            raise TwinbenchError("the euler solver needs solver_step_s")
        k = euler_steps(period_s, solver_step_s)
        e = np.linalg.matrix_power(np.eye(4) + m * solver_step_s, k)
    else:
        raise TwinbenchError(f"unknown solver {solver!r} (known: {', '.join(SOLVERS)})")
    return e[:, :2, :2], e[:, :2, 2:]


def simulate(
    params: np.ndarray,
    x0: np.ndarray,
    heater: np.ndarray,
    intervals_s: np.ndarray,
    t_room_c: float,
    solver: Solver = "zoh",
    solver_step_s: float | None = None,
) -> np.ndarray:
    """Open-loop trajectories of every sample: params (n, 6), x0 (n, 2), heater (K,) held over
    intervals (K,) s. Returns the states at t = 0 and after each interval, (n, K+1, 2)."""
    params = np.atleast_2d(np.asarray(params, dtype=float))
    x = np.atleast_2d(np.asarray(x0, dtype=float)).copy()
    h = np.asarray(heater, dtype=float)
    dts = np.asarray(intervals_s, dtype=float)
    if h.shape != dts.shape or h.ndim != 1:
        raise TwinbenchError(f"heater {h.shape} and intervals {dts.shape} must be matching 1-D schedules")
    cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    out = np.empty((x.shape[0], h.size + 1, 2))
    out[:, 0] = x
    for k in range(h.size):
        key = float(dts[k])
        if key not in cache:
            cache[key] = discretise_batch(params, key, solver, solver_step_s)
        ad, bd = cache[key]
        u = np.array([h[k], t_room_c])
        x = np.einsum("nab,nb->na", ad, x) + bd @ u
        out[:, k + 1] = x
    return out


@dataclass(frozen=True)
class MCResult:
    """Monte Carlo trajectories of T (all samples) and the moments of T and Th."""

    time_s: np.ndarray
    """(K+1,), s."""
    t_samples: np.ndarray
    """T of every sample, (n, K+1), °C."""
    mean: np.ndarray
    """Sample mean of [T, Th], (K+1, 2)."""
    sigma: np.ndarray
    """Sample σ (ddof 1) of [T, Th], (K+1, 2)."""
    solver: str

    @property
    def n(self) -> int:
        return int(self.t_samples.shape[0])

    @property
    def sigma_se(self) -> np.ndarray:
        """Standard error of the sample σ, σ / √(2 (n − 1)), (K+1, 2)."""
        return self.sigma / np.sqrt(2.0 * (self.n - 1))

    def coverage(self, center: np.ndarray, sigma: np.ndarray, k: float = 2.0) -> np.ndarray:
        """Per time, the fraction of samples of T within center ± k σ (center, σ: (K+1,))."""
        return np.mean(np.abs(self.t_samples - center) <= k * sigma, axis=0)


def run_mc(
    preset: PlantPreset,
    heater: np.ndarray,
    intervals_s: np.ndarray,
    n: int,
    seed: np.random.SeedSequence,
    solver: Solver = "zoh",
    solver_step_s: float | None = None,
) -> MCResult:
    """The MC reference of the preset's twin under a heater schedule (see module docstring)."""
    ens = sample_twin(preset, n, seed)
    x = simulate(ens.params, ens.x0, heater, intervals_s, preset.t_room_c, solver, solver_step_s)
    return MCResult(
        time_s=np.concatenate([[0.0], np.cumsum(np.asarray(intervals_s, dtype=float))]),
        t_samples=np.ascontiguousarray(x[:, :, 0]),
        mean=x.mean(axis=0),
        sigma=x.std(axis=0, ddof=1),
        solver=solver,
    )
