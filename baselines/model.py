"""The discrete linear incubator model shared by the Kalman baselines (KF, BKF, UKF).

State x = [T, Th] (°C), input u = [heater, T_room] (heater in {0, 1}, T_room in °C). Over one
control period Δ with the heater held (zero-order hold) the twin's model (:mod:`twinbench.system.plants`,
equations (1)-(2)) is exactly

    x_{k+1} = F(θ) x_k + B(θ) u_k,   [[F, B], [0, I]] = exp([[A(θ), B_c(θ)], [0, 0]] Δ)      (M1)

with (F, B) from ``control.c2d`` (:func:`twinbench.system.plants.zoh_matrices`) at the twin's parameter
estimate θ̂ = (C_air, G_box, C_heater, G_heater, V, I) and measurement y_k = H x_k + v_k,
H = [1, 0], v_k ~ (0, R), R = σ_reading² (the averaged sensor's σ).

Process noise Q = Q_param + Q_model.

* Q_param — the twin's parameter uncertainty to first order. Write θ = θ̂ + δ with
  δ ~ N(0, Σ_θ), Σ_θ = diag(twin_sigma²). Linearising (M1) in θ,

      x_{k+1} ≈ F(θ̂) x_k + B(θ̂) u_k + J(x_k, u_k) δ,
      J(x, u)[:, i] = (∂F/∂θ_i) x + (∂B/∂θ_i) u                                         (M2)

  so the parameter error adds covariance Q_param = J Σ_θ Jᵀ (M3), evaluated at the current
  posterior mean and the held input every tick. The derivatives ∂[F B]/∂θ_i are exact: the
  Fréchet derivative of the matrix exponential (``scipy.linalg.expm_frechet``) of the augmented
  matrix in the direction of ∂[A B_c]/∂θ_i Δ, computed once per model; the tests check them
  against central finite differences of ``control.c2d``.
  Approximation (stated, not hidden): δ is *constant* in a run (a bias), but (M3) treats it as a
  fresh independent draw every tick (white). The filter therefore neither accumulates the
  bias's effect across ticks nor learns it; the correlation between successive prediction errors
  is ignored. The UKF baseline augments G_box (and optionally C_air) to learn that part instead.
* Q_model = diag(q_model_t, q_model_th), °C² per tick — everything else the linear model misses
  (the truth plant is forward Euler at the solver step, not ZOH; the bias's accumulation). The
  default is tuned so that the closed-loop NIS is inside its χ² band (see :class:`KFConfig`).

Initial state: x0 = the twin's initial state, P0 = diag(max(σ0², p0_floor)).
All batch functions take the run axis first: x, u (n, 2) -> (n, 2) and covariances (n, 2, 2).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm_frechet

from twinbench.core import batchops
from twinbench.core.errors import require_non_negative, require_positive
from twinbench.estimators.base import TickEstimate
from twinbench.system import plants
from twinbench.system.plants import IncubatorParams
from twinbench.system.scenario import Scenario

H = np.array([[1.0, 0.0]])
"""Measurement matrix: the box sensor reads T."""


@dataclass(frozen=True)
class KFConfig:
    """Choices of the Kalman baselines' noise model; defaults documented per field."""

    q_model_t_c2: float = 0.01**2
    """Additive process noise on T, °C² per control tick. Default (0.01 °C)², kept after checking
    it, not tuned: closed loop on the paper preset, seed 0, KF mean NIS / NEES over runs and ticks
    = 0.85 / 0.99 for 20 runs × 600 s (χ² band of the per-tick average [0.48, 1.71]) and
    0.94 / 1.09 for 100 runs × 2500 s (band [0.74, 1.30]). Neighbours, 100 × 2500 s: q = 0 gives
    NIS 1.52, NEES 2.94 (over-confident: the white-parameter Q_param alone misses the bias's
    accumulation in Th); q = (0.03)² gives NEES 0.61 (under-confident)."""
    q_model_th_c2: float = 0.01**2
    """Additive process noise on Th, °C² per control tick. Default (0.01 °C)², as for T."""
    param_noise: bool = True
    """Include Q_param = J Σ_θ Jᵀ (M3); False: Q = Q_model only (constant Q)."""
    param_sigma_scale: float = 1.0
    """Multiplies the twin's parameter σ's in Σ_θ (1: the twin's stated uncertainty)."""
    p0_floor_c2: float = 1e-6
    """Floor of the initial variances, °C², to keep P0 positive definite (paper σ0 = 0.006 °C
    gives 3.6e-5, above the floor)."""
    q_scale: float = 1.0
    """Multiplies the whole process noise of the [T, Th] block, Q = q_scale (Q_param + Q_model)
    (1: unchanged; ``twinbench tune`` chooses it). The UKF's random walks of its augmented
    parameters are not scaled."""
    r_scale: float = 1.0
    """Multiplies the reading noise the filter assumes, R = r_scale σ_reading² (1: unchanged; the
    simulated sensor is not changed)."""

    def __post_init__(self) -> None:
        require_non_negative("q_model_t_c2", self.q_model_t_c2)
        require_non_negative("q_model_th_c2", self.q_model_th_c2)
        require_non_negative("param_sigma_scale", self.param_sigma_scale)
        require_positive("p0_floor_c2", self.p0_floor_c2)
        require_positive("q_scale", self.q_scale)
        require_positive("r_scale", self.r_scale)


