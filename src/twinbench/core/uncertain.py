"""Uncertain values x ± σ as arrays (run axis first), in two named propagation semantics.

``"paper"``
    Every operation treats its operands as independent and combines standard uncertainties by
    root-sum-square, exactly as the authors' UReal library does (Bertoa et al., SoSyM 2020; Java
    file ``uDataTypes/UReal.java`` in atenearesearchgroup/uncertainty-mitigation-dts). Its rules,
    quirks included:

    * a ± b: σ² = σa² + σb², except ``a - a`` (the same object) which is 0 ± 0;
    * a · b: σ² = b²σa² + a²σb²;
    * a / b: if b is a: 1 ± 0; if σb = 0: σ = |σa / b|; if σa = 0: σ = σb / b² — *without* the
      factor |a| (a UReal quirk: right only for a = 1, which is how the incubator model uses it);
      otherwise σ² = σa²/|b| + a²σb²/b⁴ (a second UReal quirk: the first term should be σa²/b²).

``"linear"``
    First-order propagation that tracks correlations: a value is x + Σ_k d_k ε_k over independent
    standard normal sources ε_k, and every operation propagates the sensitivities d_k with its exact
    derivative. ``x - x`` is exactly 0 ± 0, and so is ``(x + y) - y - x``.

Comparisons return :class:`UBool` (a probability per element). P(X < c) for a crisp c is the exact
normal CDF Φ((c - x)/σ). P(X < Y) for two uncertain values is, by default, the exact Gaussian
answer Φ((μY - μX)/σ(Y - X)) (2.0±0.3 < 2.5±0.25 gives 0.900); ``method="crossing"`` gives the
authors' crossing-point semantics of UReal.calculate() (0.639 for that example). The paper's text
(Sec. 2.1) quotes 0.893 for the same example: neither formula gives that number.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal, Union, cast

import numpy as np

from twinbench.core import arith
from twinbench.core.errors import TwinbenchError

Semantics = Literal["paper", "linear"]
SEMANTICS: tuple[str, ...] = ("paper", "linear")
ComparisonMethod = Literal["exact", "crossing"]
Crisp = Union[float, int, np.ndarray]

_PairOp = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
# The UReal kernels of core.arith, uncompiled: annotated for scalars, they broadcast over arrays.
_U_ADD = cast(_PairOp, arith.u_add.py_func)
_U_SUB = cast(_PairOp, arith.u_sub.py_func)
_U_MUL = cast(_PairOp, arith.u_mul.py_func)


def _check_sigma(sigma: np.ndarray) -> np.ndarray:
    if np.any(np.isnan(sigma)):
        raise TwinbenchError("sigma contains NaN")
    if np.any(sigma < 0):
        raise TwinbenchError(f"sigma must be >= 0, got {float(np.min(sigma))}")
    return sigma


def _check_x(x: np.ndarray) -> np.ndarray:
    if np.any(np.isnan(x)):
        raise TwinbenchError("value contains NaN")
    return x


class UBool:
    """An uncertain boolean: the probability (confidence) that a proposition holds, per element.

    Logic follows the authors' UBoolean under independence: a & b = c_a c_b,
    a | b = c_a + c_b - c_a c_b, ~a = 1 - c_a.
    """

    __slots__ = ("confidence",)

    def __init__(self, confidence: np.ndarray | float) -> None:
        self.confidence = np.clip(np.asarray(confidence, dtype=float), 0.0, 1.0)

    def __and__(self, other: UBool) -> UBool:
        return UBool(self.confidence * other.confidence)

    def __or__(self, other: UBool) -> UBool:
        return UBool(self.confidence + other.confidence - self.confidence * other.confidence)

    def __invert__(self) -> UBool:
        return UBool(1.0 - self.confidence)

    def holds(self, level: float) -> np.ndarray:
        """True where the confidence reaches ``level`` (the controller's test c ≥ level)."""
        out: np.ndarray = self.confidence >= level
        return out

    def __repr__(self) -> str:
        return f"UBool({self.confidence!r})"


class Uncertain:
    """Common interface of both semantics: ``x`` (mean) and ``sigma`` (standard uncertainty)."""

    semantics: str

    if TYPE_CHECKING:  # arithmetic every semantics implements (declared for the type checker only)

        def __add__(self, other: Any) -> Uncertain: ...
        def __sub__(self, other: Any) -> Uncertain: ...
        def __mul__(self, other: Any) -> Uncertain: ...

    @property
    def x(self) -> np.ndarray:  # pragma: no cover - overridden
        raise AttributeError

    @property
    def sigma(self) -> np.ndarray:  # pragma: no cover - overridden
        raise AttributeError

    # Comparisons -------------------------------------------------------------------------
    def __lt__(self, other: Uncertain | Crisp) -> UBool:  # type: ignore[misc]  # ndarray's reflected comparison overlaps
        return prob_lt(self, other)

    def __le__(self, other: Uncertain | Crisp) -> UBool:  # type: ignore[misc]  # ndarray's reflected comparison overlaps
        return prob_le(self, other)

    def __gt__(self, other: Uncertain | Crisp) -> UBool:  # type: ignore[misc]  # ndarray's reflected comparison overlaps
        return prob_lt(other, self)

    def __ge__(self, other: Uncertain | Crisp) -> UBool:  # type: ignore[misc]  # ndarray's reflected comparison overlaps
        return prob_le(other, self)

    __hash__ = object.__hash__

    def __repr__(self) -> str:
        return f"{type(self).__name__}(x={self.x!r}, sigma={self.sigma!r})"


class PaperUncertain(Uncertain):
    """x ± σ with the UReal (independent, root-sum-square) rules; see the module docstring."""

    semantics = "paper"
    __slots__ = ("_sigma", "_x")

    def __init__(self, x: np.ndarray | float, sigma: np.ndarray | float) -> None:
        self._x = _check_x(np.asarray(x, dtype=float))
        self._sigma = _check_sigma(np.abs(np.asarray(sigma, dtype=float)) + np.zeros_like(self._x))

    @property
    def x(self) -> np.ndarray:
        return self._x

    @property
    def sigma(self) -> np.ndarray:
        return self._sigma

    @staticmethod
    def _parts(v: PaperUncertain | Crisp) -> tuple[np.ndarray, np.ndarray]:
        if isinstance(v, PaperUncertain):
            return v._x, v._sigma
        if isinstance(v, Uncertain):
            raise TypeError("cannot mix 'paper' and 'linear' uncertain values")
        x = np.asarray(v, dtype=float)
        return x, np.zeros_like(x)

    def __add__(self, other: PaperUncertain | Crisp) -> PaperUncertain:
        bx, bs = self._parts(other)
        return PaperUncertain(*_U_ADD(self._x, self._sigma, bx, bs))

    __radd__ = __add__

    def __sub__(self, other: PaperUncertain | Crisp) -> PaperUncertain:
        bx, bs = self._parts(other)
        if other is self:  # UReal.minus: r == this -> 0 ± 0
            return PaperUncertain(self._x - bx, np.zeros_like(self._x))
        return PaperUncertain(*_U_SUB(self._x, self._sigma, bx, bs))

    def __rsub__(self, other: Crisp) -> PaperUncertain:
        ax, asg = self._parts(other)
        return PaperUncertain(*_U_SUB(ax, asg, self._x, self._sigma))

    def __mul__(self, other: PaperUncertain | Crisp) -> PaperUncertain:
        bx, bs = self._parts(other)
        return PaperUncertain(*_U_MUL(self._x, self._sigma, bx, bs))

    __rmul__ = __mul__

    @staticmethod
    def _divide(ax: np.ndarray, asg: np.ndarray, bx: np.ndarray, bs: np.ndarray) -> PaperUncertain:
        if np.any(np.asarray(bx) == 0.0):
            raise ZeroDivisionError("uncertain division by a value with mean 0")
        return PaperUncertain(*arith.u_div_arrays(ax, asg, bx, bs))

    def __truediv__(self, other: PaperUncertain | Crisp) -> PaperUncertain:
        if other is self:  # UReal.divideBy: r == this -> 1 ± 0
            return PaperUncertain(np.ones_like(self._x), np.zeros_like(self._x))
        bx, bs = self._parts(other)
        return self._divide(self._x, self._sigma, bx, bs)

    def __rtruediv__(self, other: Crisp) -> PaperUncertain:
        ax, asg = self._parts(other)
        return self._divide(ax, asg, self._x, self._sigma)

    def __neg__(self) -> PaperUncertain:
        return PaperUncertain(-self._x, self._sigma)

    def __getitem__(self, index: Any) -> PaperUncertain:
        return PaperUncertain(self._x[index], self._sigma[index])


class LinearUncertain(Uncertain):
    """x + Σ_k d_k ε_k with independent standard normal sources ε_k (first-order, correlated).

    ``sensitivities`` maps a source token (any hashable, unique per independent input) to the array
    d_k of that source's coefficient, broadcastable to ``x``.
    """

    semantics = "linear"
    __slots__ = ("_x", "sensitivities")

    def __init__(self, x: np.ndarray | float, sensitivities: dict[object, np.ndarray]) -> None:
        self._x = _check_x(np.asarray(x, dtype=float))
        self.sensitivities = {k: np.asarray(v, dtype=float) for k, v in sensitivities.items()}

    @classmethod
    def independent(cls, x: np.ndarray | float, sigma: np.ndarray | float) -> LinearUncertain:
        """A fresh value with its own independent source: x ± σ."""
        xs = np.asarray(x, dtype=float)
        sig = _check_sigma(np.abs(np.asarray(sigma, dtype=float)) + np.zeros_like(xs))
        return cls(xs, {object(): sig})

    @property
    def x(self) -> np.ndarray:
        return self._x

    @property
    def sigma(self) -> np.ndarray:
        var = np.zeros_like(self._x)
        for d in self.sensitivities.values():
            var = var + d * d
        out: np.ndarray = np.sqrt(var)
        return out

    @staticmethod
    def _parts(v: LinearUncertain | Crisp) -> tuple[np.ndarray, dict[object, np.ndarray]]:
        if isinstance(v, LinearUncertain):
            return v._x, v.sensitivities
        if isinstance(v, Uncertain):
            raise TypeError("cannot mix 'paper' and 'linear' uncertain values")
        return np.asarray(v, dtype=float), {}

    @staticmethod
    def _combine(
        wa: np.ndarray | float, sa: dict[object, np.ndarray], wb: np.ndarray | float, sb: dict[object, np.ndarray]
    ) -> dict[object, np.ndarray]:
        """wa * sa + wb * sb, source by source."""
        out = {k: wa * d for k, d in sa.items()}
        for k, d in sb.items():
            out[k] = out[k] + wb * d if k in out else wb * d
        return out

    def __add__(self, other: LinearUncertain | Crisp) -> LinearUncertain:
        bx, bs = self._parts(other)
        return LinearUncertain(self._x + bx, self._combine(1.0, self.sensitivities, 1.0, bs))

    __radd__ = __add__

    def __sub__(self, other: LinearUncertain | Crisp) -> LinearUncertain:
        bx, bs = self._parts(other)
        return LinearUncertain(self._x - bx, self._combine(1.0, self.sensitivities, -1.0, bs))

    def __rsub__(self, other: Crisp) -> LinearUncertain:
        return (-self) + other

    def __mul__(self, other: LinearUncertain | Crisp) -> LinearUncertain:
        bx, bs = self._parts(other)
        return LinearUncertain(self._x * bx, self._combine(bx, self.sensitivities, self._x, bs))

    __rmul__ = __mul__

    def __truediv__(self, other: LinearUncertain | Crisp) -> LinearUncertain:
        bx, bs = self._parts(other)
        if np.any(bx == 0.0):
            raise ZeroDivisionError("uncertain division by a value with mean 0")
        x = self._x / bx
        return LinearUncertain(x, self._combine(1.0 / bx, self.sensitivities, -x / bx, bs))

    def __rtruediv__(self, other: Crisp) -> LinearUncertain:
        if np.any(self._x == 0.0):
            raise ZeroDivisionError("uncertain division by a value with mean 0")
        ax = np.asarray(other, dtype=float)
        x = ax / self._x
        return LinearUncertain(x, self._combine(-x / self._x, self.sensitivities, 0.0, {}))

    def __neg__(self) -> LinearUncertain:
        return LinearUncertain(-self._x, {k: -d for k, d in self.sensitivities.items()})

    def __getitem__(self, index: Any) -> LinearUncertain:
        shape = self._x.shape
        return LinearUncertain(
            self._x[index], {k: np.broadcast_to(d, shape)[index] for k, d in self.sensitivities.items()}
        )


def uncertain(x: np.ndarray | float, sigma: np.ndarray | float, semantics: Semantics = "paper") -> Uncertain:
    """An uncertain array x ± σ in the named semantics (``"paper"`` or ``"linear"``).

    Negative or NaN σ, or a NaN x, raise :class:`~twinbench.core.errors.TwinbenchError`.
    """
    if semantics == "paper":
        return PaperUncertain(x, _check_sigma(np.asarray(sigma, dtype=float)))
    if semantics == "linear":
        return LinearUncertain.independent(x, _check_sigma(np.asarray(sigma, dtype=float)))
    raise TwinbenchError(f"unknown semantics {semantics!r} (known: {', '.join(SEMANTICS)})")


def _as_uncertain_like(v: Uncertain | Crisp, like: Uncertain) -> Uncertain:
    if isinstance(v, Uncertain):
        return v
    x = np.asarray(v, dtype=float)
    return PaperUncertain(x, 0.0) if like.semantics == "paper" else LinearUncertain(x, {})


def _difference(a: Uncertain | Crisp, b: Uncertain | Crisp) -> tuple[np.ndarray, np.ndarray]:
    """Mean and σ of a - b in the operands' semantics (so correlations count in 'linear')."""
    if not isinstance(a, Uncertain) and not isinstance(b, Uncertain):
        d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
        return d, np.zeros_like(d)
    like = a if isinstance(a, Uncertain) else b
    assert isinstance(like, Uncertain)
    d = _as_uncertain_like(a, like) - _as_uncertain_like(b, like)
    return d.x, d.sigma


def _crossing(a: Uncertain | Crisp, b: Uncertain | Crisp) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lt, eq, gt) of UReal.calculate(): the crossing points of the two normal densities.

    Reproduces the authors' Java semantics with the exact normal CDF in place of their
    Abramowitz–Stegun approximation (difference < 1e-7).
    """
    ax, asg = (a.x, a.sigma) if isinstance(a, Uncertain) else (np.asarray(a, float), np.zeros(np.shape(a)))
    bx, bsg = (b.x, b.sigma) if isinstance(b, Uncertain) else (np.asarray(b, float), np.zeros(np.shape(b)))
    ax, asg, bx, bsg = np.broadcast_arrays(ax, asg, bx, bsg)
    swap = ax > bx
    m1, m2 = np.where(swap, bx, ax), np.where(swap, ax, bx)
    s1, s2 = np.where(swap, bsg, asg), np.where(swap, asg, bsg)

    def cdf(z: np.ndarray, mu: np.ndarray, s: np.ndarray) -> np.ndarray:
        return arith.prob_le_arrays(mu, s, z)

    lt = np.zeros(m1.shape)
    eq = np.zeros(m1.shape)
    gt = np.zeros(m1.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        crisp = (s1 == 0) & (s2 == 0)
        lt = np.where(crisp, (m1 < m2).astype(float), lt)
        eq = np.where(crisp, (m1 == m2).astype(float), eq)
        only2 = (s1 == 0) & (s2 > 0)
        p = cdf(m1, m2, s2)
        lt, gt = np.where(only2, 1 - p, lt), np.where(only2, p, gt)
        only1 = (s2 == 0) & (s1 > 0)
        p = cdf(m2, m1, s1)
        lt, gt = np.where(only1, p, lt), np.where(only1, 1 - p, gt)
        equal = (s1 == s2) & (s1 > 0)
        cross = (m1 + m2) / 2
        p = cdf(cross, m1, s1) - cdf(cross, m2, s2)
        lt, eq = np.where(equal, p, lt), np.where(equal, 1 - p, eq)
        general = (s1 > 0) & (s2 > 0) & (s1 != s2)
        root = np.sqrt((m1 - m2) ** 2 - 2.0 * (s1 * s1 - s2 * s2) * np.log(s2 / s1))
        den = s1 * s1 - s2 * s2
        c_a = -(-m2 * s1 * s1 + m1 * s2 * s2 + s1 * s2 * root) / den
        c_b = (m2 * s1 * s1 - m1 * s2 * s2 + s1 * s2 * root) / den
        c1, c2 = np.minimum(c_a, c_b), np.maximum(c_a, c_b)
        narrow = s1 < s2
        gt_n = cdf(c1, m2, s2) - cdf(c1, m1, s1)
        lt_n = (1 - cdf(c2, m2, s2)) - (1 - cdf(c2, m1, s1))
        eq_n = cdf(c1, m1, s1) + (1 - cdf(c2, m1, s1)) + cdf(c2, m2, s2) - cdf(c1, m2, s2)
        lt_w = cdf(c1, m1, s1) - cdf(c1, m2, s2)
        gt_w = (1 - cdf(c2, m1, s1)) - (1 - cdf(c2, m2, s2))
        eq_w = cdf(c1, m2, s2) + (1 - cdf(c2, m2, s2)) + cdf(c2, m1, s1) - cdf(c1, m1, s1)
        lt = np.where(general, np.where(narrow, lt_n, lt_w), lt)
        gt = np.where(general, np.where(narrow, gt_n, gt_w), gt)
        eq = np.where(general, np.where(narrow, eq_n, eq_w), eq)
    return np.where(swap, gt, lt), eq, np.where(swap, lt, gt)


def prob_lt(a: Uncertain | Crisp, b: Uncertain | Crisp, method: ComparisonMethod = "exact") -> UBool:
    """P(a < b). ``exact``: Φ(-(μ_{a-b}) / σ_{a-b}); ``crossing``: the authors' UReal.lt()."""
    if method == "crossing":
        return UBool(_crossing(a, b)[0])
    if method != "exact":
        raise TwinbenchError(f"unknown comparison method {method!r} (known: exact, crossing)")
    d, s = _difference(a, b)
    return UBool(arith.prob_lt_arrays(d, s, 0.0))


