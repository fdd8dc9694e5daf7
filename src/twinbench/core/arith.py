"""The paper's arithmetic, each piece defined once: compiled scalar functions and their array forms.

Every engine (the lock-step kernel, the tick engine, the exact engine, the replay), every study and
every baseline calls these; the Python-level API (:mod:`twinbench.core.uncertain`,
:mod:`twinbench.system.sensors`, :mod:`twinbench.system.controllers`, :mod:`twinbench.system.plants`) re-exports them.
The UReal and variance operations (``u_*``, ``v_*``), MDTS-L's in-place reset :func:`mdtsl_reset`
and the model matrices and ZOH exponential (:func:`incubator_ab`, :func:`expm2_terms`,
:func:`expm2`) are ``@njit(inline="always")``: numba inlines them into the kernels' loops, which
then vectorise. The scalar per-tick rules (comparisons, fusion, consistency, the sensor read and
faults, the controller, MDTS's reset of an unmeasured state) are plain compiled functions the
kernels call: inlining them at numba level cost a quarter to a third of a tank's paper-kernel
compile time and bought nothing measurable at run time. Each keeps the operation order of the
kernel it came from, so the numbers of every engine are what they were (bit for bit).

Paper: Deantoni et al. 2024 (``../shared/paper/``); equations cited by section.

* UReal (paper semantics, Sec. 2.1; the authors' ``UReal.java``): every operation treats its
  operands as independent, σ by root-sum-square — :func:`u_add`, :func:`u_sub`, :func:`u_mul`,
  :func:`u_scale`, :func:`u_div` (with UReal's two division quirks, see there), :func:`u_sqrt`, :func:`u_abs`. Branch-free ones also work on numpy
  arrays through their ``py_func``. Their variance twins :func:`v_add` ... :func:`v_abs` take and
  return (x, σ²): the square of each σ rule, for the plant-specialised kernel.
* Probabilistic comparisons P(X ≤ c), P(X ≥ c), P(X < c) for X ~ N(x, σ²), exact normal CDF
  (Sec. 2.1): :func:`prob_le`, :func:`prob_ge`, :func:`prob_lt`.
* Inverse-variance fusion (Sec. 4.2): :func:`fuse` (the paper's formula) and
  :func:`fuse_weighted` (the same estimate as a weight w on the reading, which the linear twin's
  covariance reset needs); the consistency degree ≎ (Sec. 4.3): :func:`consistency_degree`.
* The averaged sensor read (Sec. 3.1): :func:`sensor_read`; the sensor faults: :func:`sensor_fault`.
* The bang-bang rule, classical and uncertainty-aware (Secs. 2.2, 3 and 4.1): :func:`switch`.
* The incubator model matrices of equations (1)-(2) of :mod:`twinbench.system.plants`:
  :func:`incubator_ab`, and the closed-form 2×2 exponential of its ZOH discretisation:
  :func:`expm2_terms`, :func:`expm2`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- UReal operations (paper semantics) ----------------------------------------------------------


@njit(cache=True, inline="always", error_model="numpy")
def u_add(ax: float, au: float, bx: float, bu: float) -> tuple[float, float]:
    """(a ± σa) + (b ± σb) = a + b ± √(σa² + σb²) (UReal.add)."""
    return ax + bx, np.sqrt(au * au + bu * bu)


@njit(cache=True, inline="always", error_model="numpy")
def u_sub(ax: float, au: float, bx: float, bu: float) -> tuple[float, float]:
    """(a ± σa) − (b ± σb) = a − b ± √(σa² + σb²) (UReal.minus of two different objects)."""
    return ax - bx, np.sqrt(au * au + bu * bu)


@njit(cache=True, inline="always", error_model="numpy")
def u_mul(ax: float, au: float, bx: float, bu: float) -> tuple[float, float]:
    """(a ± σa)(b ± σb) = ab ± √(b²σa² + a²σb²) (UReal.mult), in the kernel's operation order."""
    return ax * bx, np.sqrt(bx * bx * au * au + ax * ax * bu * bu)