def continuous_derivatives(p: IncubatorParams) -> tuple[np.ndarray, np.ndarray]:
    """∂A/∂θ_i and ∂B_c/∂θ_i of equations (1)-(2) (:func:`twinbench.system.plants.continuous_derivatives`)."""
    return plants.continuous_derivatives(p)


def discrete_derivatives(p: IncubatorParams, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """∂F/∂θ_i and ∂B/∂θ_i of (M1), each (6, 2, 2): Fréchet derivative of expm of the augmented matrix."""
    m = plants.augmented_matrix(*plants.continuous_matrices(p)) * dt_s
    da, db = continuous_derivatives(p)
    df = np.empty((6, 2, 2))
    dbd = np.empty((6, 2, 2))
    for k in range(6):
        e = np.zeros((4, 4))
        e[:2, :2] = da[k] * dt_s
        e[:2, 2:] = db[k] * dt_s
        d = expm_frechet(m, e, compute_expm=False)
        df[k] = d[:2, :2]
        dbd[k] = d[:2, 2:]
    return df, dbd


@dataclass(frozen=True)
class LinearModel:
    """(M1)-(M3) for one control period: matrices, parameter covariance and noise settings."""

    dt_s: float
    f: np.ndarray
    """F, (2, 2)."""
    b: np.ndarray
    """B, (2, 2); columns heater, T_room."""
    df: np.ndarray
    """∂F/∂θ, (6, 2, 2)."""
    db: np.ndarray
    """∂B/∂θ, (6, 2, 2)."""
    theta_var: np.ndarray
    """diag of Σ_θ, (6,), in PARAM_NAMES units squared."""
    q_model: np.ndarray
    """Q_model, (2, 2), °C²."""
    r_c2: float
    """R = σ_reading², °C²."""
    x0: np.ndarray
    """Initial mean (2,), °C."""
    p0: np.ndarray
    """Initial covariance (2, 2), °C²."""
    t_room_c: float
    param_noise: bool

    def inputs(self, heater: np.ndarray) -> np.ndarray:
        """u = [heater, T_room] for a batch: heater (n,) -> (n, 2)."""
        h = np.asarray(heater, dtype=float)
        return np.stack([h, np.full(h.shape, self.t_room_c)], axis=-1)

    def jacobian(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """J(x, u) of (M2) for a batch: x, u (n, 2) -> (n, 2, 6)."""
        # J[n, a, i] = Σ_b dF_i[a, b] x[n, b] + dB_i[a, b] u[n, b], spelled out (batchops)
        cols = [batchops.mv(self.df[i], x) + batchops.mv(self.db[i], u) for i in range(self.df.shape[0])]
        return np.stack(cols, axis=-1)

    def q(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Q = J Σ_θ Jᵀ + Q_model (M3) for a batch: x, u (n, 2) -> (n, 2, 2)."""
        n = x.shape[0]
        out = np.broadcast_to(self.q_model, (n, 2, 2)).copy()
        if self.param_noise:
            j = self.jacobian(x, u)
            for i in range(j.shape[-1]):  # Σ_i J[:, :, i] var_i J[:, :, i]ᵀ, in a fixed order
                out = out + self.theta_var[i] * j[:, :, i, None] * j[:, None, :, i]
        return out


@dataclass(frozen=True)
class LinearFilter:
    """What the Kalman baselines on the linear model (KF, BKF) hold: the scenario, the noise
    settings and the model built for the control period."""

    scenario: Scenario
    config: KFConfig
    model: LinearModel

    def model_for(self, interval_s: float) -> LinearModel:
        """The model over ``interval_s`` > 0 (the prebuilt one for the control period)."""
        if other_interval(self.model, interval_s):
            return build(self.scenario, self.config, interval_s)
        return self.model


def other_interval(model: LinearModel, interval_s: float) -> bool:
    """True if ``interval_s`` > 0 is not the interval ``model`` was built for (to 1e-12 relative):
    the filters then rebuild the model over it."""
    return interval_s > 0 and abs(interval_s - model.dt_s) > 1e-12 * model.dt_s


def every_tick(
    x: np.ndarray, sigma: np.ndarray, prior_x: np.ndarray, prior_sigma: np.ndarray, innovation_var: np.ndarray
) -> TickEstimate:
    """The estimate of a filter that takes the reading at every tick (synced throughout), (n,) each."""
    return TickEstimate(
        x=x,
        sigma=sigma,
        synced=np.ones(x.shape[0], dtype=bool),
        prior_x=prior_x,
        prior_sigma=prior_sigma,
        innovation_var=innovation_var,
    )


def kf_config(plant: plants.PlantPreset, base: KFConfig = KFConfig()) -> KFConfig:
    """The Kalman baselines' noise model for ``plant``: ``base`` for a plain preset (every existing
    preset: numbers unchanged); for a :class:`~twinbench.system.plants.CalibratedPreset` with process
    noise, Q = its ``[process_noise]`` (q_T, q_Th per control period, used per tick) and no Q_param —
    the calibration's maximum-likelihood noise is that of the model's KF with θ known
    (``studies/calibration.py`` :func:`~twinbench.studies.calibration.kalman_pass`), so adding
    J Σ_θ Jᵀ would count the parameter error twice."""
    if isinstance(plant, plants.CalibratedPreset) and (plant.process_noise_t_c2 > 0 or plant.process_noise_th_c2 > 0):
        return dataclasses.replace(
            base, q_model_t_c2=plant.process_noise_t_c2, q_model_th_c2=plant.process_noise_th_c2, param_noise=False
        )
    return base


def scaled(config: KFConfig, q_scale: float, r_scale: float) -> KFConfig:
    """``config`` with its Q and R scales set (``config`` itself when both are 1: no change at all)."""
    if q_scale == 1.0 and r_scale == 1.0:
        return config
    return dataclasses.replace(config, q_scale=float(q_scale), r_scale=float(r_scale))


def build(
    scenario: Scenario, config: KFConfig = KFConfig(), dt_s: float | None = None, theta_mask: np.ndarray | None = None
) -> LinearModel:
    """The model of the scenario's twin over ``dt_s`` (default: the control period).

    ``theta_mask`` (6,) bool keeps only those parameters in Σ_θ (the UKF drops the ones it
    augments into its state).
    """
    p = scenario.plant
    dt = p.control_period_s if dt_s is None else require_positive("dt_s", dt_s)
    f, b = plants.zoh_matrices(p.twin, dt)
    df, db = discrete_derivatives(p.twin, dt)
    var = (config.param_sigma_scale * p.twin_sigma.as_array()) ** 2
    if theta_mask is not None:
        var = np.where(np.asarray(theta_mask, dtype=bool), var, 0.0)
    q_model = np.diag([config.q_model_t_c2, config.q_model_th_c2])
    r_c2 = scenario.sensor.sigma_c**2
    if config.q_scale != 1.0:  # the defaults leave every number as it was (no multiplication at all)
        var = var * config.q_scale
        q_model = q_model * config.q_scale
    if config.r_scale != 1.0:
        r_c2 = r_c2 * config.r_scale
    tw = p.twin_initial
    p0 = np.diag(np.maximum([tw.t_sigma_c**2, tw.th_sigma_c**2], config.p0_floor_c2))
    return LinearModel(
        dt_s=dt,
        f=f,
        b=b,
        df=df,
        db=db,
        theta_var=var,
        q_model=q_model,
        r_c2=r_c2,
        x0=np.array([tw.t_c, tw.th_c], dtype=float),
        p0=p0,
        t_room_c=float(p.t_room_c),
        param_noise=config.param_noise,
    )
