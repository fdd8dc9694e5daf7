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

The well-posed fit (:func:`calibrate_ml`, ``calibrate --method kalman``): on the 2020 recordings the
open-loop fit above degenerates (C_heater → 0, Th(0) of hundreds of °C, residual 1.0 °C from either
start preset): the heater state absorbs what the two-state model cannot explain. Maximizing instead
the likelihood of the model's Kalman filter (the prediction-error method), with the process noise
fitted alongside, within physical bounds (:func:`physical_bounds`) and with Th(0) estimated by the
filter, gives a physical point with no bound active (:func:`twinbench.system.plants.incubator_2020_calibrated`).

Prediction errors (:func:`prediction_errors`): h-step-ahead prediction of the box reading from the
state estimate at sample k of a Kalman filter with the calibrated model (the prediction-error
method's predictor; R = σ_reading² of the averaged DS18S20 pair, Q = :data:`OBSERVER_Q_C2`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.optimize import least_squares

from twinbench.core.arith import expm2, incubator_ab
from twinbench.core.errors import TwinbenchError
from twinbench.data.recordings import Recording
from twinbench.system import plants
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


class Series(NamedTuple):
    """A recording as the calibration kernels read it (float64, contiguous): the sample intervals
    dt (n − 1,), s, and per sample the heater command, the room temperature and the box reading y, °C."""

    dt: np.ndarray
    heater: np.ndarray
    room: np.ndarray
    y: np.ndarray


def series(rec: Recording) -> Series:
    """``rec``'s intervals, inputs and box readings as :class:`Series`."""
    return Series(
        np.ascontiguousarray(rec.intervals_s),
        rec.heater.astype(np.float64),
        np.ascontiguousarray(rec.room_c, dtype=np.float64),
        np.ascontiguousarray(rec.box_c, dtype=np.float64),
    )


class FilterNoise(NamedTuple):
    """The noise of :func:`kalman_pass`: R (°C²) and Q = diag(q_t, q_th) (°C²) per ``period_s``."""

    r_c2: float
    q_t: float
    q_th: float
    period_s: float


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


def observer(
    ad: np.ndarray,
    bd: np.ndarray,
    x0: np.ndarray,
    p0: np.ndarray,
    heater: np.ndarray,
    room: np.ndarray,
    y: np.ndarray,
    r_c2: float,
    q_t: float,
    q_th: float,
) -> np.ndarray:
    """Kalman-filter posterior means (n, 2) with H = [1, 0]: predict with (C1), Q = diag(q_t, q_th)
    per sample, update with y_k. The filter of :func:`kalman_pass` with every interval scaled to one
    period (Q·1.0 = Q exactly, so the same numbers as a filter written for a constant Q)."""
    n = y.shape[0]
    out_x = np.empty((n, 2))
    out_p = np.empty((n, 2, 2))
    data = Series(np.ones(max(n - 1, 0)), heater, room, y)
    kalman_pass(ad, bd, x0, p0, data, FilterNoise(r_c2, q_t, q_th, 1.0), out_x, out_p)
    return out_x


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


def _fitted_sigma(fitted: IncubatorParams, sd: np.ndarray, base: IncubatorParams) -> ParamUncertainty:
    """σ's of a fit: σ(θ_i) = θ_i σ(ln θ_i) of the four fitted (``sd`` their log-space σ's, FITTED
    order); V and I the 'incubator' preset's σ's scaled to ``base``'s V and I."""
    inc = plants.incubator()
    return ParamUncertainty(
        **{k: float(getattr(fitted, k)) * float(sd[i]) for i, k in enumerate(FITTED)},
        v_heater_v=inc.twin_sigma.v_heater_v * base.v_heater_v / inc.twin.v_heater_v,
        i_heater_a=inc.twin_sigma.i_heater_a * base.i_heater_a / inc.twin.i_heater_a,
    )


def _residual_fn(rec: Recording, base: IncubatorParams):  # type: ignore[no-untyped-def]
    dt, heater, room, y = series(rec)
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


def check_identifiable(recs: tuple[Recording, ...]) -> None:
    """Refuse (one line naming the file) recordings no calibration method can identify the model
    from — checked up front by every method (:func:`calibrate`, :func:`calibrate_joint`,
    :func:`calibrate_ml`), so none returns confident σ's on them: a heater that never switches
    (C_heater and G_heater act only through the switching: a constant recording, a sawtooth with
    the heater held), or a box temperature that never changes; and the same recording given twice
    (same samples: it would shrink every σ by √2 without adding information)."""
    seen: dict[bytes, Recording] = {}
    for rec in recs:
        heater = np.asarray(rec.heater, dtype=bool)
        if heater.size and (heater.all() or not heater.any()):
            state = "on" if heater.all() else "off"
            raise TwinbenchError(
                f"{rec.source}: the parameters are not identifiable from this recording (the heater is {state} "
                "throughout; the heater's C and G act only through its switching)"
            )
        box = np.asarray(rec.box_c, dtype=float)
        if box.size and float(np.nanmax(box) - np.nanmin(box)) == 0.0:
            raise TwinbenchError(
                f"{rec.source}: the parameters are not identifiable from this recording (the box temperature is constant)"
            )
        key = hashlib.sha256(np.ascontiguousarray(rec.time_s).tobytes() + box.tobytes()).digest()
        if key in seen:
            raise TwinbenchError(
                f"{rec.source}: the same recording as {seen[key].source} (the same samples); give each recording once"
            )
        seen[key] = rec


def calibrate(rec: Recording, start: IncubatorParams | None = None) -> Calibration:
    """Fit C_air, G_box, C_heater, G_heater and Th(0) to ``rec`` (see the module docstring).

    Starts from ``start`` (default: the 'incubator' preset, :func:`twinbench.system.plants.incubator`);
    V and I stay at the start values.
    """
    check_identifiable((rec,))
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
            raise TwinbenchError(
                f"{rec.source}: the parameters are not identifiable from this recording (JᵀJ singular)"
            ) from None
        sd = np.sqrt(np.diag(cov))
        corr = cov / np.outer(sd, sd)
    if not (np.all(np.isfinite(cov)) and np.all(np.isfinite(corr)) and np.all(sd > 0)):
        raise TwinbenchError(
            f"{rec.source}: the parameters are not identifiable from this recording (their covariance is not "
            "finite: does the heater switch and the temperature move?)"
        )
    try:
        fitted = _params_from_z(z, base)
        sigma = _fitted_sigma(fitted, sd, base)
    except (TwinbenchError, OverflowError) as exc:
        raise TwinbenchError(f"{rec.source}: the parameters are not identifiable from this recording ({exc})") from None
    return Calibration(
        recording=rec.name,
        params=fitted,
        sigma=sigma,
        th0_c=float(z[4]),
        th0_sigma_c=float(sd[4]),
        correlation=corr,
        residual_rms_c=float(math.sqrt(float(r @ r) / n)),
        n_samples=n,
        n_fitted=p,
        start=base,
        nfev=int(sol.nfev),
        converged=bool(sol.success),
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
    lines = [
        f"calibrated on {cal.recording}: {cal.n_samples} samples, {cal.n_fitted} fitted, "
        f"residual RMS {cal.residual_rms_c:.4f} °C, {cal.nfev} evaluations"
        + ("" if cal.converged else " — WARNING: stopped at the evaluation limit, not converged"),
        f"{'parameter':<18} {'value':>14} {'± σ':>12} {'σ/value':>9} {'start':>14}",
    ]
    for f in fields(IncubatorParams):
        v = float(getattr(cal.params, f.name))
        s = float(getattr(cal.sigma, f.name))
        tag = "" if f.name in FITTED else "  (fixed)"
        lines.append(
            f"{f.name:<18} {v:>14.6g} {s:>12.3g} {s / v:>9.2%} {float(getattr(cal.start, f.name)):>14.6g}{tag}"
        )
    lines.append(
        f"{'th0_c':<18} {cal.th0_c:>14.6g} {cal.th0_sigma_c:>12.3g} {'':>9} {'':>14}  (nuisance: Th at the first sample)"
    )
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
    _, heater, room, y = series(rec)
    keep = _outside(rec.time_s, exclude_s, margin_s)
    edges = np.flatnonzero(np.diff(np.r_[0, keep.astype(np.int8), 0]))
    errors: dict[int, list[np.ndarray]] = {int(h): [] for h in hs}
    for i0, i1 in zip(edges[::2], edges[1::2]):
        seg = slice(int(i0), int(i1))
        ys = y[seg]
        if ys.size <= burn_in:
            continue
        p0 = np.diag([sensor.sigma_c**2, OBSERVER_TH_SIGMA0_C**2])
        a_s, b_s = ad[seg], bd[seg]
        xpost = observer(
            a_s, b_s, np.array([ys[0], ys[0]]), p0, heater[seg], room[seg], ys, sensor.sigma_c**2, *OBSERVER_Q_C2
        )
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


def _outside(t: np.ndarray, exclude_s: tuple[tuple[float, float], ...], margin_s: float) -> np.ndarray:
    """Which sample times ``t`` lie outside every [lo, hi + ``margin_s``] of ``exclude_s``."""
    keep = np.ones(t.shape, dtype=bool)
    for lo, hi in exclude_s:
        keep &= ~((t >= lo) & (t <= hi + margin_s))
    return keep


def persistence_errors(
    rec: Recording, horizon_steps: int, exclude_s: tuple[tuple[float, float], ...] = (), margin_s: float = 60.0
) -> float:
    """RMSE of the naive forecast y_{k+h} ≈ y_k on the same kept samples (a reference for the model's)."""
    keep = _outside(rec.time_s, exclude_s, margin_s)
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


# --- joint fit, process noise, predictive coverage (issue 15 item 2) ------------------------------

PROCESS_NOISE_PERIOD_S = 3.0
"""Process noise is stated per this period (the incubator's control period, ``incubator`` preset) and
scaled with each actual interval (white noise: variance ∝ time)."""


@dataclass(frozen=True)
class JointCalibration:
    """A fit of one parameter set to several recordings (one nuisance Th(0) each), with the
    parameter covariance and, once estimated, the model's process noise."""

    recordings: tuple[str, ...]
    params: IncubatorParams
    sigma: ParamUncertainty
    correlation: np.ndarray
    """Correlations of (ln C_air, ln G_box, ln C_heater, ln G_heater), (4, 4) (ln σ ≈ relative σ)."""
    th0_c: tuple[float, ...]
    residual_rms_c: float
    n_samples: int
    converged: bool


def calibrate_joint(recs: tuple[Recording, ...], start: IncubatorParams | None = None) -> JointCalibration:
    """Fit C_air, G_box, C_heater, G_heater to all of ``recs`` at once (open-loop residuals of each,
    concatenated; one Th(0) per recording), as :func:`calibrate` does for one; P_on fixed.

    cov(z) = s² (JᵀJ)⁻¹ over z = (ln θ, Th0_1, ..., Th0_m); σ(θ_i) = θ_i σ(ln θ_i)."""
    if not recs:
        raise TwinbenchError("calibrate: no recording given")
    check_identifiable(recs)
    base = plants.incubator().twin if start is None else start
    fns = [_residual_fn(r, base) for r in recs]
    m = len(recs)
    n = sum(r.n_samples for r in recs)
    p = 4 + m
    if n <= p + 1:
        raise TwinbenchError(f"{recs[0].source}: {n} samples are too few to fit {p} parameters")

    def f(z: np.ndarray) -> np.ndarray:
        return np.concatenate([fn(np.r_[z[:4], z[4 + i]]) for i, fn in enumerate(fns)])

    z0 = np.array([math.log(getattr(base, k)) for k in FITTED] + [float(r.box_c[0]) for r in recs])
    with np.errstate(all="ignore"):
        sol = least_squares(f, z0, method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
        z = sol.x
        r = f(z)
        s2 = float(r @ r) / (n - p)
        jac = _central_jacobian(f, z)
        try:
            cov = s2 * np.linalg.inv(jac.T @ jac)
        except np.linalg.LinAlgError:
            raise TwinbenchError(
                f"{', '.join(x.name for x in recs)}: the parameters are not identifiable (JᵀJ singular)"
            ) from None
    sd = np.sqrt(np.diag(cov))
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(cov)) and np.all(sd > 0)):
        raise TwinbenchError(
            f"{', '.join(x.name for x in recs)}: the parameters are not identifiable from these recordings"
        )
    fitted = _params_from_z(z, base)
    sigma = _fitted_sigma(fitted, sd, base)
    c4 = cov[:4, :4] / np.outer(sd[:4], sd[:4])
    return JointCalibration(
        tuple(x.name for x in recs),
        fitted,
        sigma,
        c4,
        tuple(float(v) for v in z[4:]),
        float(math.sqrt(float(r @ r) / n)),
        n,
        bool(sol.success),
    )


@njit(cache=True, error_model="numpy")
def kalman_pass(
    ad: np.ndarray,
    bd: np.ndarray,
    x0: np.ndarray,
    p0: np.ndarray,
    data: Series,
    noise: FilterNoise,
    out_x: np.ndarray,
    out_p: np.ndarray,
) -> float:
    """The observer's Kalman filter over ``data`` with Q = diag(q_t, q_th)·Δ/period: posterior means
    (n, 2) and covariances (n, 2, 2) into out_x / out_p; returns the innovations' Gaussian
    log-likelihood −½ Σ (ln 2πS_k + ν_k²/S_k)."""
    dt, heater, room, y = data.dt, data.heater, data.room, data.y
    r_c2, q_t, q_th, period_s = noise.r_c2, noise.q_t, noise.q_th, noise.period_s
    n = y.shape[0]
    x = x0.copy()
    p = p0.copy()
    ll = 0.0
    for k in range(n):
        if k > 0:
            j = k - 1
            x0n = ad[j, 0, 0] * x[0] + ad[j, 0, 1] * x[1] + bd[j, 0, 0] * heater[j] + bd[j, 0, 1] * room[j]
            x1n = ad[j, 1, 0] * x[0] + ad[j, 1, 1] * x[1] + bd[j, 1, 0] * heater[j] + bd[j, 1, 1] * room[j]
            x[0] = x0n
            x[1] = x1n
            p = ad[j] @ p @ ad[j].T
            sc = dt[j] / period_s
            p[0, 0] += q_t * sc
            p[1, 1] += q_th * sc
        s = p[0, 0] + r_c2
        nu = y[k] - x[0]
        ll -= 0.5 * (math.log(2.0 * math.pi * s) + nu * nu / s)
        k0 = p[0, 0] / s
        k1 = p[1, 0] / s
        x[0] += k0 * nu
        x[1] += k1 * nu
        ikh = np.eye(2)
        ikh[0, 0] -= k0
        ikh[1, 0] -= k1
        kk = np.array([[k0 * k0, k0 * k1], [k1 * k0, k1 * k1]])
        p = ikh @ p @ ikh.T + r_c2 * kk
        out_x[k, 0] = x[0]
        out_x[k, 1] = x[1]
        out_p[k] = p
    return ll


class ProcessNoise(NamedTuple):
    """Maximum-likelihood noise of the calibrated model's Kalman filter on the fitting recordings."""

    q_t_c2: float
    """Process noise on T, °C² per :data:`PROCESS_NOISE_PERIOD_S`."""
    q_th_c2: float
    r_c2: float
    """Measurement noise of the recorded box reading, °C² (fitted too: the readings are averaged
    and quantised to 0.0625 °C, not the averaged sensor model's uniform ±0.5 °C errors)."""
    log_likelihood: float


def _pass(
    rec: Recording, params: IncubatorParams, th0_c: float, r_c2: float, q_t: float, q_th: float
) -> tuple[float, np.ndarray, np.ndarray]:
    ad, bd = discretise(model_vector(params), rec.intervals_s)
    data = series(rec)
    xs, ps = np.empty((rec.n_samples, 2)), np.empty((rec.n_samples, 2, 2))
    x0 = np.array([data.y[0], th0_c])
    p0 = np.diag([r_c2, OBSERVER_TH_SIGMA0_C**2])
    ll = kalman_pass(ad, bd, x0, p0, data, FilterNoise(r_c2, q_t, q_th, PROCESS_NOISE_PERIOD_S), xs, ps)
    return ll, xs, ps


def process_noise(recs: tuple[Recording, ...], params: IncubatorParams, th0_c: tuple[float, ...]) -> ProcessNoise:
    """Maximum likelihood of (q_T, q_Th, R) for the Kalman filter of the model ``params`` over ``recs``
    jointly (each from its fitted Th(0)); Nelder–Mead on the logarithms (scipy)."""
    from scipy.optimize import minimize

    def nll(w: np.ndarray) -> float:
        q_t, q_th, r = (math.exp(v) for v in w)
        return -sum(_pass(rec, params, th, r, q_t, q_th)[0] for rec, th in zip(recs, th0_c))

    w0 = np.log([1e-4, 1e-4, 0.01])
    sol = minimize(nll, w0, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-3, "maxiter": 400})
    q_t, q_th, r = (float(math.exp(v)) for v in sol.x)
    return ProcessNoise(q_t, q_th, r, float(-sol.fun))


