"""The paper's operators on uncertain values and behaviours beyond the pointwise degree ≎.

Section numbers are those of the paper's LaTeX source (``../shared/paper/``); its equations are
unnumbered (``equation*``), so they are cited by section and quoted.

* c ↔ K (Sec. 4.3): "K is a real number that represents the extended uncertainty needed to ensure
  that the percentage of values that lie within an interval estimate of [x − Kσ, x + Kσ] from a
  Normal distribution N(x, σ) is at least c". Assumption: the value is Normal (Sec. 2.1: "uncertain
  reals will be considered random variables following Normal distributions"), so the central
  interval holds c = P(|Z| ≤ K) = erf(K/√2), Z ~ N(0, 1), and K(c) = Φ⁻¹((1 + c)/2). The paper
  rounds: K = 1, 2, 3 for c = 0.68, 0.95, 0.997 (the 68–95–99.7 rule); exactly, K(0.95) = 1.95996.
  For another distribution (e.g. the uniform sensor error of Sec. 3.1) K(c) differs.
* Trace (behaviour) consistency (Sec. 4.3.1): X = {x(t) ± σx(t)} and Y = {y(t) ± σy(t)} are
  consistent behaviours, X ≎ Y, iff x(t) ≎ y(t) ≥ c for all t = 1..n; the weaker version requests
  it "for only a percentage of the values of t". Here ≎ is the degree of Sec. 4.3 with ±Kσ intervals
  (:func:`twinbench.core.arith.consistency_degree`, the one definition; the paper's formula uses
  ±2σ, K = 2).
* Equality in distribution (Sec. 2.1): "two variables are equal if their distributions are the
  same". For the Normal values of Sec. 2.1, N(μa, σa) and N(μb, σb) are the same distribution iff
  μa = μb and σa = σb (σ = 0: the point mass at μ). Sec. 4.3 notes that this differs from ≎.

Arrays broadcast; the time axis is the last one (run axis first). Non-finite inputs (an approach
without a model has NaN predictions) are no evidence: such instants are left out of a behaviour.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np
import numpy.typing as npt

from twinbench.core import arith
from twinbench.core.errors import TwinbenchError

ArrayLike = npt.ArrayLike
BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float64]


def _check_confidence(c: float, what: str = "confidence c") -> float:
    c = float(c)
    if not 0.0 < c < 1.0:
        raise TwinbenchError(f"{what} must be in (0, 1), got {c!r}")
    return c


def interval_factor(c: float) -> float:
    """K such that [x − Kσ, x + Kσ] holds probability ``c`` of N(x, σ) (paper Sec. 4.3).

    K(c) = Φ⁻¹((1 + c)/2), Φ the standard Normal CDF (Normal assumption of Sec. 2.1). K(0.95) =
    1.959964 (the paper rounds to 2), K(0.6827) = 1, K(0.9973) = 3.
    """
    c = _check_confidence(c)
    return NormalDist().inv_cdf(0.5 * (1.0 + c))


def interval_confidence(k: float) -> float:
    """The probability c = P(|Z| ≤ K) = erf(K/√2) of the central ±Kσ interval of a Normal value
    (paper Sec. 4.3; the inverse of :func:`interval_factor`). K = 2 gives 0.9545, K = 3 0.9973."""
    k = float(k)
    if not (k >= 0.0 and math.isfinite(k)):
        raise TwinbenchError(f"interval factor K must be finite and >= 0, got {k!r}")
    return math.erf(k / math.sqrt(2.0))


def _check_k(k: float) -> float:
    k = float(k)
    if not (k > 0.0 and math.isfinite(k)):
        raise TwinbenchError(f"interval factor K must be finite and > 0, got {k!r}")
    return k


def _finite(*arrays: np.ndarray) -> BoolArray:
    ok = np.ones(np.broadcast_shapes(*(a.shape for a in arrays)), dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a)
    return ok


def _arrays(xa: ArrayLike, sa: ArrayLike, xb: ArrayLike, sb: ArrayLike) -> tuple[np.ndarray, ...]:
    out = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (xa, sa, xb, sb)))
    if any(np.any(s < 0.0) for s in (out[1], out[3])):
        raise TwinbenchError("a standard deviation is negative")
    return tuple(out)


def consistent_instants(
    xa: ArrayLike, sa: ArrayLike, xb: ArrayLike, sb: ArrayLike, c: float, k: float = 2.0
) -> tuple[BoolArray, BoolArray]:
    """(ok, evidence): ok = (xa ± kσa) ≎ (xb ± kσb) ≥ ``c`` at every instant (paper Sec. 4.3.1's
    pointwise condition), evidence = all four inputs finite there (ok is False where not)."""
    c = _check_confidence(c, "consistency level c")
    k = _check_k(k)
    a = _arrays(xa, sa, xb, sb)
    evidence = _finite(*a)
    degree = np.zeros(evidence.shape)
    if evidence.any():
        degree[evidence] = arith.consistency_arrays(a[0][evidence], a[1][evidence], a[2][evidence], a[3][evidence], k)
    return (degree >= c) & evidence, evidence


def consistent_share(
    xa: ArrayLike, sa: ArrayLike, xb: ArrayLike, sb: ArrayLike, c: float, k: float = 2.0
) -> FloatArray:
    """Share of the instants (last axis) with degree ≥ ``c``, among those with evidence (paper
    Sec. 4.3.1's "percentage of the values of t"); NaN for a behaviour without any evidence."""
    ok, evidence = consistent_instants(xa, sa, xb, sb, c, k)
    n = evidence.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, ok.sum(axis=-1) / np.maximum(n, 1), np.nan)


