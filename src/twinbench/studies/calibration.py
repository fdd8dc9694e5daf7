"""Calibrating the two-state incubator model on a recorded run (``twinbench calibrate``).

Model: equations (1)-(2) of :mod:`twinbench.system.plants`, driven by the recorded heater command (held
from one sample to the next, :mod:`twinbench.data.recordings`) and the recorded room temperature (held too),
discretised *exactly* over each actual sample interval Δ_k (zero-order hold)::

    x_{k+1} = x_ss,k + e^{AΔ_k} (x_k − x_ss,k),   x_ss,k = −A⁻¹ B u_k,   u_k = [heater_k, T_room,k]   (C1)
    e^{AΔ} = e^{τΔ} [cosh(ωΔ) I + sinh(ωΔ)/ω (A − τI)],  τ = tr A / 2,  ω² = τ² − det A             (C2)

((C2) is the closed form of a 2×2 exponential; ω² = ((a₀₀ − a₁₁)/2)² + a₀₁a₁₀ > 0 since both
couplings are positive; tested against :func:`twinbench.system.plants.zoh_matrices`.)

Fit: ``scipy.optimize.least_squares`` on r_k = y_k − T_k(θ) (open-loop prediction of the box
reading from the first sample on), over z = (ln C_air, ln G_box, ln C_heater, ln G_heater, Th(0)):
log-parameters keep the four positive. T(0) is the first reading (not fitted); Th(0) is unknown
(no heater sensor) and fitted as a nuisance parameter.

Identifiability: multiplying C_air, G_box, C_heater, G_heater *and* P_on = V·I by one factor leaves
(1)-(2) unchanged (divide both equations by it), so the five cannot be fitted together from
temperatures. P_on is therefore fixed at the upstream V·I (V = 12.15579391 V, I = 1.53551347 A,
:func:`twinbench.system.plants.incubator`) and the four thermal parameters are fitted *conditional on it*;
a relative error ε in P_on scales all four fitted values by (1 + ε). V and I keep the incubator
preset's σ's. Even with P_on fixed, a steady room leaves one direction weakly determined: the
heater → T response b₀/(s² + a₁s + a₀) pins three combinations, and only the room → T response
(zero at −G_heater/C_heater) and the initial transient tell how the fast mode splits between air and
heater. On the 2023 run (room 21.8–22.9 °C) the fit (C_air ≈ 103, G_heater ≈ 0.51) and upstream's
2023-06-05 values (C_air 267.6, G_heater 1.67) have nearly the same heater response (poles
−0.0114/−0.00083 vs −0.0126/−0.00087 s⁻¹, gain 32.2 vs 32.4 °C) — hence correlations ≈ 0.99 and
σ's of 10–25 % for C_air, C_heater, G_heater. A synthetic run with room swings of ±3 °C identifies all
four to < 1 % (tests/test_calibration.py).

Th(0): fixing Th(0) = T(0) on the 2023 run drives the fit to a degenerate one-state model
(C_heater → 0.009 J/K, residual 0.41 °C); fitting it gives Th(0) ≈ 29 °C for T(0) = 23.7 °C (the
box starts 1.6 °C above the room, so the heater was warm) and a residual of 0.32 °C.

Uncertainty: cov(z) = s² (JᵀJ)⁻¹ with J the central-difference Jacobian of r at the optimum and
s² = Σr²/(n − p); σ(θ_i) = θ_i σ(ln θ_i) (first order). The residuals are autocorrelated (model
error, 0.0625 °C quantisation), so these σ's are the textbook lower bound, not a coverage guarantee.

Prediction errors (:func:`prediction_errors`): h-step-ahead prediction of the box reading from the
state estimate at sample k of a Kalman filter with the calibrated model (the prediction-error
method's predictor; R = σ_reading² of the averaged DS18S20 pair, Q = :data:`OBSERVER_Q_C2`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
from numba import njit
from scipy.optimize import least_squares

from twinbench.system import plants
from twinbench.core.arith import expm2, incubator_ab
from twinbench.data.recordings import Recording
from twinbench.core.errors import TwinbenchError
from twinbench.system.plants import IncubatorParams, ParamUncertainty, PlantPreset
from twinbench.system.sensors import AveragedSensor

FITTED = ("c_air_j_per_k", "g_box_w_per_k", "c_heater_j_per_k", "g_heater_w_per_k")
"""The fitted parameters (PARAM_NAMES order); V and I are fixed (see the module docstring)."""
Z_NAMES = (*FITTED, "th0_c")
OBSERVER_Q_C2 = (0.01**2, 0.01**2)
"""Process noise of the prediction-error observer on (T, Th), °C² per sample: the Kalman baselines'
default Q_model (``baselines/model.py``, ``KFConfig``), not tuned here."""
OBSERVER_TH_SIGMA0_C = 5.0
"""Initial σ of the observer's Th (unknown at the first sample), °C; a choice: wide."""