class Coverage(NamedTuple):
    """Fraction of readings inside the ±2σ band of the h-step-ahead prediction, per horizon."""

    recording: str
    horizon_steps: tuple[int, ...]
    twin: tuple[float, ...]
    """The twin: state, parameter covariance Σ_θ (first order) and process noise."""
    kf: tuple[float, ...]
    """The Kalman filter of the calibrated model: state and process noise only (θ known)."""
    n: tuple[int, ...]


def coverage(
    rec: Recording,
    params: IncubatorParams,
    param_cov4: np.ndarray,
    noise: ProcessNoise,
    horizon_steps: tuple[int, ...] = (1, 10, 100),
    exclude_s: tuple[tuple[float, float], ...] = (),
    margin_s: float = 60.0,
    burn_in: int = 20,
) -> Coverage:
    """±2σ coverage of h-step-ahead predictions of the reading on ``rec`` (not used in the fit).

    From the filter's posterior at every kept sample k (after ``burn_in``), predict y_{k+h} with
    the recorded inputs: KF variance = P_TT(k+h|k) (posterior P propagated, Q added per interval) + R;
    twin variance = that + g Σ_θ gᵀ, g = ∂T̂_{k+h}/∂θ of the four fitted parameters (central
    differences of the h-step prediction; posterior state and θ taken independent). Samples in
    ``exclude_s`` (lid open) + ``margin_s`` are left out as origin and target."""
    ll, xs, ps = _pass(rec, params, float(rec.box_c[0]), noise.r_c2, noise.q_t_c2, noise.q_th_c2)
    theta = model_vector(params)
    dt, heater, room, y = series(rec)
    ad, bd = discretise(theta, dt)
    keep = _outside(rec.time_s, exclude_s, margin_s)
    keep[:burn_in] = False
    grads = []
    for i in range(4):
        hstep = 1e-5 * theta[i]
        tp, tm = theta.copy(), theta.copy()
        tp[i] += hstep
        tm[i] -= hstep
        grads.append((discretise(tp, dt), discretise(tm, dt), 2 * hstep))
    out_twin, out_kf, out_n = [], [], []
    for h in horizon_steps:
        e = ahead_errors(ad, bd, xs, heater, room, y, int(h))
        var = _ahead_var(ad, ps, dt, noise.q_t_c2, noise.q_th_c2, PROCESS_NOISE_PERIOD_S, int(h)) + noise.r_c2
        g = np.stack(
            [
                (
                    ahead_errors(m[0], m[1], xs, heater, room, y, int(h))
                    - ahead_errors(p_[0], p_[1], xs, heater, room, y, int(h))
                )
                / d
                for p_, m, d in grads
            ],
            axis=1,
        )
        # e = y − T̂, so ∂T̂/∂θ = −∂e/∂θ = (e(θ−) − e(θ+))/(2h): the sign cancels in g Σ gᵀ
        var_twin = var + np.einsum("ni,ij,nj->n", g, param_cov4, g)
        ok = keep.copy()
        ok[len(ok) - int(h) :] = False
        ok[: len(ok) - int(h)] &= keep[int(h) :]
        ok &= np.isfinite(e)
        sel = np.flatnonzero(ok)
        out_n.append(int(sel.size))
        out_kf.append(float(np.mean(np.abs(e[sel]) <= 2 * np.sqrt(var[sel]))) if sel.size else float("nan"))
        out_twin.append(float(np.mean(np.abs(e[sel]) <= 2 * np.sqrt(var_twin[sel]))) if sel.size else float("nan"))
    return Coverage(rec.name, tuple(int(h) for h in horizon_steps), tuple(out_twin), tuple(out_kf), tuple(out_n))