def behaviours_consistent(
    xa: ArrayLike, sa: ArrayLike, xb: ArrayLike, sb: ArrayLike, c: float, k: float = 2.0, share: float = 1.0
) -> BoolArray:
    """X ≎ Y (paper Sec. 4.3.1): degree ≥ ``c`` at every instant (``share`` = 1, the paper's
    definition), or — the weaker version — at no less than the fraction ``share`` of the instants.
    A behaviour without evidence is not consistent."""
    share = float(share)
    if not 0.0 < share <= 1.0:
        raise TwinbenchError(f"share must be in (0, 1], got {share!r}")
    s = consistent_share(xa, sa, xb, sb, c, k)
    return np.asarray(np.nan_to_num(s, nan=-1.0) >= share, dtype=bool)


def trailing_share(ok: ArrayLike, evidence: ArrayLike, window: int) -> FloatArray:
    """At each instant t (last axis), the share of ``ok`` among the last ``window`` instants with
    evidence up to t (all of them so far while fewer; NaN before the first). The windowed form of
    :func:`consistent_share` that :class:`twinbench.detectors.base.TraceConsistency` alarms on."""
    if int(window) != window or window < 1:
        raise TwinbenchError(f"window must be a whole number >= 1, got {window!r}")
    ok_a = np.asarray(ok, dtype=bool)
    ev = np.broadcast_to(np.asarray(evidence, dtype=bool), ok_a.shape)
    ok_a = ok_a & ev
    out = np.full(ok_a.shape, np.nan)
    if ok_a.ndim == 0:
        raise TwinbenchError("ok must have a time axis (its last)")
    flat_ok = ok_a.reshape(-1, ok_a.shape[-1])
    flat_ev = ev.reshape(flat_ok.shape)
    flat_out = out.reshape(flat_ok.shape)
    for r in range(flat_ok.shape[0]):
        idx = np.flatnonzero(flat_ev[r])
        if idx.size == 0:
            continue
        good = np.cumsum(flat_ok[r, idx])
        m = np.arange(1, idx.size + 1)
        lag = np.where(m > window, good[np.maximum(m - 1 - int(window), 0)], 0)
        held = np.full(flat_ok.shape[1], -1, dtype=np.int64)
        held[idx] = np.arange(idx.size)
        held = np.maximum.accumulate(held)
        seen = held >= 0
        j = held[seen]
        flat_out[r, seen] = (good[j] - lag[j]) / np.minimum(m[j], int(window))
    return out


def equal_in_distribution(
    xa: ArrayLike, sa: ArrayLike, xb: ArrayLike, sb: ArrayLike, rtol: float = 0.0, atol: float = 0.0
) -> BoolArray:
    """a =ᵈ b for Normal uncertain values (paper Sec. 2.1): the same distribution, i.e. the same
    mean and the same standard deviation (each within ``atol + rtol·max(|a|, |b|)``, symmetric;
    default exactly).

    Unlike the degree ≎ (Sec. 4.3), which is 1 whenever one ±Kσ interval contains the other,
    equality in distribution needs equal σ as well. NaN anywhere gives False.
    """
    if not (rtol >= 0.0 and atol >= 0.0):
        raise TwinbenchError(f"rtol and atol must be >= 0, got {rtol!r}, {atol!r}")
    a = _arrays(xa, sa, xb, sb)
    same_x = np.abs(a[0] - a[2]) <= atol + rtol * np.maximum(np.abs(a[0]), np.abs(a[2]))
    same_s = np.abs(a[1] - a[3]) <= atol + rtol * np.maximum(a[1], a[3])
    return np.asarray(same_x & same_s, dtype=bool)
