"""UKF: an unscented Kalman filter that also estimates G_box (optionally C_air), with filterpy.

State s = [T, Th, G_box] (or [T, Th, G_box, C_air] with ``augment_c_air``). One
``filterpy.kalman.UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints`` per run. The transition
is the exact zero-order hold of equations (1)-(2) of :mod:`twinbench.system.plants` over the interval,
heater held, with the parameters of the sigma point (nonlinear in G_box, C_air)::

    x(Δ) = x_ss + e^{AΔ} (x − x_ss),   x_ss = −A⁻¹ B_c u                                  (U1)
    e^{AΔ} = e^{τΔ} [cosh(ωΔ) I + sinh(ωΔ)/ω (A − τ I)],  τ = tr A / 2,  ω² = τ² − det A    (U2)

(U2) is the closed form of the 2×2 exponential; ω² = ((a₀₀ − a₁₁)/2)² + a₀₁ a₁₀ > 0 here since
both couplings are positive, so ω is real. The augmented parameters are random walks,
θ_{k+1} = θ_k + w, w ~ N(0, q_rw²) per tick. The remaining (non-augmented) parameters' uncertainty
enters the [T, Th] block of Q as Q_param (M3) of :mod:`twinbench.baselines.model` with the
augmented parameters removed from Σ_θ, plus Q_model — the same white-per-tick approximation as KF.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from twinbench.baselines import model as mdl
from twinbench.baselines.model import KFConfig, LinearModel
from twinbench.core.arith import expm2_terms, incubator_ab
from twinbench.core.errors import require_non_negative, require_positive
from twinbench.estimators.base import KnownInputs, TickEstimate, heater_of
from twinbench.system.plants import PlantPreset
from twinbench.system.scenario import Scenario


@dataclass(frozen=True)
class UKFConfig:
    """Choices of the UKF baseline; defaults documented per field."""

    kf: KFConfig = field(default_factory=KFConfig)
    """Q_model, Σ_θ scale and P0 floor, as for KF."""
    augment_c_air: bool = False
    """Also estimate C_air (state [T, Th, G_box, C_air])."""
    g_box_rw_w_per_k: float = 1e-4
    """σ of the G_box random walk per control tick, W/K. A choice: small against the twin's
    σ_G_box = 0.015 W/K (paper preset), so G_box is learnt as a near-constant; over 2500 s
    (834 ticks) the walk alone would spread it by only ≈ 0.003 W/K."""
    c_air_rw_j_per_k: float = 1e-4
    """σ of the C_air random walk per control tick, J/K (used with ``augment_c_air``)."""
    g_box_sigma0_w_per_k: float | None = None
    """Initial σ of G_box, W/K; None: the twin's σ (times ``kf.param_sigma_scale``)."""
    c_air_sigma0_j_per_k: float | None = None
    """Initial σ of C_air, J/K; None: the twin's σ (times ``kf.param_sigma_scale``)."""
    alpha: float = 0.5
    """Merwe spread α (a choice: moderate, keeps the central weight O(1))."""
    beta: float = 2.0
    """Merwe β = 2, optimal for Gaussian priors (Van der Merwe 2004)."""
    kappa: float = 0.0
    """Merwe κ (0, the common choice 3 − n for n = 3)."""

    def __post_init__(self) -> None:
        require_non_negative("g_box_rw_w_per_k", self.g_box_rw_w_per_k)
        require_non_negative("c_air_rw_j_per_k", self.c_air_rw_j_per_k)
        if self.g_box_sigma0_w_per_k is not None:
            require_positive("g_box_sigma0_w_per_k", self.g_box_sigma0_w_per_k)
        if self.c_air_sigma0_j_per_k is not None:
            require_positive("c_air_sigma0_j_per_k", self.c_air_sigma0_j_per_k)
        require_positive("alpha", self.alpha)

    @property
    def dim_x(self) -> int:
        return 4 if self.augment_c_air else 3