@njit(cache=True, error_model="numpy")
def _ahead_var(
    ad: np.ndarray, ps: np.ndarray, dt: np.ndarray, q_t: float, q_th: float, period_s: float, h: int
) -> np.ndarray:
    """P_TT(k+h|k) for every k: the posterior P_k propagated h intervals with Q (NaN past the end)."""
    n = ps.shape[0]
    out = np.full(n, np.nan)
    for k in range(n - h):
        p = ps[k].copy()
        for j in range(k, k + h):
            p = ad[j] @ p @ ad[j].T
            sc = dt[j] / period_s
            p[0, 0] += q_t * sc
            p[1, 1] += q_th * sc
        out[k] = p[0, 0]
    return out


def param_cov4(cal: JointCalibration) -> np.ndarray:
    """Σ of the four fitted parameters in their units (from the log-space correlations and σ's)."""
    s = np.array([float(getattr(cal.sigma, k)) for k in FITTED])
    return cal.correlation * np.outer(s, s)


def joint_preset(cal: JointCalibration, noise: ProcessNoise, source: str) -> plants.CalibratedPreset:
    """The 'incubator' preset with truth = twin = the joint fit, twin_sigma its σ's, the correlations
    (V, I uncorrelated with the rest) and the ML process noise (per 3 s control period)."""
    inc = plants.incubator()
    n = len(plants.PARAM_NAMES)
    corr = np.eye(n)
    corr[:4, :4] = 0.5 * (cal.correlation + cal.correlation.T)
    np.fill_diagonal(corr, 1.0)
    fields_ = {f.name: getattr(inc, f.name) for f in fields(inc)}
    fields_.update(
        name=f"calibrated-{'+'.join(cal.recordings)}",
        source=source,
        truth=cal.params,
        twin=cal.params,
        twin_sigma=cal.sigma,
    )
    return plants.CalibratedPreset(
        **fields_,
        twin_correlation=tuple(tuple(float(v) for v in row) for row in corr),
        process_noise_t_c2=noise.q_t_c2,
        process_noise_th_c2=noise.q_th_c2,
        reading_noise_c2=noise.r_c2,
    )