@njit(cache=True, inline="always", error_model="numpy")
def u_scale(ax: float, au: float, c: float) -> tuple[float, float]:
    """(a ± σa) · c for a crisp c: ac ± √(c²σa²) (UReal.mult by a crisp value; the Euler step's ·dt)."""
    return ax * c, np.sqrt(c * c * au * au)


@njit(cache=True, inline="always", error_model="numpy")
def u_div(ax: float, au: float, bx: float, bu: float) -> tuple[float, float]:
    """(a ± σa) / (b ± σb) as UReal.divideBy computes it, quirks included.

    σb = 0: σ = |σa / b|; σa = 0: σ = σb / b² — without the factor |a| (right for a = 1, which is
    how the model uses it: 1/C); otherwise σ² = σa²/|b| + a²σb²/b⁴ (the first term should be σa²/b²).
    """
    x = ax / bx
    if bu == 0.0:
        return x, abs(au / bx)
    if au == 0.0:
        return x, abs(bu / (bx * bx))
    b2 = bx * bx
    return x, math.sqrt(au * au / abs(bx) + ax * ax * bu * bu / (b2 * b2))


@njit(cache=True, inline="always", error_model="numpy")
def u_sqrt(ax: float, au: float) -> tuple[float, float]:
    """√(a ± σa) = √a ± σa / (2√a), first order (UReal.sqrt); (0 ± 0) gives (0 ± 0).

    Source: atenearesearchgroup/uncertainty, ``uDataTypes/Libraries/Java/src/uDataTypes/UReal.java``
    (``sqrt``: x = √a, u = u / (2√a), with the exact-zero case). An older version of that file also
    subtracted a second-order bias u²/(8 a^(3/2)) from x, with ``3/2`` an integer division in Java;
    the current one drops it, and so does this. Needed by the tank models (Torricelli outflow √h).
    At a = 0 with σa > 0 the first-order σ is infinite, as in UReal.
    """
    if ax == 0.0 and au == 0.0:
        return 0.0, 0.0
    r = math.sqrt(ax)
    return r, au / (2.0 * r)


@njit(cache=True, inline="always", error_model="numpy")
def u_abs(ax: float, au: float) -> tuple[float, float]:
    """|a ± σa| = |a| ± σa (UReal.abs: the value's magnitude, the σ unchanged)."""
    return abs(ax), au


# --- the UReal operations on variances (the plant-specialised kernel's fast path) ---------------
#
# Each v_op takes and returns (x, σ²) where its u_op takes and returns (x, σ): the value is
# computed by the same expression (same bits), the variance is the square of the u_op's σ rule in
# real arithmetic — the same first-order propagation with the same independence assumption and
# quirks, without the square root. A chain of v_ops rounds once per operation on σ² instead of
# σ, so it agrees with the u_op chain to a few ulps, not bit for bit
# (:func:`twinbench.engines.model_loop.lane_functions` with ``variance=True``).


@njit(cache=True, inline="always", error_model="numpy")
def v_add(ax: float, av: float, bx: float, bv: float) -> tuple[float, float]:
    """:func:`u_add` on variances: σ² = σa² + σb² (the square of √(σa² + σb²))."""
    return ax + bx, av + bv


@njit(cache=True, inline="always", error_model="numpy")
def v_sub(ax: float, av: float, bx: float, bv: float) -> tuple[float, float]:
    """:func:`u_sub` on variances: σ² = σa² + σb² (the square of √(σa² + σb²))."""
    return ax - bx, av + bv


@njit(cache=True, inline="always", error_model="numpy")
def v_mul(ax: float, av: float, bx: float, bv: float) -> tuple[float, float]:
    """:func:`u_mul` on variances: σ² = b²σa² + a²σb² (the square of √(b²σa² + a²σb²))."""
    return ax * bx, bx * bx * av + ax * ax * bv


@njit(cache=True, inline="always", error_model="numpy")
def v_scale(ax: float, av: float, c: float) -> tuple[float, float]:
    """:func:`u_scale` on variances: σ² = c²σa² (the square of √(c²σa²))."""
    return ax * c, c * c * av