@njit(cache=True, error_model="numpy")
def discretise(params: np.ndarray, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd) of (C1)-(C2) for every interval: params (5,) = (C_air, G_box, C_heater, G_heater,
    P_on), dt (n,) -> Ad (n, 2, 2), Bd (n, 2, 2) with columns [heater, T_room].

    A, B: :func:`twinbench.core.arith.incubator_ab`; e^{AΔ}: :func:`twinbench.core.arith.expm2` (C2)."""
    a00, a01, a10, a11, b01, b10 = incubator_ab(params[0], params[1], params[2], params[3], params[4])
    b00 = 0.0
    b11 = 0.0
    det = a00 * a11 - a01 * a10
    # A^{-1}
    i00 = a11 / det
    i01 = -a01 / det
    i10 = -a10 / det
    i11 = a00 / det
    n = dt.shape[0]
    ad = np.empty((n, 2, 2))
    bd = np.empty((n, 2, 2))
    for k in range(n):
        e00, e01, e10, e11 = expm2(a00, a01, a10, a11, dt[k])
        ad[k, 0, 0] = e00
        ad[k, 0, 1] = e01
        ad[k, 1, 0] = e10
        ad[k, 1, 1] = e11
        # Bd = A^{-1} (e^{AΔ} - I) B
        m00 = i00 * (e00 - 1.0) + i01 * e10
        m01 = i00 * e01 + i01 * (e11 - 1.0)
        m10 = i10 * (e00 - 1.0) + i11 * e10
        m11 = i10 * e01 + i11 * (e11 - 1.0)
        bd[k, 0, 0] = m00 * b00 + m01 * b10
        bd[k, 0, 1] = m00 * b01 + m01 * b11
        bd[k, 1, 0] = m10 * b00 + m11 * b10
        bd[k, 1, 1] = m10 * b01 + m11 * b11
    return ad, bd


@njit(cache=True, error_model="numpy")
def simulate(ad: np.ndarray, bd: np.ndarray, x0: np.ndarray, heater: np.ndarray, room: np.ndarray) -> np.ndarray:
    """Open-loop states at every sample: x (n, 2), x[0] = x0, x[k+1] = Ad_k x_k + Bd_k u_k."""
    n = heater.shape[0]
    x = np.empty((n, 2))
    x[0, 0] = x0[0]
    x[0, 1] = x0[1]
    for k in range(n - 1):
        h = heater[k]
        r = room[k]
        x[k + 1, 0] = ad[k, 0, 0] * x[k, 0] + ad[k, 0, 1] * x[k, 1] + bd[k, 0, 0] * h + bd[k, 0, 1] * r
        x[k + 1, 1] = ad[k, 1, 0] * x[k, 0] + ad[k, 1, 1] * x[k, 1] + bd[k, 1, 0] * h + bd[k, 1, 1] * r
    return x


@njit(cache=True, error_model="numpy")
def observer(
    ad: np.ndarray, bd: np.ndarray, x0: np.ndarray, p0: np.ndarray, heater: np.ndarray, room: np.ndarray,
    y: np.ndarray, r_c2: float, q_t: float, q_th: float,
) -> np.ndarray:
    """Kalman-filter posterior means (n, 2) with H = [1, 0]: predict with (C1), update with y_k."""
    n = y.shape[0]
    out = np.empty((n, 2))
    x = x0.copy()
    p = p0.copy()
    for k in range(n):
        if k > 0:
            j = k - 1
            h = heater[j]
            rr = room[j]
            x0n = ad[j, 0, 0] * x[0] + ad[j, 0, 1] * x[1] + bd[j, 0, 0] * h + bd[j, 0, 1] * rr
            x1n = ad[j, 1, 0] * x[0] + ad[j, 1, 1] * x[1] + bd[j, 1, 0] * h + bd[j, 1, 1] * rr
            x[0] = x0n
            x[1] = x1n
            p = ad[j] @ p @ ad[j].T
            p[0, 0] += q_t
            p[1, 1] += q_th
        s = p[0, 0] + r_c2
        k0 = p[0, 0] / s
        k1 = p[1, 0] / s
        nu = y[k] - x[0]
        x[0] += k0 * nu
        x[1] += k1 * nu
        # Joseph form with H = [1, 0]
        ikh = np.eye(2)
        ikh[0, 0] -= k0
        ikh[1, 0] -= k1
        kk = np.array([[k0 * k0, k0 * k1], [k1 * k0, k1 * k1]])
        p = ikh @ p @ ikh.T + r_c2 * kk
        out[k, 0] = x[0]
        out[k, 1] = x[1]
    return out


@njit(cache=True, error_model="numpy")
def ahead_errors(
    ad: np.ndarray, bd: np.ndarray, xpost: np.ndarray, heater: np.ndarray, room: np.ndarray, y: np.ndarray, h: int
) -> np.ndarray:
    """e_k = y_{k+h} − T̂_{k+h|k}, predicting h samples on from the posterior at k (NaN past the end)."""
    n = y.shape[0]
    e = np.full(n, np.nan)
    for k in range(n - h):
        t = xpost[k, 0]
        th = xpost[k, 1]
        for j in range(k, k + h):
            u0 = heater[j]
            u1 = room[j]
            tn = ad[j, 0, 0] * t + ad[j, 0, 1] * th + bd[j, 0, 0] * u0 + bd[j, 0, 1] * u1
            th = ad[j, 1, 0] * t + ad[j, 1, 1] * th + bd[j, 1, 0] * u0 + bd[j, 1, 1] * u1
            t = tn
        e[k] = y[k + h] - t
    return e


def model_vector(p: IncubatorParams) -> np.ndarray:
    """(C_air, G_box, C_heater, G_heater, P_on) of a parameter set, shape (5,)."""
    return np.array([p.c_air_j_per_k, p.g_box_w_per_k, p.c_heater_j_per_k, p.g_heater_w_per_k, p.heater_power_w])


def open_loop(rec: Recording, p: IncubatorParams, th0_c: float | None = None) -> np.ndarray:
    """Open-loop (T, Th) at every sample from T(0) = first reading, Th(0) = ``th0_c`` (default T(0))."""
    ad, bd = discretise(model_vector(p), rec.intervals_s)
    t0 = float(rec.box_c[0])
    return simulate(ad, bd, np.array([t0, t0 if th0_c is None else th0_c]), rec.heater.astype(np.float64), rec.room_c)


@dataclass(frozen=True)
class Calibration:
    """A fit: the parameters, their σ's and correlations, and the fit statistics."""

    recording: str
    params: IncubatorParams
    sigma: ParamUncertainty
    th0_c: float
    th0_sigma_c: float
    correlation: np.ndarray
    """Correlations of (ln C_air, ln G_box, ln C_heater, ln G_heater, Th(0)), (5, 5)."""
    residual_rms_c: float
    n_samples: int
    n_fitted: int
    start: IncubatorParams
    nfev: int
    converged: bool
    """False: least_squares stopped at its evaluation limit (typically a flat valley: see the σ's)."""

    def fitted_value(self, name: str) -> float:
        return float(getattr(self.params, name))

    def fitted_sigma(self, name: str) -> float:
        return float(getattr(self.sigma, name))