def joint_table(cal: JointCalibration, noise: ProcessNoise | None, method: str = "least-squares") -> str:
    """Text: the joint fit's parameters ± σ, correlations, Th(0)'s and the process noise
    (``method`` "kalman": :func:`calibrate_ml`'s, whose residual is the one-step prediction error)."""
    what = "residual RMS" if method != "kalman" else "ML of the Kalman filter; one-step prediction RMS"
    bound = at_bounds(cal) if method == "kalman" else ()
    lines = [
        f"joint fit on {', '.join(cal.recordings)}: {cal.n_samples} samples, {what} {cal.residual_rms_c:.4f} °C"
        + ("" if cal.converged else " — WARNING: not converged")
        + (f" — WARNING: at a physical bound: {', '.join(bound)}" if bound else "")
    ]
    for k in FITTED:
        v, s = float(getattr(cal.params, k)), float(getattr(cal.sigma, k))
        lines.append(f"  {k:<18} {v:>12.6g} ± {s:<10.3g} ({s / v:.2%})")
    lines.append("  Th(0) per recording: " + ", ".join(f"{t:.2f}" for t in cal.th0_c))
    lines.append("  correlations (ln C_air, ln G_box, ln C_heater, ln G_heater):")
    for row in cal.correlation:
        lines.append("   " + "".join(f"{v:>9.3f}" for v in row))
    if noise is not None:
        lines.append(
            f"  process noise (ML of the KF, per {PROCESS_NOISE_PERIOD_S:g} s): q_T = {noise.q_t_c2:.3g} °C², "
            f"q_Th = {noise.q_th_c2:.3g} °C²; reading noise R = {noise.r_c2:.3g} °C² "
            f"(σ {math.sqrt(noise.r_c2):.3f} °C); log-likelihood {noise.log_likelihood:.1f}"
        )
    return "\n".join(lines)