@njit(cache=True, inline="always", error_model="numpy")
def v_div(ax: float, av: float, bx: float, bv: float) -> tuple[float, float]:
    """:func:`u_div` on variances, its three branches squared, quirks included:

    σb = 0: σ² = σa²/b² (of |σa / b|); σa = 0: σ² = σb²/b⁴ (of |σb / b²|, no factor a²); otherwise
    σ² = σa²/|b| + a²σb²/b⁴ (UReal.divideBy's σa²/|b|, kept).
    """
    x = ax / bx
    if bv == 0.0:
        return x, av / (bx * bx)
    b2 = bx * bx
    if av == 0.0:
        return x, bv / (b2 * b2)
    return x, av / abs(bx) + ax * ax * bv / (b2 * b2)


@njit(cache=True, inline="always", error_model="numpy")
def v_sqrt(ax: float, av: float) -> tuple[float, float]:
    """:func:`u_sqrt` on variances: σ² = σa² / (2√a)² (the square of σa / (2√a)); (0 ± 0) gives
    (0 ± 0), a < 0 NaN and a = 0 with σa > 0 an infinite σ², as :func:`u_sqrt`."""
    if ax == 0.0 and av == 0.0:
        return 0.0, 0.0
    r = math.sqrt(ax)
    t = 2.0 * r
    return r, av / (t * t)


@njit(cache=True, inline="always", error_model="numpy")
def v_abs(ax: float, av: float) -> tuple[float, float]:
    """:func:`u_abs` on variances: |a|, the variance unchanged."""
    return abs(ax), av


V_OPS = {
    "u_add": v_add,
    "u_sub": v_sub,
    "u_mul": v_mul,
    "u_scale": v_scale,
    "u_div": v_div,
    "u_sqrt": v_sqrt,
    "u_abs": v_abs,
}
"""Each UReal operation's variance twin, by the UReal operation's name."""
SIGMA_OPERANDS = {
    "u_add": (1, 3),
    "u_sub": (1, 3),
    "u_mul": (1, 3),
    "u_scale": (1,),
    "u_div": (1, 3),
    "u_sqrt": (1,),
    "u_abs": (1,),
}
"""The σ operands' positions of each UReal operation (the others are values or, for
:func:`u_scale`'s third, a crisp factor)."""


# --- probabilistic comparisons -------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def prob_le(x: float, s: float, c: float) -> float:
    """P(X ≤ c) for X ~ N(x, s²), exact: Φ((c − x)/s); crisp (s = 0): 1 if x ≤ c else 0."""
    if s > 0.0:
        return 0.5 * math.erfc(-((c - x) / s) / math.sqrt(2.0))
    return 1.0 if x <= c else 0.0


@njit(cache=True, error_model="numpy")
def prob_ge(x: float, s: float, c: float) -> float:
    """P(X ≥ c) for X ~ N(x, s²), exact: Φ((x − c)/s); crisp (s = 0): 1 if x ≥ c else 0."""
    if s > 0.0:
        return 0.5 * math.erfc(-((x - c) / s) / math.sqrt(2.0))
    return 1.0 if x >= c else 0.0


@njit(cache=True, error_model="numpy")
def prob_lt(x: float, s: float, c: float) -> float:
    """P(X < c) for X ~ N(x, s²): equal to :func:`prob_le` for s > 0; crisp: 1 if x < c else 0."""
    if s > 0.0:
        return prob_le(x, s, c)
    return 1.0 if x < c else 0.0


# --- fusion and consistency ----------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def fuse(xp: float, sp: float, xd: float, sd: float) -> tuple[float, float]:
    """Inverse-variance fusion of two independent estimates (paper, Sec. 4.2):

    x = (σd² xp + σp² xd) / (σp² + σd²),  σ² = σp² σd² / (σp² + σd²).

    A crisp side (σ = 0) wins exactly, with σ = 0; both crisp: the plain mean (the formula would be
    0/0). Returns (x, σ).
    """
    vp = sp * sp
    vd = sd * sd
    tot = vp + vd
    if vp == 0.0 or vd == 0.0:
        if tot == 0.0:
            return 0.5 * (xp + xd), 0.0
        return (xp if vp == 0.0 else xd), 0.0
    return (xp * vd + xd * vp) / tot, math.sqrt((vp * vd) / tot)


