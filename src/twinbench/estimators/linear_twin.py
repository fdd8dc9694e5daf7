"""'linear' propagation of the digital twin: state and uncertain parameters as one Gaussian.

The twin's belief is z ~ N(m, P) over

    z = [T, Th, C_air, G_box, C_heater, G_heater, V, I]                                     (L0)

(states in °C, parameters in the units of :class:`twinbench.system.plants.IncubatorParams`; the
parameters are constant in time). Over one control period Δ with the heater held, the model of
:mod:`twinbench.system.plants` (equations (1)-(2)) is x' = Ad(θ) x + Bd(θ) u, u = [heater, T_room],
discretised either exactly (zero-order hold) or by forward Euler at a solver step h::

    zoh:    [[Ad, Bd], [0, I]] = exp(M Δ),            M = [[A(θ), B(θ)], [0, 0]]            (L1)
    euler:  [[Ad, Bd], [0, I]] = (I + M h)^(Δ/h)                                            (L2)

(L2) is exactly Δ/h Euler steps x ← x + h (A x + B u) with u held (up to rounding). The mean is
propagated through the map and the covariance through its exact Jacobian at the mean::

    m_x' = Ad(θ̂) m_x + Bd(θ̂) u,     m_θ' = m_θ = θ̂                                         (L3)
    G = ∂z'/∂z = [[Ad, J], [0, I]],  J[:, i] = (∂Ad/∂θ_i) m_x + (∂Bd/∂θ_i) u                 (L4)
    P' = G P Gᵀ + Q,                 Q = blockdiag(Q_model, 0)                               (L5)

Q_model (°C² per control period) is optional additive process noise for model-form error
(default 0). The derivatives of (L1) are exact, by the block-triangular exponential (Van Loan
1978; Mathias 1996)::

    exp([[M, E_i], [0, M]] Δ) = [[exp(MΔ), ∂exp(MΔ)/∂θ_i], [0, exp(MΔ)]],   E_i = ∂M/∂θ_i     (L6)

and those of (L2) by the same identity for powers: [[N, D], [0, N]]^k = [[N^k, ∂N^k], [0, N^k]]
with N = I + M h and D = (∂M/∂θ_i) h. Everything is vectorised with the run axis first: means
(n, 8), covariances (n, 8, 8), inputs (n,).

Two per-tick estimators (:class:`twinbench.estimators.base.TickEstimator`) use it:

``UADT-L``  the twin alone (no syncs): the uncertainty-aware controller is fed m_T ± √P_TT.
``MDTS-L``  the paper's mitigation (Sec. 4.2) with correct covariances, see :class:`MDTSLinear`.

Initial state: T(0), Th(0) from the preset's ``twin_initial``, independent of each other and of
the parameters. The paper's ``shared_initial_object`` quirk (T(0) and Th(0) *are* the C_air
object) is not reproduced: in correlated semantics it would make the initial temperatures equal
to the heat capacity, which is a unit error, not a belief (its σ, 0.006 °C, is negligible).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np
from scipy.linalg import expm

from twinbench.core import batchops
from twinbench.core.arith import fuse_weighted_arrays, mdtsl_reset_rows
from twinbench.core.errors import TwinbenchError, require_non_negative, require_positive
from twinbench.estimators.base import KnownInputs, TickEstimate, heater_of
from twinbench.system.plants import (
    IncubatorParams,
    PlantPreset,
    augmented_matrix,
    continuous_derivatives,
    continuous_matrices,
    zoh,
)

if TYPE_CHECKING:
    from twinbench.system.scenario import Scenario

Solver = Literal["zoh", "euler"]
SOLVERS: tuple[str, ...] = ("zoh", "euler")

N_STATES = 2
N_PARAMS = 6
N_Z = N_STATES + N_PARAMS
Z_NAMES: tuple[str, ...] = ("T", "Th", "C_air", "G_box", "C_heater", "G_heater", "V", "I")
"""Order of the joint vector z (L0)."""


# ---------------------------------------------------------------------------------------------
# generic linear-in-x models and their discretisation


@dataclass(frozen=True)
class ContinuousModel:
    """dx/dt = A(θ) x + B(θ) u at a parameter value θ̂, with ∂A/∂θ_i and ∂B/∂θ_i."""

    a: np.ndarray
    """A, (nx, nx)."""
    b: np.ndarray
    """B, (nx, nu)."""
    da: np.ndarray
    """∂A/∂θ, (np, nx, nx)."""
    db: np.ndarray
    """∂B/∂θ, (np, nx, nu)."""

    @property
    def nx(self) -> int:
        return int(self.a.shape[0])

    @property
    def nu(self) -> int:
        return int(self.b.shape[1])

    @property
    def n_params(self) -> int:
        return int(self.da.shape[0])

    def augmented(self) -> tuple[np.ndarray, np.ndarray]:
        """M = [[A, B], [0, 0]] (n, n) and E_i = ∂M/∂θ_i (np, n, n), n = nx + nu."""
        nx, nu = self.nx, self.nu
        m = augmented_matrix(self.a, self.b)
        e = np.zeros((self.n_params, nx + nu, nx + nu))
        e[:, :nx, :nx] = self.da
        e[:, :nx, nx:] = self.db
        return m, e


@dataclass(frozen=True)
class Discretisation:
    """x' = Ad x + Bd u over ``period_s`` with its exact parameter derivatives ((L1)/(L2), (L6))."""

    period_s: float
    solver: str
    solver_step_s: float | None
    """Euler step h (None for zoh)."""
    ad: np.ndarray
    """Ad, (nx, nx)."""
    bd: np.ndarray
    """Bd, (nx, nu)."""
    dad: np.ndarray
    """∂Ad/∂θ, (np, nx, nx)."""
    dbd: np.ndarray
    """∂Bd/∂θ, (np, nx, nu)."""