def joint_from_single(cal: Calibration) -> JointCalibration:
    """A one-recording :class:`Calibration` as a :class:`JointCalibration` (the same fit)."""
    return JointCalibration(
        (cal.recording,),
        cal.params,
        cal.sigma,
        np.array(cal.correlation[:4, :4]),
        (cal.th0_c,),
        cal.residual_rms_c,
        cal.n_samples,
        cal.converged,
    )


# --- the well-posed fit: maximum likelihood of the model's Kalman filter, bounded (issue 15) -------

SEARCH_FACTOR = 4.0
"""The physical search box of the thermal parameters: each within [lo/4, hi·4], [lo, hi] the two
upstream calibrations of this incubator (INTO-CPS-Association/example_digital-twin_incubator: the
2021 four-parameter fit, :func:`twinbench.system.plants.incubator_2021`, and the 2023-06-05 one,
:func:`twinbench.system.plants.incubator`), which differ by up to 1.4× among themselves. A choice:
wide enough that no bound is active at the 2020 fit, narrow enough to exclude the degenerate
C_heater → 0 (a heater without mass) and G_heater → 0 (a heater insulated from the air)."""
R_BOUNDS_C2 = ((0.0625 / math.sqrt(12.0)) ** 2 / 2.0, 0.5**2)
"""Reading-noise variance bounds, °C²: from the quantisation of the averaged DS18S20 pair (0.0625 °C
steps, σ = 0.0625/√12/√2) to the sensor's ±0.5 °C accuracy as a σ (DS18S20 data sheet)."""
Q_BOUNDS_C2 = (1e-9, 1.0)
"""Process-noise bounds on T and Th, °C² per 3 s: 1 °C per control period is an order of magnitude
above the fastest change in these recordings (0.16 °C/s while heating); the floor keeps the logarithm
finite (a choice)."""