@njit(cache=True, error_model="numpy")
def fuse_weighted(xd: float, vd: float, y: float, vp: float) -> tuple[float, float, float]:
    """The fusion of :func:`fuse` written with the reading's weight (paper Sec. 4.2; (R1) of
    :class:`twinbench.estimators.linear_twin.MDTSLinear`): w = σd²/(σd² + σp²),

    x = (1 − w) xd + w y,  σ² = σd² σp² / (σd² + σp²);  both crisp: w = 1/2, σ² = 0.

    Takes and returns *variances*: (x, σ², w). Mathematically :func:`fuse`; it differs in the
    last bits, and it is kept because the linear twin's covariance reset (R2) needs w itself.
    """
    tot = vd + vp
    w = vd / tot if tot > 0.0 else 0.5
    var = vd * vp / tot if tot > 0.0 else 0.0
    return (1.0 - w) * xd + w * y, var, w


@njit(cache=True, inline="always", error_model="numpy")
def mdtsl_reset(z: np.ndarray, p: np.ndarray, i: int, fx: float, w: float, vp: float) -> None:
    """MDTS-L's reset (R2) of one twin in place (:class:`twinbench.estimators.linear_twin.MDTSLinear`):
    the mean's component i becomes the fused value ``fx`` (R1, :func:`fuse_weighted`'s weight
    ``w``), row and column i of the covariance are scaled by 1 − w and P_ii gains w² σp² — the
    covariance of (1 − w) x_i + w y with y independent of the twin. The one definition of the rule:
    every linear-semantics engine calls it (:func:`mdtsl_reset_rows` for a batch)."""
    s = 1.0 - w
    z[i] = fx
    n = p.shape[0]
    for j in range(n):
        p[i, j] *= s
    for j in range(n):
        p[j, i] *= s
    p[i, i] += w**2 * vp


@njit(cache=True, error_model="numpy")
def mdts_reset_hidden(xm: float, xs: float, true_x: float, err: float, sr: float) -> tuple[float, float]:
    """MDTS's reset of a state the sensor does not measure (the reference's rule, a quirk kept):
    the twin's x ± σ averaged with the *true* state plus the box sensor's error at that instant,
    read as (true + e) ± σ_reading — ((x ± σ) + (true + e ± σ_y)) / 2 in UReal arithmetic
    (``UReal.add``, then ``divideBy(2)``). The measured state is reset to the fused value
    (:func:`fuse`). The one definition of the rule: every paper-semantics engine calls it."""
    sx, su = u_add(xm, xs, true_x + err, sr)
    return u_div(sx, su, 2.0, 0.0)


@njit(cache=True, error_model="numpy")
def consistency_degree(xa: float, sa: float, xb: float, sb: float, k: float) -> float:
    """Degree of consistency (xa ± k σa) ≎ (xb ± k σb) (paper, Sec. 4.3).

    1 if one interval contains the other, 0 if they are disjoint (or only touch), otherwise
    |intersection| / |union|. Same case order as the reference ``ConsistencyChecker.java``.
    """
    a_lo = xa - k * sa
    a_hi = xa + k * sa
    b_lo = xb - k * sb
    b_hi = xb + k * sb
    if (a_hi >= b_hi and a_lo <= b_lo) or (b_hi >= a_hi and b_lo <= a_lo):
        return 1.0
    if a_lo >= b_hi or b_lo >= a_hi:
        return 0.0
    return (min(a_hi, b_hi) - max(a_lo, b_lo)) / (max(a_hi, b_hi) - min(a_lo, b_lo))


CONSISTENCY_K = 2.0
"""The paper's interval factor K of consistency, ±Kσ (Sec. 4.3: "the 68–95–99.7 rule")."""
CONSISTENCY_R = 0.05
"""The paper's level R: a degree ≤ R is an inconsistency (Sec. 4.3.2)."""