def prob_le(a: Uncertain | Crisp, b: Uncertain | Crisp, method: ComparisonMethod = "exact") -> UBool:
    """P(a ≤ b): as :func:`prob_lt` (equal for σ > 0); crisp ties count as true; crossing: lt + eq."""
    if method == "crossing":
        lt, eq, _ = _crossing(a, b)
        return UBool(lt + eq)
    if method != "exact":
        raise TwinbenchError(f"unknown comparison method {method!r} (known: exact, crossing)")
    d, s = _difference(a, b)
    return UBool(arith.prob_le_arrays(d, s, 0.0))


def fuse_arrays(xp: np.ndarray, sp: np.ndarray, xd: np.ndarray, sd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse-variance fusion of two independent estimates (paper, Sec. 4.2), elementwise:

    x = (σd² xp + σp² xd) / (σp² + σd²),  σ² = σp² σd² / (σp² + σd²).

    Where one σ is 0 the result is exactly that value (σ = 0); where both are, the plain mean.
    The one definition is :func:`twinbench.core.arith.fuse`.
    """
    return arith.fuse_arrays(xp, sp, xd, sd)


def fuse(physical: Uncertain, digital: Uncertain) -> Uncertain:
    """Inverse-variance fused value of the physical and the digital twin (see :func:`fuse_arrays`).

    In ``paper`` semantics the result is a fresh independent value, as in the reference.
    In ``linear`` semantics it is the weighted sum w·p + (1 - w)·d with w = σd²/(σp² + σd²), so the
    result keeps its correlation with both inputs (for independent inputs its σ is the formula's).
    """
    if physical.semantics != digital.semantics:
        raise TypeError("cannot fuse values of different semantics")
    x, sigma = fuse_arrays(physical.x, physical.sigma, digital.x, digital.sigma)
    if isinstance(physical, PaperUncertain):
        return PaperUncertain(x, sigma)
    w = arith.fuse_weighted_arrays(0.0, digital.sigma**2, 0.0, physical.sigma**2)[2]
    fused: Uncertain = physical * w + digital * (1.0 - w)
    return fused


def consistency_arrays(xa: np.ndarray, sa: np.ndarray, xb: np.ndarray, sb: np.ndarray, k: float = 2.0) -> np.ndarray:
    """Degree of consistency of [xa ± k σa] and [xb ± k σb] (paper, Sec. 4.3, operator ≎),
    elementwise: 1 if one interval contains the other, 0 if they are disjoint (or only touch),
    otherwise |intersection| / |union|. The one definition is :func:`twinbench.core.arith.consistency_degree`.
    """
    return arith.consistency_arrays(xa, sa, xb, sb, k)


def consistency(a: Uncertain, b: Uncertain, k: float = 2.0) -> np.ndarray:
    """Degree of consistency a ≎ b with the ±kσ intervals (see :func:`consistency_arrays`)."""
    if k < 0 or k != k:
        raise TwinbenchError(f"consistency k must be >= 0, got {k!r}")
    return consistency_arrays(a.x, a.sigma, b.x, b.sigma, k)