def physical_bounds() -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the four fitted parameters (:data:`FITTED` order), from :data:`SEARCH_FACTOR`."""
    a = np.array([[getattr(plants.incubator_2021().twin, k), getattr(plants.incubator().twin, k)] for k in FITTED])
    return a.min(axis=1) / SEARCH_FACTOR, a.max(axis=1) * SEARCH_FACTOR


@njit(cache=True, error_model="numpy")
def kalman_nll(
    params: np.ndarray,
    dt: np.ndarray,
    t0: float,
    th0: float,
    th_var0: float,
    heater: np.ndarray,
    room: np.ndarray,
    y: np.ndarray,
    r_c2: float,
    q_t: float,
    q_th: float,
    period_s: float,
) -> float:
    """−log-likelihood of :func:`kalman_pass` (same filter: P(0) = diag(R, th_var0), Q = diag(q_t,
    q_th)·Δ/period, Joseph update), without its stored states and with every 2×2 product written
    out; (C1)-(C2) discretised on the fly (params (5,) as :func:`discretise`). Equal to −kalman_pass
    to rounding (tests/test_calibration_ml.py); what :func:`calibrate_ml` evaluates ~10³ times."""
    a00, a01, a10, a11, b01, b10 = incubator_ab(params[0], params[1], params[2], params[3], params[4])
    det = a00 * a11 - a01 * a10
    i00 = a11 / det
    i01 = -a01 / det
    i10 = -a10 / det
    i11 = a00 / det
    x0 = t0
    x1 = th0
    p00 = r_c2
    p01 = 0.0
    p11 = th_var0
    nll = 0.0
    last = -1.0
    e00 = e01 = e10 = e11 = 0.0
    g00 = g01 = g10 = g11 = 0.0
    n = y.shape[0]
    for k in range(n):
        if k > 0:
            j = k - 1
            d = dt[j]
            if d != last:
                e00, e01, e10, e11 = expm2(a00, a01, a10, a11, d)
                m00 = i00 * (e00 - 1.0) + i01 * e10
                m01 = i00 * e01 + i01 * (e11 - 1.0)
                m10 = i10 * (e00 - 1.0) + i11 * e10
                m11 = i10 * e01 + i11 * (e11 - 1.0)
                g00 = m01 * b10  # Bd[:, 0] (heater) = A^{-1}(e^{AΔ} - I) B[:, 0], B[0, 0] = 0
                g10 = m11 * b10
                g01 = m00 * b01  # Bd[:, 1] (room), B[1, 1] = 0
                g11 = m10 * b01
                last = d
            u0 = heater[j]
            u1 = room[j]
            n0 = e00 * x0 + e01 * x1 + g00 * u0 + g01 * u1
            n1 = e10 * x0 + e11 * x1 + g10 * u0 + g11 * u1
            x0 = n0
            x1 = n1
            # P = E P Eᵀ + Q
            q00 = e00 * p00 + e01 * p01
            q01 = e00 * p01 + e01 * p11
            q10 = e10 * p00 + e11 * p01
            q11 = e10 * p01 + e11 * p11
            sc = d / period_s
            p00 = q00 * e00 + q01 * e01 + q_t * sc
            p01 = q00 * e10 + q01 * e11
            p11 = q10 * e10 + q11 * e11 + q_th * sc
        s = p00 + r_c2
        nu = y[k] - x0
        nll += 0.5 * (math.log(2.0 * math.pi * s) + nu * nu / s)
        k0 = p00 / s
        k1 = p01 / s
        x0 += k0 * nu
        x1 += k1 * nu
        # Joseph: (I - K H) P (I - K H)ᵀ + R K Kᵀ, H = [1, 0]
        c = 1.0 - k0
        np00 = c * c * p00 + r_c2 * k0 * k0
        np01 = c * (p01 - k1 * p00) + r_c2 * k0 * k1
        np11 = p11 - 2.0 * k1 * p01 + k1 * k1 * p00 + r_c2 * k1 * k1
        p00 = np00
        p01 = np01
        p11 = np11
    return nll


def _ml_unpack(w: np.ndarray, base: IncubatorParams) -> tuple[IncubatorParams, float, float, float]:
    return _params_from_z(w[:4], base), float(math.exp(w[4])), float(math.exp(w[5])), float(math.exp(w[6]))


def _hessian(f, w: np.ndarray, free: np.ndarray, step: float = 1e-3) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Central-difference Hessian of f at w over the indices ``free``."""
    idx = np.flatnonzero(free)
    h = np.empty((idx.size, idx.size))
    f0 = f(w)
    for a, i in enumerate(idx):
        for b, j in enumerate(idx[: a + 1]):
            if i == j:
                wp, wm = w.copy(), w.copy()
                wp[i] += step
                wm[i] -= step
                h[a, a] = (f(wp) - 2 * f0 + f(wm)) / step**2
            else:
                v = []
                for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                    ww = w.copy()
                    ww[i] += si * step
                    ww[j] += sj * step
                    v.append(f(ww))
                h[a, b] = h[b, a] = (v[0] - v[1] - v[2] + v[3]) / (4 * step**2)
    return h