FUSE_WHEN = ("always", "consistent")
"""MDTS's choices of when to fuse (``[mdts] fuse_when``): ``always`` the authors' code (fuse at
every reading, check afterwards), ``consistent`` the paper's text (check first, Secs. 4.2, 4.3.2)."""


@njit(cache=True, error_model="numpy")
def mdts_may_fuse(y: float, sy: float, xm: float, sm: float, check_first: bool) -> bool:
    """MDTS's gate before averaging reading y ± sy and twin xm ± sm: always open in the authors'
    code (``check_first`` False); with ``check_first`` ("averaging makes sense only if applied to
    values that are consistent", paper Sec. 4.2; "check the consistency ... before averaging",
    Sec. 4.3.2) open only when their degree of consistency (K = :data:`CONSISTENCY_K`) exceeds
    :data:`CONSISTENCY_R`. The one definition of the rule: every paper-semantics engine calls it."""
    return (not check_first) or consistency_degree(y, sy, xm, sm, CONSISTENCY_K) > CONSISTENCY_R


# --- the sensor, its faults, the controller ------------------------------------------------------


@njit(cache=True, error_model="numpy")
def sensor_read(true_t: float, u: np.ndarray, half_width: float, quant: float) -> tuple[float, float]:
    """Averaged reading of n sensors and its mean error (paper Sec. 3.1; :class:`~twinbench.system.sensors.AveragedSensor`).

    Sensor i reads T + e_i, e_i = −a + 2a·u_i (u_i uniform on [0, 1), a = ``half_width``), rounded
    to ``quant`` if > 0. Unquantised the reading is T + (Σ e_i)/n, the reference's order of
    operations (``NoisyPhysicalPlantMock.java``: T + (e1 + e2) / 2). Returns (reading, mean e).
    """
    n = u.shape[0]
    if quant > 0.0:
        total = 0.0
        err_total = 0.0
        for i in range(n):
            e = -half_width + 2.0 * half_width * u[i]
            total += np.round((true_t + e) / quant) * quant
            err_total += e
        return total / n, err_total / n
    err_total = 0.0
    for i in range(n):
        err_total += -half_width + 2.0 * half_width * u[i]
    e = err_total / n
    return true_t + e, e


@njit(cache=True, error_model="numpy")
def sensor_fault(
    reading: float, step: int, bias_step: int, bias_c: float, stuck_step: int, last: float
) -> tuple[float, float]:
    """The sensor faults of :mod:`twinbench.system.faults` at solver step ``step`` (-1 steps: never).

    From ``bias_step`` on the reading is off by ``bias_c``; from ``stuck_step`` on it stays at the
    last value read before (or the first one, if none was). ``last`` is that value (NaN: none yet).
    Returns (reading, last).
    """
    if bias_step >= 0 and step >= bias_step:
        reading = reading + bias_c
    if stuck_step >= 0 and step >= stuck_step:
        if math.isnan(last):
            last = reading
        return last, last
    return reading, reading


@njit(cache=True, error_model="numpy")
def switch(heating: bool, x: float, s: float, lower: float, upper: float, aware: bool, conf: float) -> bool:
    """Next state of the bang-bang controller CoolingDown ⇄ Heating (paper Secs. 2.2, 3 and 4.1).

    Classical: on when x ≤ lower, off when x ≥ upper. Uncertainty-aware (X ~ N(x, s²)): on when
    P(X ≤ lower) ≥ conf, off when P(X ≥ upper) ≥ conf.
    """
    if not heating:
        if aware:
            return prob_le(x, s, lower) >= conf
        return x <= lower
    if aware:
        return not (prob_ge(x, s, upper) >= conf)
    return not (x >= upper)


# --- the incubator model and its zero-order hold -------------------------------------------------