def _params_from_z(z: np.ndarray, base: IncubatorParams) -> IncubatorParams:
    return replace(base, **{n: float(math.exp(v)) for n, v in zip(FITTED, z[:4])})


def _residual_fn(rec: Recording, base: IncubatorParams):  # type: ignore[no-untyped-def]
    dt = rec.intervals_s
    heater = rec.heater.astype(np.float64)
    room = np.ascontiguousarray(rec.room_c, dtype=np.float64)
    y = np.ascontiguousarray(rec.box_c, dtype=np.float64)
    p_on = base.heater_power_w

    def residual(z: np.ndarray) -> np.ndarray:
        theta = np.array([math.exp(z[0]), math.exp(z[1]), math.exp(z[2]), math.exp(z[3]), p_on])
        ad, bd = discretise(theta, dt)
        x = simulate(ad, bd, np.array([y[0], z[4]]), heater, room)
        return y - x[:, 0]

    return residual


def _central_jacobian(f, z: np.ndarray, rel: float = 1e-5) -> np.ndarray:  # type: ignore[no-untyped-def]
    cols = []
    for i in range(z.size):
        h = rel * max(1.0, abs(z[i]))
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        cols.append((f(zp) - f(zm)) / (2 * h))
    return np.stack(cols, axis=1)