def calibrate_ml(
    recs: tuple[Recording, ...], start: IncubatorParams | None = None
) -> tuple[JointCalibration, ProcessNoise]:
    """Fit C_air, G_box, C_heater, G_heater *and* the noise (q_T, q_Th, R) to ``recs`` jointly by
    maximum likelihood of the model's Kalman filter (the prediction-error method; the innovations'
    log-likelihood of :func:`kalman_pass`), within :func:`physical_bounds`, :data:`Q_BOUNDS_C2`,
    :data:`R_BOUNDS_C2`; P_on fixed at ``start``'s V·I as in :func:`calibrate`.

    Th(0) of each recording is not a free nuisance here: the filter starts from Th(0) = T(0) ±
    :data:`OBSERVER_TH_SIGMA0_C` and estimates it from the first readings, so an unphysical Th(0) of
    hundreds of °C (what the open-loop fit reaches on the 2020 recordings) is excluded by the prior.
    L-BFGS-B on the logarithms, then a Nelder-Mead polish and L-BFGS-B again (scipy).

    Covariance: the inverse of the negative log-likelihood's Hessian (central differences, in the
    logarithms) over the parameters not at a bound, the 4×4 block of the thermal ones taken as
    their marginal covariance (first order: σ(θ_i) = θ_i σ(ln θ_i)). Th(0)'s returned are the
    filter's estimates one sample in (:data:`OBSERVER_TH_SIGMA0_C` prior)."""
    if not recs:
        raise TwinbenchError("calibrate: no recording given")
    check_identifiable(recs)
    base = plants.incubator_2021().twin if start is None else start
    n = sum(r.n_samples for r in recs)
    if n <= 8:
        raise TwinbenchError(f"{recs[0].source}: {n} samples are too few to fit 7 parameters")
    lo_w, hi_w = _ml_bounds()
    nll = _ml_objective(recs, base, lo_w, hi_w)
    w0 = np.clip(
        np.r_[np.log([getattr(base, k) for k in FITTED]), np.log([1e-4, 1e-3, 0.01])], lo_w + 1e-9, hi_w - 1e-9
    )
    with np.errstate(all="ignore"):
        sol = _ml_minimise(nll, w0, list(zip(lo_w.tolist(), hi_w.tolist())))
        w = np.clip(sol.x, lo_w, hi_w)
        cov4 = _ml_cov4(nll, w, lo_w, hi_w, recs)
    sd = np.sqrt(np.diag(cov4))
    if not (np.all(np.isfinite(cov4)) and np.all(sd > 0)):
        raise TwinbenchError(
            f"{', '.join(x.name for x in recs)}: the parameters are not identifiable from these recordings "
            "(the likelihood's curvature is not positive)"
        )
    fitted, q_t, q_th, r = _ml_unpack(w, base)
    th0, sq = _ml_filtered(recs, fitted, r, q_t, q_th)
    cal = JointCalibration(
        tuple(x.name for x in recs),
        fitted,
        _fitted_sigma(fitted, sd, base),
        cov4 / np.outer(sd, sd),
        tuple(th0),
        float(math.sqrt(sq / max(1, n - len(recs)))),
        n,
        bool(sol.success),
    )
    return cal, ProcessNoise(q_t, q_th, r, float(-sol.fun))