@njit(cache=True, inline="always", error_model="numpy")
def incubator_ab(
    c_air: float, g_box: float, c_heater: float, g_heater: float, p_on: float
) -> tuple[float, float, float, float, float, float]:
    """The non-zero entries (a00, a01, a10, a11, b01, b10) of A and B of equations (1)-(2)
    (:mod:`twinbench.system.plants`), u = [heater, T_room]::

        A = [[-(G_heater + G_box)/C_air, G_heater/C_air], [G_heater/C_heater, -G_heater/C_heater]]
        B = [[0, G_box/C_air], [P_on/C_heater, 0]]

    Branch-free: ``incubator_ab.py_func`` takes parameter arrays too.
    """
    return (
        -(g_heater + g_box) / c_air,
        g_heater / c_air,
        g_heater / c_heater,
        -g_heater / c_heater,
        g_box / c_air,
        p_on / c_heater,
    )


@njit(cache=True, inline="always", error_model="numpy")
def expm2_terms(a00: float, a01: float, a10: float, a11: float, dt: float) -> tuple[float, float, float, float]:
    """(e^{τΔ}, cosh ωΔ, sinh(ωΔ)/ω, τ) of the closed-form 2×2 exponential

    e^{AΔ} = e^{τΔ} [cosh(ωΔ) I + sinh(ωΔ)/ω (A − τI)],  τ = tr A / 2,  ω² = τ² − det A.

    ω² = ((a00 − a11)/2)² + a01 a10 > 0 when both couplings are positive (the incubator), so ω is
    real; ω = 0 gives the limit sinh(ωΔ)/ω = Δ.
    """
    tau = 0.5 * (a00 + a11)
    omega = math.sqrt(0.25 * (a00 - a11) ** 2 + a01 * a10)
    e = math.exp(tau * dt)
    c = math.cosh(omega * dt)
    s = math.sinh(omega * dt) / omega if omega > 0.0 else dt
    return e, c, s, tau


@njit(cache=True, inline="always", error_model="numpy")
def expm2(a00: float, a01: float, a10: float, a11: float, dt: float) -> tuple[float, float, float, float]:
    """e^{AΔ} of a 2×2 A by :func:`expm2_terms`: (e00, e01, e10, e11)."""
    e, c, s, tau = expm2_terms(a00, a01, a10, a11, dt)
    return e * (c + s * (a00 - tau)), e * s * a01, e * s * a10, e * (c + s * (a11 - tau))


# --- array forms (the Python-level API) ----------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _fuse_loop(xp: np.ndarray, sp: np.ndarray, xd: np.ndarray, sd: np.ndarray, ox: np.ndarray, os: np.ndarray) -> None:
    for i in range(xp.shape[0]):
        ox[i], os[i] = fuse(xp[i], sp[i], xd[i], sd[i])


@njit(cache=True, error_model="numpy")
def _fuse_weighted_loop(
    xd: np.ndarray, vd: np.ndarray, y: np.ndarray, vp: np.ndarray, ox: np.ndarray, ov: np.ndarray, ow: np.ndarray
) -> None:
    for i in range(xd.shape[0]):
        ox[i], ov[i], ow[i] = fuse_weighted(xd[i], vd[i], y[i], vp[i])


@njit(cache=True, error_model="numpy")
def _mdtsl_reset_loop(
    z: np.ndarray, p: np.ndarray, rows: np.ndarray, i: int, fx: np.ndarray, w: np.ndarray, vp: float
) -> None:
    for k in range(rows.shape[0]):
        mdtsl_reset(z[rows[k]], p[rows[k]], i, fx[k], w[k], vp)


@njit(cache=True, error_model="numpy")
def _consistency_loop(
    xa: np.ndarray, sa: np.ndarray, xb: np.ndarray, sb: np.ndarray, k: float, out: np.ndarray
) -> None:
    for i in range(xa.shape[0]):
        out[i] = consistency_degree(xa[i], sa[i], xb[i], sb[i], k)