def calibrate(rec: Recording, start: IncubatorParams | None = None) -> Calibration:
    """Fit C_air, G_box, C_heater, G_heater and Th(0) to ``rec`` (see the module docstring).

    Starts from ``start`` (default: the 'incubator' preset, :func:`twinbench.system.plants.incubator`);
    V and I stay at the start values.
    """
    base = plants.incubator().twin if start is None else start
    n = rec.n_samples
    p = len(Z_NAMES)
    if n <= p + 1:
        raise TwinbenchError(f"{rec.source}: {n} samples are too few to fit {p} parameters")
    f = _residual_fn(rec, base)
    z0 = np.array([math.log(getattr(base, k)) for k in FITTED] + [float(rec.box_c[0])])
    with np.errstate(all="ignore"):  # a recording that cannot identify the model is reported below, once
        sol = least_squares(f, z0, method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
        z = sol.x
        if not np.all(np.isfinite(z)):
            raise TwinbenchError(f"{rec.source}: calibration failed ({sol.message})")
        r = f(z)
        s2 = float(r @ r) / (n - p)
        jac = _central_jacobian(f, z)
        jtj = jac.T @ jac
        try:
            cov = s2 * np.linalg.inv(jtj)
        except np.linalg.LinAlgError:
            raise TwinbenchError(f"{rec.source}: the parameters are not identifiable from this recording (JᵀJ singular)") from None
        sd = np.sqrt(np.diag(cov))
        corr = cov / np.outer(sd, sd)
    if not (np.all(np.isfinite(cov)) and np.all(np.isfinite(corr)) and np.all(sd > 0)):
        raise TwinbenchError(
            f"{rec.source}: the parameters are not identifiable from this recording (their covariance is not "
            "finite: does the heater switch and the temperature move?)"
        )
    start_sigma = plants.incubator().twin_sigma
    try:
        fitted = _params_from_z(z, base)
        sig = {k: float(getattr(fitted, k)) * float(sd[i]) for i, k in enumerate(FITTED)}
        sigma = ParamUncertainty(
            **sig, v_heater_v=start_sigma.v_heater_v * base.v_heater_v / plants.incubator().twin.v_heater_v,
            i_heater_a=start_sigma.i_heater_a * base.i_heater_a / plants.incubator().twin.i_heater_a,
        )
    except (TwinbenchError, OverflowError) as exc:
        raise TwinbenchError(f"{rec.source}: the parameters are not identifiable from this recording ({exc})") from None
    return Calibration(
        recording=rec.name, params=fitted, sigma=sigma, th0_c=float(z[4]), th0_sigma_c=float(sd[4]),
        correlation=corr, residual_rms_c=float(math.sqrt(float(r @ r) / n)), n_samples=n, n_fitted=p,
        start=base, nfev=int(sol.nfev), converged=bool(sol.success),
    )


def calibrated_preset(cal: Calibration, source: str) -> PlantPreset:
    """A preset for experiments: truth = twin = the fitted values, twin_sigma = the fitted σ's.

    truth = fitted too: the best available estimate of the real plant (experiments then measure
    how the approaches cope with the *stated* uncertainty, not with a known model error). Everything
    else (T_room, initial states, solver step, duration, control period, band 35–40 °C) is the
    'incubator' preset's (:func:`twinbench.system.plants.incubator`).
    """
    inc = plants.incubator()
    return replace(
        inc,
        name=f"calibrated-{cal.recording}",
        source=source,
        truth=cal.params,
        twin=cal.params,
        twin_sigma=cal.sigma,
    )


def table(cal: Calibration) -> str:
    """Text table: each parameter ± σ (and relative σ), start value, then the correlation matrix."""
    lines = [f"calibrated on {cal.recording}: {cal.n_samples} samples, {cal.n_fitted} fitted, "
             f"residual RMS {cal.residual_rms_c:.4f} °C, {cal.nfev} evaluations"
             + ("" if cal.converged else " — WARNING: stopped at the evaluation limit, not converged"),
             f"{'parameter':<18} {'value':>14} {'± σ':>12} {'σ/value':>9} {'start':>14}"]
    for f in fields(IncubatorParams):
        v = float(getattr(cal.params, f.name))
        s = float(getattr(cal.sigma, f.name))
        tag = "" if f.name in FITTED else "  (fixed)"
        lines.append(f"{f.name:<18} {v:>14.6g} {s:>12.3g} {s / v:>9.2%} {float(getattr(cal.start, f.name)):>14.6g}{tag}")
    lines.append(f"{'th0_c':<18} {cal.th0_c:>14.6g} {cal.th0_sigma_c:>12.3g} {'':>9} {'':>14}  (nuisance: Th at the first sample)")
    short = ("C_air", "G_box", "C_heater", "G_heater", "Th0")
    lines.append("correlations (of ln C_air, ln G_box, ln C_heater, ln G_heater, Th0):")
    lines.append(" " * 10 + "".join(f"{s:>10}" for s in short))
    for i, s in enumerate(short):
        lines.append(f"{s:<10}" + "".join(f"{cal.correlation[i, j]:>10.3f}" for j in range(len(short))))
    return "\n".join(lines)


@dataclass(frozen=True)
class PredictionErrors:
    """RMSE (and mean error) of h-step-ahead predictions of the box reading, per horizon."""

    recording: str
    horizon_steps: tuple[int, ...]
    rmse_c: tuple[float, ...]
    bias_c: tuple[float, ...]
    n_predictions: tuple[int, ...]
    excluded_windows_s: tuple[tuple[float, float], ...]


def prediction_errors(
    rec: Recording,
    params: IncubatorParams,
    horizon_steps: int | tuple[int, ...] = (1, 100),
    exclude_s: tuple[tuple[float, float], ...] = (),
    margin_s: float = 60.0,
    burn_in: int = 20,
    sensor: AveragedSensor = AveragedSensor(),
) -> PredictionErrors:
    """h-step-ahead prediction errors of the model ``params`` on ``rec``.

    The samples outside the ``exclude_s`` intervals (lid open), each widened by ``margin_s`` after
    its end, form segments. On each segment the observer starts afresh (T = first reading ± σ_reading,
    Th = T ± :data:`OBSERVER_TH_SIGMA0_C`), so what happened inside an excluded window does not leak
    into the numbers. From every sample k of a segment after the first ``burn_in`` (default 20: one
    minute to settle the unknown Th), the observer's posterior (T, Th) is propagated h samples with the
    recorded inputs and actual intervals and compared with the reading y_{k+h}, when k+h is in the same
    segment. Returns RMSE and mean error (°C) per horizon.
    """
    hs = (horizon_steps,) if isinstance(horizon_steps, int) else tuple(horizon_steps)
    for h in hs:
        if int(h) != h or h < 1:
            raise TwinbenchError(f"horizon must be a whole number of samples >= 1, got {h!r}")
    ad, bd = discretise(model_vector(params), rec.intervals_s)
    y = np.ascontiguousarray(rec.box_c, dtype=np.float64)
    heater = rec.heater.astype(np.float64)
    room = np.ascontiguousarray(rec.room_c, dtype=np.float64)
    t = rec.time_s
    keep = np.ones(t.shape, dtype=bool)
    for lo, hi in exclude_s:
        keep &= ~((t >= lo) & (t <= hi + margin_s))
    edges = np.flatnonzero(np.diff(np.r_[0, keep.astype(np.int8), 0]))
    errors: dict[int, list[np.ndarray]] = {int(h): [] for h in hs}
    for i0, i1 in zip(edges[::2], edges[1::2]):
        seg = slice(int(i0), int(i1))
        ys = y[seg]
        if ys.size <= burn_in:
            continue
        p0 = np.diag([sensor.sigma_c**2, OBSERVER_TH_SIGMA0_C**2])
        a_s, b_s = ad[seg], bd[seg]
        xpost = observer(a_s, b_s, np.array([ys[0], ys[0]]), p0, heater[seg], room[seg], ys, sensor.sigma_c**2,
                         *OBSERVER_Q_C2)
        for h in errors:
            e = ahead_errors(a_s, b_s, xpost, heater[seg], room[seg], ys, h)[burn_in:]
            errors[h].append(e[np.isfinite(e)])
    rmse, bias, count = [], [], []
    for h in errors:
        sel = np.concatenate(errors[h]) if errors[h] else np.empty(0)
        count.append(int(sel.size))
        rmse.append(float(np.sqrt(np.mean(sel**2))) if sel.size else float("nan"))
        bias.append(float(np.mean(sel)) if sel.size else float("nan"))
    return PredictionErrors(rec.name, tuple(errors), tuple(rmse), tuple(bias), tuple(count), tuple(exclude_s))


def persistence_errors(rec: Recording, horizon_steps: int, exclude_s: tuple[tuple[float, float], ...] = (),
                       margin_s: float = 60.0) -> float:
    """RMSE of the naive forecast y_{k+h} ≈ y_k on the same kept samples (a reference for the model's)."""
    t = rec.time_s
    keep = np.ones(t.shape, dtype=bool)
    for lo, hi in exclude_s:
        keep &= ~((t >= lo) & (t <= hi + margin_s))
    h = int(horizon_steps)
    ok = keep[:-h] & keep[h:]
    # both ends kept and nothing excluded in between
    bad = np.cumsum(~keep)
    ok &= (bad[h:] - bad[:-h]) == 0
    d = rec.box_c[h:][ok] - rec.box_c[:-h][ok]
    return float(np.sqrt(np.mean(d**2))) if d.size else float("nan")


def simulate_recording(
    template: Recording, params: IncubatorParams, th0_c: float, noise_c: float, seed: int, name: str = "synthetic"
) -> Recording:
    """A synthetic recording with ``template``'s times and inputs: exact ZOH truth + N(0, noise²) readings.

    Uses :func:`twinbench.system.plants.zoh_matrices` (``control.c2d``) for the truth, independently of (C2).
    """
    rng = np.random.default_rng(seed)
    x = np.array([float(template.box_c[0]), th0_c])
    out = np.empty(template.n_samples)
    out[0] = x[0]
    cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    for k, d in enumerate(template.intervals_s.tolist()):
        if d not in cache:
            cache[d] = plants.zoh_matrices(params, d)
        ad, bd = cache[d]
        x = ad @ x + bd @ np.array([float(template.heater[k]), float(template.room_c[k])])
        out[k + 1] = x[0]
    y = out + rng.normal(0.0, noise_c, out.shape)
    y[0] = template.box_c[0]
    return replace(template, name=name, box_c=y)