def _ml_bounds() -> tuple[np.ndarray, np.ndarray]:
    """Bounds of :func:`calibrate_ml`'s w = (ln θ of :data:`FITTED`, ln q_T, ln q_Th, ln R)."""
    lo, hi = physical_bounds()
    lo_w = np.r_[np.log(lo), np.log([Q_BOUNDS_C2[0], Q_BOUNDS_C2[0], R_BOUNDS_C2[0]])]
    hi_w = np.r_[np.log(hi), np.log([Q_BOUNDS_C2[1], Q_BOUNDS_C2[1], R_BOUNDS_C2[1]])]
    return lo_w, hi_w


def _ml_objective(
    recs: tuple[Recording, ...], base: IncubatorParams, lo_w: np.ndarray, hi_w: np.ndarray
) -> Callable[[np.ndarray], float]:
    """The joint −log-likelihood of w (clipped to the bounds) over ``recs`` (:func:`kalman_nll`; a
    non-finite value as 1e300)."""
    data_ = [(series(rec), float(rec.box_c[0])) for rec in recs]

    def nll(w: np.ndarray) -> float:
        p, q_t, q_th, r = _ml_unpack(np.clip(w, lo_w, hi_w), base)
        theta = model_vector(p)
        tot = 0.0
        for s, t0 in data_:
            tot += kalman_nll(
                theta,
                s.dt,
                t0,
                t0,
                OBSERVER_TH_SIGMA0_C**2,
                s.heater,
                s.room,
                s.y,
                r,
                q_t,
                q_th,
                PROCESS_NOISE_PERIOD_S,
            )
        return float(tot) if math.isfinite(tot) else 1e300

    return nll


def _ml_minimise(nll: Callable[[np.ndarray], float], w0: np.ndarray, bounds: list[tuple[float, float]]):  # type: ignore[no-untyped-def]
    """L-BFGS-B from ``w0``, a Nelder-Mead polish and L-BFGS-B again (scipy): the last result."""
    from scipy.optimize import minimize

    sol = minimize(nll, w0, method="L-BFGS-B", bounds=bounds)
    sol = minimize(
        nll, sol.x, method="Nelder-Mead", bounds=bounds, options={"maxfev": 3000, "xatol": 1e-5, "fatol": 1e-5}
    )
    return minimize(nll, sol.x, method="L-BFGS-B", bounds=bounds)


def _ml_cov4(
    nll: Callable[[np.ndarray], float], w: np.ndarray, lo_w: np.ndarray, hi_w: np.ndarray, recs: tuple[Recording, ...]
) -> np.ndarray:
    """The 4×4 block of the thermal parameters of the inverse Hessian of ``nll`` at ``w`` over the
    parameters not at a bound (the thermal ones always)."""
    free = (w > lo_w + 1e-3) & (w < hi_w - 1e-3)
    free[:4] = True
    hess = _hessian(nll, w, free)
    try:
        cov_free = np.linalg.inv(hess)
    except np.linalg.LinAlgError:
        raise TwinbenchError(
            f"{', '.join(x.name for x in recs)}: the parameters are not identifiable (singular Hessian)"
        ) from None
    return cov_free[:4, :4]


def _ml_filtered(
    recs: tuple[Recording, ...], fitted: IncubatorParams, r: float, q_t: float, q_th: float
) -> tuple[list[float], float]:
    """The fitted model's filter on each recording: its Th one sample in, and the sum of squared
    one-step prediction errors over all."""
    th0, sq = [], 0.0
    for rec in recs:
        _, xs, _ = _pass(rec, fitted, float(rec.box_c[0]), r, q_t, q_th)
        th0.append(float(xs[min(1, rec.n_samples - 1), 1]))
        data = series(rec)
        e = ahead_errors(*discretise(model_vector(fitted), rec.intervals_s), xs, data.heater, data.room, data.y, 1)
        sq += float(np.nansum(e**2))
    return th0, sq


def at_bounds(cal: JointCalibration) -> tuple[str, ...]:
    """The fitted parameters within 0.1 % of a bound of :func:`physical_bounds`."""
    lo, hi = physical_bounds()
    out = []
    for i, k in enumerate(FITTED):
        v = float(getattr(cal.params, k))
        if v <= lo[i] * 1.001 or v >= hi[i] / 1.001:
            out.append(k)
    return tuple(out)