@njit(cache=True, error_model="numpy")
def _prob_loop(kind: int, x: np.ndarray, s: np.ndarray, c: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        if kind == 0:
            out[i] = prob_le(x[i], s[i], c[i])
        elif kind == 1:
            out[i] = prob_ge(x[i], s[i], c[i])
        else:
            out[i] = prob_lt(x[i], s[i], c[i])


@njit(cache=True, error_model="numpy")
def _div_loop(ax: np.ndarray, au: np.ndarray, bx: np.ndarray, bu: np.ndarray, ox: np.ndarray, ou: np.ndarray) -> None:
    for i in range(ax.shape[0]):
        ox[i], ou[i] = u_div(ax[i], au[i], bx[i], bu[i])


@njit(cache=True, error_model="numpy")
def _read_loop(true_t: np.ndarray, u: np.ndarray, half_width: float, quant: float, out: np.ndarray) -> None:
    for i in range(true_t.shape[0]):
        out[i] = sensor_read(true_t[i], u[i], half_width, quant)[0]


@njit(cache=True, error_model="numpy")
def _fault_loop(
    reading: np.ndarray, step: int, bias_step: int, bias_c: float, stuck_step: int, last: np.ndarray
) -> None:
    for i in range(reading.shape[0]):
        reading[i], last[i] = sensor_fault(reading[i], step, bias_step, bias_c, stuck_step, last[i])


@njit(cache=True, error_model="numpy")
def _switch_loop(
    heating: np.ndarray,
    x: np.ndarray,
    s: np.ndarray,
    lower: float,
    upper: float,
    aware: bool,
    conf: float,
    out: np.ndarray,
) -> None:
    for i in range(heating.shape[0]):
        out[i] = switch(heating[i], x[i], s[i], lower, upper, aware, conf)


def _flat(*arrays: object) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """Broadcast to one shape; return it and each operand as a contiguous 1-D float array."""
    ops = [np.asarray(a, dtype=float) for a in arrays]
    shape = np.broadcast_shapes(*[a.shape for a in ops])
    return shape, [np.array(np.broadcast_to(a, shape), dtype=float).reshape(-1) for a in ops]


@njit(cache=True, error_model="numpy")
def _reset_loop(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, sr: float, ox: np.ndarray, os: np.ndarray
) -> None:
    for i in range(a.shape[0]):
        ox[i], os[i] = mdts_reset_hidden(a[i], b[i], c[i], d[i], sr)


def mdts_reset_hidden_arrays(
    xm: object, xs: object, true_x: object, err: object, sr: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mdts_reset_hidden` elementwise (broadcasting): (x, σ)."""
    shape, (a, b, c, d) = _flat(xm, xs, true_x, err)
    ox, os = np.empty(a.size), np.empty(a.size)
    _reset_loop(a, b, c, d, float(sr), ox, os)
    return ox.reshape(shape), os.reshape(shape)


def fuse_arrays(xp: object, sp: object, xd: object, sd: object) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fuse` elementwise (broadcasting): (x, σ)."""
    shape, (a, b, c, d) = _flat(xp, sp, xd, sd)
    ox, os = np.empty(a.size), np.empty(a.size)
    _fuse_loop(a, b, c, d, ox, os)
    return ox.reshape(shape), os.reshape(shape)


def fuse_weighted_arrays(xd: object, vd: object, y: object, vp: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`fuse_weighted` elementwise (broadcasting): (x, σ², w)."""
    shape, (a, b, c, d) = _flat(xd, vd, y, vp)
    ox, ov, ow = np.empty(a.size), np.empty(a.size), np.empty(a.size)
    _fuse_weighted_loop(a, b, c, d, ox, ov, ow)
    return ox.reshape(shape), ov.reshape(shape), ow.reshape(shape)


def mdtsl_reset_rows(
    z: np.ndarray, p: np.ndarray, rows: np.ndarray, i: int, fx: np.ndarray, w: np.ndarray, vp: float
) -> None:
    """:func:`mdtsl_reset` of the runs ``rows`` in place: z (n, n_z), p (n, n_z, n_z) float arrays
    (C-contiguous), ``fx`` and ``w`` one value per reset run."""
    if len(rows) == 0:
        return
    _mdtsl_reset_loop(
        z,
        p,
        np.asarray(rows, dtype=np.int64),
        int(i),
        np.asarray(fx, dtype=float),
        np.asarray(w, dtype=float),
        float(vp),
    )


def consistency_arrays(xa: object, sa: object, xb: object, sb: object, k: float = 2.0) -> np.ndarray:
    """:func:`consistency_degree` elementwise (broadcasting) with ±kσ intervals."""
    shape, (a, b, c, d) = _flat(xa, sa, xb, sb)
    out = np.empty(a.size)
    _consistency_loop(a, b, c, d, float(k), out)
    return out.reshape(shape)


def mdts_may_fuse_arrays(y: object, sy: object, xm: object, sm: object, check_first: bool) -> np.ndarray:
    """:func:`mdts_may_fuse` elementwise (broadcasting): bool array."""
    if not check_first:
        return np.ones(np.broadcast_shapes(*(np.shape(np.asarray(a)) for a in (y, sy, xm, sm))), dtype=bool)
    return consistency_arrays(y, sy, xm, sm, CONSISTENCY_K) > CONSISTENCY_R


def _prob(kind: int, x: object, s: object, c: object) -> np.ndarray:
    shape, (a, b, cc) = _flat(x, s, c)
    out = np.empty(a.size)
    _prob_loop(kind, a, b, cc, out)
    return out.reshape(shape)


def prob_le_arrays(x: object, s: object, c: object) -> np.ndarray:
    """:func:`prob_le` elementwise (broadcasting)."""
    return _prob(0, x, s, c)


def prob_ge_arrays(x: object, s: object, c: object) -> np.ndarray:
    """:func:`prob_ge` elementwise (broadcasting)."""
    return _prob(1, x, s, c)


def prob_lt_arrays(x: object, s: object, c: object) -> np.ndarray:
    """:func:`prob_lt` elementwise (broadcasting)."""
    return _prob(2, x, s, c)


def u_div_arrays(ax: object, au: object, bx: object, bu: object) -> tuple[np.ndarray, np.ndarray]:
    """:func:`u_div` elementwise (broadcasting): (x, σ)."""
    shape, (a, b, c, d) = _flat(ax, au, bx, bu)
    ox, ou = np.empty(a.size), np.empty(a.size)
    _div_loop(a, b, c, d, ox, ou)
    return ox.reshape(shape), ou.reshape(shape)


def sensor_read_arrays(true_t: object, uniforms: object, half_width: float, quant: float) -> np.ndarray:
    """:func:`sensor_read` for a batch: ``true_t`` (...,), ``uniforms`` (..., n) -> readings (...,)."""
    t = np.asarray(true_t, dtype=float)
    u = np.asarray(uniforms, dtype=float)
    shape = np.broadcast_shapes(t.shape, u.shape[:-1])
    tt = np.array(np.broadcast_to(t, shape), dtype=float).reshape(-1)
    uu = np.array(np.broadcast_to(u, (*shape, u.shape[-1])), dtype=float).reshape(-1, u.shape[-1])
    out = np.empty(tt.size)
    _read_loop(tt, uu, float(half_width), float(quant), out)
    return out.reshape(shape)


def sensor_fault_arrays(
    reading: np.ndarray, step: int, bias_step: int, bias_c: float, stuck_step: int, last: np.ndarray
) -> np.ndarray:
    """:func:`sensor_fault` for a batch (n,): returns the faulty readings; updates ``last`` in place."""
    out = np.array(reading, dtype=float)
    _fault_loop(out, int(step), int(bias_step), float(bias_c), int(stuck_step), last)
    return out


def switch_arrays(
    heating: np.ndarray, x: object, s: object, lower: float, upper: float, aware: bool, conf: float
) -> np.ndarray:
    """:func:`switch` elementwise (broadcasting): the next heater states (bool)."""
    h = np.asarray(heating, dtype=np.bool_)
    xa, sa = np.asarray(x, dtype=float), np.asarray(s, dtype=float)
    shape = np.broadcast_shapes(h.shape, xa.shape, sa.shape)
    hh = np.array(np.broadcast_to(h, shape), dtype=np.bool_).reshape(-1)
    xx = np.array(np.broadcast_to(xa, shape), dtype=float).reshape(-1)
    ss = np.array(np.broadcast_to(sa, shape), dtype=float).reshape(-1)
    out = np.empty(hh.size, dtype=np.bool_)
    _switch_loop(hh, xx, ss, float(lower), float(upper), bool(aware), float(conf), out)
    return out.reshape(shape)