def zoh_propagate(
    t: float,
    th: float,
    heater: float,
    t_room: float,
    c_air: float,
    g_box: float,
    c_heater: float,
    g_heater: float,
    p_on: float,
    dt: float,
) -> tuple[float, float]:
    """(U1)-(U2): the exact ZOH state after ``dt`` seconds with the heater held (scalars).

    A, B: :func:`twinbench.core.arith.incubator_ab`; (U2): :func:`twinbench.core.arith.expm2_terms` (run
    interpreted, ``py_func``: a per-sigma-point call from filterpy costs less that way).
    """
    a00, a01, a10, a11, b01, b10 = incubator_ab.py_func(c_air, g_box, c_heater, g_heater, p_on)
    b0 = b01 * t_room
    b1 = b10 * heater
    det = a00 * a11 - a01 * a10
    # x_ss = -A^{-1} b
    ss0 = -(a11 * b0 - a01 * b1) / det
    ss1 = -(-a10 * b0 + a00 * b1) / det
    e, ch, sh, tau = expm2_terms.py_func(a00, a01, a10, a11, dt)
    d0 = t - ss0
    d1 = th - ss1
    n0 = e * (ch * d0 + sh * ((a00 - tau) * d0 + a01 * d1))
    n1 = e * (ch * d1 + sh * (a10 * d0 + (a11 - tau) * d1))
    return ss0 + n0, ss1 + n1


@dataclass(frozen=True)
class Transition:
    """fx(s, dt, heater) of the UKF: (U1) with the sigma point's G_box (and C_air); θ random walk."""

    theta: np.ndarray
    """The twin's six parameters (PARAM_NAMES order); augmented ones are taken from s."""
    t_room_c: float
    augment_c_air: bool

    def __call__(self, s: np.ndarray, dt: float, heater: float) -> np.ndarray:
        ca = float(s[3]) if self.augment_c_air else float(self.theta[0])
        t, th = zoh_propagate(
            float(s[0]),
            float(s[1]),
            heater,
            self.t_room_c,
            ca,
            float(s[2]),
            float(self.theta[2]),
            float(self.theta[3]),
            float(self.theta[4] * self.theta[5]),
            dt,
        )
        out = s.copy()
        out[0] = t
        out[1] = th
        return out


def measure(s: np.ndarray) -> np.ndarray:
    """hx(s) = H s = [T]."""
    return s[:1].copy()


