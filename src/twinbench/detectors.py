"""Fault detectors: one interface, one alarm semantics.

Every detector looks, at each control tick, at the model's prediction of the box temperature
(x⁻ ± σ⁻: the twin's T for UADT/MDTS, the prior for a Kalman filter), the reading y ± σ_y, and
the innovation variance S the approach assigns to ν = y − x⁻. In closed loop an alarm *latches*:
the controller goes to its safe state (heater off) until the end of the run, and MDTS stops fusing
and resetting.

* ``consistency`` (paper Sec. 4.3–4.4): degree (x⁻ ± Kσ⁻) ≎ (y ± Kσ_y) ≤ R for n consecutive
  ticks. Paper: K = 2, R = 0.05. Variant ``consistency-authors``: K = 3, R = 0.1, 5 consecutive
  (``MitigatedControlFailureComparisonRun.java`` in atenearesearchgroup/uncertainty-mitigation-dts).
* ``nis``: ν²/S above the χ²(1) gate (default its 0.99 quantile, 6.635) for n consecutive ticks.
* ``cusum``: two-sided CUSUM on z = ν/√S (Page 1954): g⁺ = max(0, g⁺ + z − k),
  g⁻ = max(0, g⁻ − z − k); alarm when either exceeds h.

The per-tick logic is :func:`detector_tick`, compiled, and shared by both engines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.stats import chi2

from twinbench.arith import consistency_degree
from twinbench.errors import TwinbenchError, require_non_negative, require_positive

NONE, CONSISTENCY, NIS, CUSUM = 0, 1, 2, 3


@dataclass(frozen=True)
class Detector:
    """A detector: its kind and three parameters (meaning per kind, see :func:`make`)."""

    name: str
    kind: int
    p1: float
    p2: float
    n_consecutive: int

    def __post_init__(self) -> None:
        if int(self.n_consecutive) != self.n_consecutive or self.n_consecutive < 1:
            raise TwinbenchError(f"detector {self.name}: n_consecutive must be a whole number >= 1")


def consistency(k: float = 2.0, r: float = 0.05, n_consecutive: int = 5, name: str = "consistency") -> Detector:
    """The paper's consistency detector: degree ≤ ``r`` with ±``k``σ intervals, n ticks in a row.

    Paper: K = 2, R = 0.05 (Sec. 4.3). n = 5 as in the authors' failure run.
    """
    require_positive("consistency k", k)
    if not 0.0 <= r < 1.0:
        raise TwinbenchError(f"consistency r must be in [0, 1), got {r!r}")
    return Detector(name, CONSISTENCY, float(k), float(r), int(n_consecutive))


def nis(gate: float = float(chi2.ppf(0.99, 1)), n_consecutive: int = 3, name: str = "nis") -> Detector:
    """NIS ν²/S above ``gate`` (default χ²₁ 0.99 quantile = 6.635) for n consecutive ticks."""
    require_positive("nis gate", gate)
    return Detector(name, NIS, float(gate), 0.0, int(n_consecutive))


def cusum(h: float = 8.0, drift: float = 0.5, name: str = "cusum") -> Detector:
    """Two-sided CUSUM on the normalised innovation, threshold ``h``, allowance ``drift`` (σ units).

    Defaults h = 8, k = 0.5: for white N(0, 1) normalised innovations this detects a 1σ mean shift
    with an in-control average run length of thousands of ticks (Montgomery, Introduction to
    Statistical Quality Control, Sec. 9.1). The twins' innovations here are not white N(0, 1)
    (MDTS: mean −0.11, variance 0.63, lag-1 correlation 0.24 — the twin's bias between resets), so
    on fault-free paper runs CUSUM false-alarms often: see ``twinbench reproduce failure``.
    """
    require_positive("cusum h", h)
    require_non_negative("cusum drift", drift)
    return Detector(name, CUSUM, float(h), float(drift), 1)


DETECTORS = {
    "consistency": lambda: consistency(),
    "consistency-authors": lambda: consistency(k=3.0, r=0.1, n_consecutive=5, name="consistency-authors"),
    "nis": lambda: nis(),
    "cusum": lambda: cusum(),
}
DETECTOR_DESCRIPTIONS = {
    "consistency": "paper: interval overlap degree (K=2) <= R=0.05 for 5 consecutive ticks",
    "consistency-authors": "authors' code: K=3, R=0.1, 5 consecutive ticks",
    "nis": "normalised innovation squared above the chi2(1) 0.99 gate for 3 consecutive ticks",
    "cusum": "two-sided CUSUM on normalised innovations, h=8, drift 0.5",
}


def detector(name: str) -> Detector:
    """The named detector at its default setting; a one-line error naming the known ones."""
    try:
        return DETECTORS[name]()
    except KeyError:
        raise TwinbenchError(f"unknown detector {name!r} (known: {', '.join(DETECTORS)})") from None


def no_detector() -> Detector:
    """The absent detector (never alarms)."""
    return Detector("none", NONE, 0.0, 0.0, 1)


@njit(cache=True, inline="always", error_model="numpy")
def detector_tick(
    kind: int, p1: float, p2: float, n_consecutive: int,
    prior_x: float, prior_sigma: float, reading: float, sigma_reading: float, innovation_var: float,
    count: int, g_pos: float, g_neg: float,
) -> tuple[bool, int, float, float]:
    """One tick of a detector: (alarm now, count, g⁺, g⁻). Non-finite signals count as no evidence."""
    if kind == NONE or not (math.isfinite(prior_x) and math.isfinite(reading)):
        return False, count, g_pos, g_neg
    if kind == CONSISTENCY:
        bad = consistency_degree(prior_x, prior_sigma, reading, sigma_reading, p1) <= p2
        count = count + 1 if bad else 0
        return count >= n_consecutive, count, g_pos, g_neg
    nu = reading - prior_x
    if not (innovation_var > 0.0):
        return False, count, g_pos, g_neg
    if kind == NIS:
        bad = nu * nu / innovation_var > p1
        count = count + 1 if bad else 0
        return count >= n_consecutive, count, g_pos, g_neg
    z = nu / math.sqrt(innovation_var)
    g_pos = max(0.0, g_pos + z - p2)
    g_neg = max(0.0, g_neg - z - p2)
    return (g_pos > p1 or g_neg > p1), count, g_pos, g_neg


@njit(cache=True, error_model="numpy")
def detector_batch(
    kind: int, p1: float, p2: float, n_consecutive: int,
    prior_x: np.ndarray, prior_sigma: np.ndarray, reading: np.ndarray, sigma_reading: float,
    innovation_var: np.ndarray, count: np.ndarray, g_pos: np.ndarray, g_neg: np.ndarray, alarm: np.ndarray,
) -> None:
    """:func:`detector_tick` for every run in place (the tick engine's call; serial: tiny work)."""
    for r in range(prior_x.shape[0]):
        a, c, gp, gn = detector_tick(
            kind, p1, p2, n_consecutive, prior_x[r], prior_sigma[r], reading[r], sigma_reading,
            innovation_var[r], count[r], g_pos[r], g_neg[r],
        )
        alarm[r] = a
        count[r] = c
        g_pos[r] = gp
        g_neg[r] = gn