def euler_steps(period_s: float, step_s: float) -> int:
    """Δ/h as a whole number of Euler steps, or a one-line error."""
    require_positive("solver_step_s", step_s)
    k = period_s / step_s
    if abs(k - round(k)) > 1e-9 * max(k, 1.0) or round(k) < 1:
        raise TwinbenchError(f"period {period_s} s is not a whole number of Euler steps of {step_s} s")
    return int(round(k))


def discretise(
    model: ContinuousModel, period_s: float, solver: Solver = "zoh", solver_step_s: float | None = None
) -> Discretisation:
    """(Ad, Bd) and their exact derivatives over ``period_s``: (L1) or (L2), derivatives by (L6).

    (L1) is :func:`twinbench.system.plants.zoh`, the one ZOH of a single model.
    """
    require_positive("period_s", period_s)
    if solver not in SOLVERS:
        raise TwinbenchError(f"unknown solver {solver!r} (known: {', '.join(SOLVERS)})")
    m, e = model.augmented()
    n = m.shape[0]
    big = np.zeros((model.n_params, 2 * n, 2 * n))
    if solver == "zoh":
        big[:, :n, :n] = m * period_s
        big[:, n:, n:] = m * period_s
        big[:, :n, n:] = e * period_s
        out = expm(big) if model.n_params else np.zeros((0, 2 * n, 2 * n))
        ad, bd = zoh(model.a, model.b, period_s)
        step = None
    else:
        if solver_step_s is None:
            raise TwinbenchError("the euler solver needs solver_step_s")
        k = euler_steps(period_s, solver_step_s)
        step = float(solver_step_s)
        nm = np.eye(n) + m * step
        big[:, :n, :n] = nm
        big[:, n:, n:] = nm
        big[:, :n, n:] = e * step
        out = np.linalg.matrix_power(big, k) if model.n_params else np.zeros((0, 2 * n, 2 * n))
        full = np.linalg.matrix_power(nm, k)
        ad, bd = full[: model.nx, : model.nx], full[: model.nx, model.nx :]
    nx = model.nx
    d = out[:, :n, n:]
    return Discretisation(
        period_s=float(period_s),
        solver=solver,
        solver_step_s=step,
        ad=ad,
        bd=bd,
        dad=d[:, :nx, :nx],
        dbd=d[:, :nx, nx:],
    )