@dataclass(frozen=True)
class FilterpyUKF:
    """The UKF approach (TickEstimator protocol); its state is the list of per-run filters."""

    scenario: Scenario
    config: UKFConfig
    model: LinearModel
    """The linear model with the augmented parameters removed from Σ_θ (for Q_param)."""
    name: str = "UKF"
    uncertainty_aware: bool = True

    def model_for(self, interval_s: float) -> LinearModel:
        """The model over ``interval_s`` > 0 (:func:`model_over`)."""
        return model_over(self.scenario, self.config, self.model, interval_s)

    def q_params(self) -> np.ndarray:
        """Random-walk variances of the augmented parameters per tick."""
        rw = [self.config.g_box_rw_w_per_k**2]
        if self.config.augment_c_air:
            rw.append(self.config.c_air_rw_j_per_k**2)
        return np.array(rw)

    def new_filter(self) -> UnscentedKalmanFilter:
        c = self.config
        p = self.scenario.plant
        scale = c.kf.param_sigma_scale
        n = c.dim_x
        points = MerweScaledSigmaPoints(n, alpha=c.alpha, beta=c.beta, kappa=c.kappa)
        fx = Transition(p.twin.as_array(), float(p.t_room_c), c.augment_c_air)
        ukf = UnscentedKalmanFilter(dim_x=n, dim_z=1, dt=p.control_period_s, hx=measure, fx=fx, points=points)
        x0 = [self.model.x0[0], self.model.x0[1], p.twin.g_box_w_per_k]
        s0 = [c.g_box_sigma0_w_per_k if c.g_box_sigma0_w_per_k is not None else scale * p.twin_sigma.g_box_w_per_k]
        if c.augment_c_air:
            x0.append(p.twin.c_air_j_per_k)
            s0.append(
                c.c_air_sigma0_j_per_k if c.c_air_sigma0_j_per_k is not None else scale * p.twin_sigma.c_air_j_per_k
            )
        ukf.x = np.array(x0, dtype=float)
        p0 = np.zeros((n, n))
        p0[:2, :2] = self.model.p0
        p0[2:, 2:] = np.diag(np.maximum(np.square(s0), 0.0))
        ukf.P = p0
        ukf.R = np.array([[self.model.r_c2]])
        return ukf

    def init(self, n_runs: int) -> list[UnscentedKalmanFilter]:
        return [self.new_filter() for _ in range(n_runs)]

    def step(
        self,
        state: list[UnscentedKalmanFilter],
        reading: np.ndarray,
        inputs: KnownInputs | np.ndarray,
        interval_s: float,
    ) -> tuple[list[UnscentedKalmanFilter], TickEstimate]:
        heater = heater_of(inputs)
        nx = self.config.dim_x
        if interval_s > 0:
            m = self.model_for(interval_s)
            u = m.inputs(heater)
            q2 = m.q(np.stack([f.x[:2] for f in state]), u)
            qp = np.diag(self.q_params())
            for r, f in enumerate(state):
                q = np.zeros((nx, nx))
                q[:2, :2] = q2[r]
                q[2:, 2:] = qp
                f.Q = q
                f.predict(dt=interval_s, heater=float(heater[r]))
        else:
            # no prediction: the update's sigma points come straight from (x0, P0)
            for f in state:
                f.sigmas_f = f.points_fn.sigma_points(f.x, f.P)
                f.x_prior = f.x.copy()
                f.P_prior = f.P.copy()
        prior_x = np.array([f.x[0] for f in state])
        prior_sigma = np.sqrt([f.P[0, 0] for f in state])
        s = np.array([f.P[0, 0] + self.model.r_c2 for f in state])
        for r, f in enumerate(state):
            f.update(np.array([float(reading[r])]))
        est = mdl.every_tick(
            np.array([f.x[0] for f in state]), np.sqrt([f.P[0, 0] for f in state]), prior_x, prior_sigma, s
        )
        return state, est


def state_block_mask(config: UKFConfig) -> np.ndarray:
    """Which parameters stay in Σ_θ of the [T, Th] block: all but the augmented ones."""
    keep = np.ones(6, dtype=bool)
    keep[1] = False
    if config.augment_c_air:
        keep[0] = False
    return keep


def model_over(scenario: Scenario, config: UKFConfig, model: LinearModel, interval_s: float) -> LinearModel:
    """``model`` (built for the control period), or the same model rebuilt for another interval."""
    if mdl.other_interval(model, interval_s):
        return mdl.build(scenario, config.kf, interval_s, state_block_mask(config))
    return model


def ukf_config(plant: PlantPreset, base: UKFConfig = UKFConfig()) -> UKFConfig:
    """``base`` with the [T, Th] noise of :func:`twinbench.baselines.model.kf_config` (a calibrated
    preset's process noise instead of Q from the σ's; unchanged for a plain preset)."""
    kf = mdl.kf_config(plant, base.kf)
    return base if kf == base.kf else replace(base, kf=kf)


def scaled(config: UKFConfig, q_scale: float, r_scale: float) -> UKFConfig:
    """``config`` with the Q / R scales of its [T, Th] block set (itself when both are 1)."""
    kf = mdl.scaled(config.kf, q_scale, r_scale)
    return config if kf is config.kf else replace(config, kf=kf)


def make_ukf(
    scenario: Scenario, config: UKFConfig | None = None, q_scale: float = 1.0, r_scale: float = 1.0
) -> FilterpyUKF:
    """The UKF approach's estimator for ``scenario`` (factory of ``approaches.APPROACHES['UKF']``;
    ``config`` None: :func:`ukf_config`; ``q_scale`` / ``r_scale`` multiply the [T, Th] block of Q
    and R, :class:`~twinbench.baselines.model.KFConfig`)."""
    config = scaled(ukf_config(scenario.plant) if config is None else config, q_scale, r_scale)
    return FilterpyUKF(scenario, config, mdl.build(scenario, config.kf, None, state_block_mask(config)))