def state_jacobian(disc: Discretisation, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """J of (L4) for a batch: x (n, nx), u (n, nu) -> (n, nx, np)."""
    # spelled out with batchops so every run's numbers are independent of the batch size
    cols = [batchops.mv(disc.dad[i], x) + batchops.mv(disc.dbd[i], u) for i in range(disc.dad.shape[0])]
    return np.stack(cols, axis=-1) if cols else np.zeros((x.shape[0], x.shape[1], 0))


def transition(disc: Discretisation, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """G = ∂z'/∂z of (L4) for a batch: (n, nz, nz), nz = nx + np."""
    nx, npar = disc.ad.shape[0], disc.dad.shape[0]
    n = x.shape[0]
    g = np.zeros((n, nx + npar, nx + npar))
    g[:, :nx, :nx] = disc.ad
    g[:, :nx, nx:] = state_jacobian(disc, x, u)
    g[:, nx:, nx:] = np.eye(npar)
    return g


def predict(
    mean: np.ndarray, cov: np.ndarray, u: np.ndarray, disc: Discretisation, q_model: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """One period of (L3)-(L5) for a batch: mean (n, nz), cov (n, nz, nz), u (n, nu).

    ``q_model`` (nx, nx) is added to the state block (None: no process noise).
    """
    nx = disc.ad.shape[0]
    x = mean[:, :nx]
    g = transition(disc, x, u)
    new_mean = mean.copy()
    new_mean[:, :nx] = batchops.mv(disc.ad, x) + batchops.mv(disc.bd, u)
    new_cov = batchops.sandwich(g, cov)
    if q_model is not None:
        new_cov[:, :nx, :nx] += q_model
    new_cov = 0.5 * (new_cov + np.swapaxes(new_cov, 1, 2))
    return new_mean, new_cov


# ---------------------------------------------------------------------------------------------
# the incubator twin


def incubator_model(p: IncubatorParams) -> ContinuousModel:
    """A, B of equations (1)-(2) at ``p`` and their derivatives w.r.t. the six parameters (L0 order).

    With A = [[-(Gh+Gb)/Ca, Gh/Ca], [Gh/Ch, -Gh/Ch]], B = [[0, Gb/Ca], [V I/Ch, 0]]:
    ∂/∂Ca scales row 0 by -1/Ca, ∂/∂Ch scales row 1 by -1/Ch, and Gb, Gh, V, I enter linearly.
    """
    a, b = continuous_matrices(p)
    da, db = continuous_derivatives(p)
    return ContinuousModel(a, b, da, db)


@dataclass(frozen=True)
class LinearTwinConfig:
    """Choices of the linear twin; defaults: exact solver, no process noise."""

    solver: Solver = "zoh"
    solver_step_s: float | None = None
    """Euler step (euler only; None: the preset's solver step)."""
    q_model_t_c2: float = 0.0
    """Additive process noise on T, °C² per control period (model-form error; default 0)."""
    q_model_th_c2: float = 0.0
    """Additive process noise on Th, °C² per control period (default 0)."""

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise TwinbenchError(f"unknown solver {self.solver!r} (known: {', '.join(SOLVERS)})")
        require_non_negative("q_model_t_c2", self.q_model_t_c2)
        require_non_negative("q_model_th_c2", self.q_model_th_c2)
        if self.solver_step_s is not None:
            require_positive("solver_step_s", self.solver_step_s)


@dataclass(frozen=True)
class LinearTwin:
    """The incubator twin in 'linear' semantics: parameters, priors and the per-period model."""

    params: IncubatorParams
    param_sigma: np.ndarray
    """σ of the six parameters, (6,)."""
    x0: np.ndarray
    """Initial mean [T, Th], (2,), °C."""
    x0_sigma: np.ndarray
    """Initial σ of [T, Th], (2,), °C (independent)."""
    t_room_c: float
    period_s: float
    solver: str
    solver_step_s: float | None
    q_model: np.ndarray
    """Q_model, (2, 2), °C² per period."""
    model: ContinuousModel = field(repr=False)
    disc: Discretisation = field(repr=False)
    """The model over one control period."""

    def discretisation(self, interval_s: float) -> Discretisation:
        """The model over ``interval_s`` (the prebuilt one for the control period)."""
        if abs(interval_s - self.period_s) <= 1e-12 * self.period_s:
            return self.disc
        return discretise(self.model, interval_s, self.solver, self.solver_step_s)  # type: ignore[arg-type]

    def q_for(self, interval_s: float) -> np.ndarray:
        """Q_model scaled to ``interval_s`` (a white-noise intensity: variance ∝ time)."""
        return self.q_model * (interval_s / self.period_s)

    def initial(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """m0 (n, 8) and P0 (n, 8, 8) of (L0): diag(σ_T0², σ_Th0², σ_θ²)."""
        mean = np.concatenate([self.x0, self.params.as_array()])
        var = np.concatenate([self.x0_sigma**2, self.param_sigma**2])
        return np.tile(mean, (n, 1)), np.tile(np.diag(var), (n, 1, 1))

    def inputs(self, heater: np.ndarray) -> np.ndarray:
        """u = [heater, T_room] for a batch: heater (n,) -> (n, 2)."""
        h = np.asarray(heater, dtype=float)
        return np.stack([h, np.full(h.shape, self.t_room_c)], axis=-1)

    def predict(
        self, mean: np.ndarray, cov: np.ndarray, heater: np.ndarray, interval_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(L3)-(L5) over ``interval_s`` with the heater (n,) held."""
        q = self.q_for(interval_s)
        return predict(mean, cov, self.inputs(heater), self.discretisation(interval_s), q if q.any() else None)


def linear_twin(preset: PlantPreset, config: LinearTwinConfig = LinearTwinConfig()) -> LinearTwin:
    """The linear twin of a preset's ``twin``/``twin_sigma``/``twin_initial`` (see module docstring)."""
    step = None
    if config.solver == "euler":
        step = preset.solver_step_s if config.solver_step_s is None else config.solver_step_s
    model = incubator_model(preset.twin)
    tw = preset.twin_initial
    return LinearTwin(
        params=preset.twin,
        param_sigma=preset.twin_sigma.as_array(),
        x0=np.array([tw.t_c, tw.th_c]),
        x0_sigma=np.array([tw.t_sigma_c, tw.th_sigma_c]),
        t_room_c=float(preset.t_room_c),
        period_s=float(preset.control_period_s),
        solver=config.solver,
        solver_step_s=step,
        q_model=np.diag([config.q_model_t_c2, config.q_model_th_c2]),
        model=model,
        disc=discretise(model, preset.control_period_s, config.solver, step),
    )


@dataclass(frozen=True)
class OpenLoop:
    """An open-loop propagation: times (K+1,), means (n, K+1, 8), covariances (n, K+1, 8, 8)."""

    time_s: np.ndarray
    mean: np.ndarray
    cov: np.ndarray

    @property
    def t_mean(self) -> np.ndarray:
        """Mean of T, (n, K+1)."""
        return self.mean[:, :, 0]

    @property
    def t_sigma(self) -> np.ndarray:
        """σ of T, (n, K+1)."""
        return np.sqrt(self.cov[:, :, 0, 0])


def open_loop(twin: LinearTwin, heater: np.ndarray, intervals_s: np.ndarray | None = None) -> OpenLoop:
    """Propagate the twin open loop under a heater schedule.

    ``heater`` (K,) or (n, K): the command held over interval k; ``intervals_s`` (K,) the interval
    lengths (default: all the control period). Returns the belief at t = 0 and after each interval.
    """
    h = np.atleast_2d(np.asarray(heater, dtype=float))
    n, k_int = h.shape
    dts = np.full(k_int, twin.period_s) if intervals_s is None else np.asarray(intervals_s, dtype=float)
    if dts.shape != (k_int,):
        raise TwinbenchError(f"intervals_s has shape {dts.shape}, expected ({k_int},)")
    mean, cov = twin.initial(n)
    means = np.empty((n, k_int + 1, N_Z))
    covs = np.empty((n, k_int + 1, N_Z, N_Z))
    means[:, 0], covs[:, 0] = mean, cov
    for k in range(k_int):
        mean, cov = twin.predict(mean, cov, h[:, k], float(dts[k]))
        means[:, k + 1], covs[:, k + 1] = mean, cov
    return OpenLoop(np.concatenate([[0.0], np.cumsum(dts)]), means, covs)


# ---------------------------------------------------------------------------------------------
# per-tick estimators


class TwinState(NamedTuple):
    """The belief of every run: mean (n, 8), covariance (n, 8, 8)."""

    mean: np.ndarray
    cov: np.ndarray


def predicted(twin: LinearTwin, state: TwinState, heater: np.ndarray, interval_s: float) -> TwinState:
    """The belief after the interval that just ended (a fresh copy at the first tick, interval 0)."""
    if interval_s > 0:
        return TwinState(*twin.predict(state.mean, state.cov, heater, interval_s))
    return TwinState(state.mean.copy(), state.cov.copy())


@dataclass(frozen=True)
class _LinearTwinEstimator:
    """What UADT-L and MDTS-L share: the linear twin, the reading's σ (°C), the twin's initial
    belief and its prediction over the interval that just ended."""

    twin: LinearTwin
    sigma_reading_c: float

    def init(self, n_runs: int) -> TwinState:
        return TwinState(*self.twin.initial(n_runs))

    def prior(
        self, state: TwinState, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The belief (mean, cov) after the interval that just ended, and copies of T's prior mean
        and variance, each (n_runs,)."""
        mean, cov = predicted(self.twin, state, heater_of(inputs), interval_s)
        return mean, cov, mean[:, 0].copy(), cov[:, 0, 0].copy()


@dataclass(frozen=True)
class UADTLinear(_LinearTwinEstimator):
    """UADT-L: the linear twin alone feeds the uncertainty-aware controller (no syncs)."""

    name: str = "UADT-L"
    uncertainty_aware: bool = True

    def step(
        self, state: TwinState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[TwinState, TickEstimate]:
        mean, cov, x, var = self.prior(state, inputs, interval_s)
        est = TickEstimate(
            x=x,
            sigma=np.sqrt(var),
            synced=np.zeros(x.shape, dtype=bool),
            prior_x=x.copy(),
            prior_sigma=np.sqrt(var),
            innovation_var=var + self.sigma_reading_c**2,
        )
        return TwinState(mean, cov), est


@dataclass(frozen=True)
class MDTSLinear(_LinearTwinEstimator):
    """MDTS-L: the paper's mitigation rule (Sec. 4.2) with the linear twin's correct covariances.

    At every tick, after the prediction (prior m_T, σ_d² = P_TT):

    * fuse for the controller (twin and reading independent; paper's weighted average)::

        T_A = (1 − w) m_T + w y,  σ_A² = σ_d² σ_p² / (σ_d² + σ_p²),  w = σ_d² / (σ_d² + σ_p²)   (R1)

    * if σ_d > ``reliability_limit_c``: reset the twin's T to T_A (a sync). The covariance reset is
      the exact covariance of that rule — the linear map T ← (1 − w) T + w y with the reading's
      error independent of z, i.e. the Joseph form of a gain K = w e_T that corrects T only::

        m_T ← T_A,  P ← D P D + w² σ_p² e_T e_Tᵀ,  D = I − w e_T e_Tᵀ                          (R2)

      so P_TT ← σ_A², Cov(T, z_j) ← (1 − w) Cov(T, z_j), every other entry unchanged (P stays
      positive semi-definite: it is a covariance of a linear function of Gaussians).

    What differs from a Kalman update (the Bayesian conditioning on y): the KF's gain is
    K = P e_T / (σ_d² + σ_p²), equal to w on T but also non-zero on Th and the parameters (through
    their covariance with T), which the KF corrects and whose variances it shrinks; (R2) leaves
    their means and variances as they were. It also differs from the lock-step MDTS in three ways:
    its σ's are correct (no root-sum-square independence, no dt² term); the reset is checked at
    ticks only (the kernel checks every 1 ms step and reads the sensor between ticks); and Th is
    not reset (the kernel averages Th with a heater-temperature reading the paper's text does not
    describe; this harness has no heater sensor).
    """

    reliability_limit_c: float
    name: str = "MDTS-L"
    uncertainty_aware: bool = True

    def step(
        self, state: TwinState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[TwinState, TickEstimate]:
        mean, cov, prior_x, var_d = self.prior(state, inputs, interval_s)
        var_p = self.sigma_reading_c**2
        fused, fused_var, w = fuse_weighted_arrays(prior_x, var_d, reading, var_p)  # (R1)
        total = var_d + var_p
        reset = np.sqrt(var_d) > self.reliability_limit_c
        r = np.nonzero(reset)[0]
        mdtsl_reset_rows(mean, cov, r, 0, fused[r], w[r], var_p)  # (R2)
        est = TickEstimate(
            x=fused,
            sigma=np.sqrt(fused_var),
            synced=reset,
            prior_x=prior_x,
            prior_sigma=np.sqrt(var_d),
            innovation_var=total,
        )
        return TwinState(mean, cov), est


def make_uadt_l(scenario: Scenario) -> UADTLinear:
    """The UADT-L estimator for a scenario (factory of ``approaches.APPROACHES['UADT-L']``)."""
    return UADTLinear(linear_twin(scenario.plant), scenario.sensor.sigma_c)


def make_mdts_l(scenario: Scenario) -> MDTSLinear:
    """The MDTS-L estimator for a scenario (factory of ``approaches.APPROACHES['MDTS-L']``)."""
    return MDTSLinear(linear_twin(scenario.plant), scenario.sensor.sigma_c, scenario.reliability_limit_c)
