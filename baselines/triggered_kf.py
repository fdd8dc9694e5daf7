"""Event-triggered and periodic Kalman filters: the BKF that takes the reading only sometimes.

Each filter runs the model and noise of :mod:`twinbench.baselines.batch_kf` (same (K1)-(K3),
same functions): it predicts at every tick and applies the update (K2)-(K3) only where its
trigger fires. A tick where the update is applied is a sync (``synced``); elsewhere the
posterior is the prior (x = x⁻, P = P⁻), unless a trigger defines a "silent" update (below).
Triggers, with x⁻, P⁻ the prior at tick k and y_k the reading (scalar, H = [1, 0]):

VKF  variance-triggered (Trimpe & D'Andrea, "Event-based state estimation with variance-based
     triggering", IEEE TAC 59(12), 2014): update iff ``H P⁻ Hᵀ = P⁻₀₀ ≥ threshold_c2`` (°C²).   (T1)
     Choice: the trigger is on the *state* prediction variance of T, without R. Trimpe &
     D'Andrea trigger on the variance of the measurement prediction, var[y_k | I_{k−1}] =
     H P⁻ Hᵀ + R; with R constant the two rules are the same family, δ_TD = threshold_c2 + R.
     Without R the threshold is directly comparable with MDTS's rule σ_T > limit (threshold_c2
     = limit²), and 0 means "every tick". The decision needs no reading; P⁻ depends on the data
     only weakly here, through Q_param(x, u) of (M3) evaluated at the posterior mean.
IKF  innovation-triggered, send-on-delta: update iff ``|y_k − H x⁻| ≥ delta_c`` (°C).          (T2)
     Plain by default: no update when not triggered. Option ``no_news_update``: the
     "no news is information" correction of Wu, Jia, Johansson & Shi ("Event-based sensor data
     scheduling: trade-off between communication rate and estimation quality", IEEE TAC 58(4),
     2013, Theorem 2), under their Gaussian approximation of the prior: when not triggered the
     filter knows |ε| ≤ δ_n, ε = (y − H x⁻)/√S, δ_n = delta_c/√S, S = H P⁻ Hᵀ + R, so

        x = x⁻,   P = P⁻ − β(δ_n) P⁻ Hᵀ S⁻¹ H P⁻,
        β(δ) = √(2/π) δ e^{−δ²/2} / (1 − 2 Q(δ)) = 1 − Var[ε | |ε| ≤ δ]  (ε ~ N(0, 1))          (T3)

     (β → 1 as δ → 0: a full update of the variance; β → 0 as δ → ∞: no information). Not a sync.
PKF  periodic: update at ticks k with (k + 1) mod N = 0 (the N-th, 2N-th, ... reading, N =
     ``period_ticks``); N = 1 is the BKF.                                                   (T4)

All triggers use "≥" so that threshold 0 (N = 1) is exactly the per-step BKF: the update is
computed for every run and selected with ``np.where``, so the arithmetic of the taken updates is
the BKF's to the last bit. An infinite threshold (a period longer than the run) never updates:
the filter is the open-loop prediction of the model. ``innovation_var`` is always S (the
detectors' input), ``prior_x`` / ``prior_sigma`` the prior's T and √P⁻₀₀.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from scipy.special import erf

from twinbench.baselines import batch_kf
from twinbench.baselines.batch_kf import BatchKF
from twinbench.baselines.model import KFConfig
from twinbench.core.errors import TwinbenchError
from twinbench.estimators.base import KnownInputs, TickEstimate, heater_of
from twinbench.system.scenario import Scenario

TRIGGERED: tuple[str, ...] = ("VKF", "IKF", "PKF")
"""Names of the triggered filters (approaches.APPROACHES keys)."""


def _threshold(name: str, value: float) -> float:
    """A trigger threshold: a number >= 0, +inf allowed (never triggers); else a one-line error."""
    if isinstance(value, bool):
        raise TwinbenchError(f"{name} must be a number >= 0, got {value!r}")
    number = float(value)
    if number != number or number < 0.0:
        raise TwinbenchError(f"{name} must be a number >= 0 (inf: never), got {value!r}")
    return number


class Trigger(Protocol):
    """When a filter takes the reading, and what it learns when it does not."""

    def fires(self, prior_var_t: np.ndarray, innovation: np.ndarray, tick: int) -> np.ndarray:
        """(n,) bool: take the reading at this tick."""
        ...

    def silent(self, p_prior: np.ndarray, s: np.ndarray) -> np.ndarray:
        """P of the runs that did not take the reading (the prior's P, or a corrected one)."""
        ...


@dataclass(frozen=True)
class VKFConfig:
    """Variance trigger (T1): update iff P⁻₀₀ ≥ ``threshold_c2``."""

    threshold_c2: float = 0.3**2
    """°C². Default (0.3 °C)²: the paper's MDTS reliability limit (Secs. 4.2, 5.1) squared, so the
    default VKF syncs on the same σ_T rule as the paper's MDTS (its filter's σ, not the twin's)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "threshold_c2", _threshold("threshold_c2", self.threshold_c2))

    def fires(self, prior_var_t: np.ndarray, innovation: np.ndarray, tick: int) -> np.ndarray:
        return prior_var_t >= self.threshold_c2

    def silent(self, p_prior: np.ndarray, s: np.ndarray) -> np.ndarray:
        return p_prior


def no_news_beta(delta_n: np.ndarray) -> np.ndarray:
    """β(δ) of (T3) for normalised thresholds δ >= 0: 1 − Var[ε | |ε| ≤ δ], ε ~ N(0, 1).

    1 − 2 Q(δ) = erf(δ/√2). Limits taken exactly: β(0) = 1, β(δ) = 0 once e^{−δ²/2} underflows.
    """
    d = np.asarray(delta_n, dtype=float)
    small = d < 1e-6
    big = d > 38.0
    safe = np.where(small | big, 1.0, d)
    beta = math.sqrt(2.0 / math.pi) * safe * np.exp(-0.5 * safe**2) / erf(safe / math.sqrt(2.0))
    return np.where(small, 1.0 - d**2 / 3.0, np.where(big, 0.0, beta))


@dataclass(frozen=True)
class IKFConfig:
    """Innovation trigger, send-on-delta (T2): update iff |y − H x⁻| ≥ ``delta_c``."""

    delta_c: float = 0.5
    """°C. Default 0.5 °C: the DS18S20's stated accuracy, ±0.5 °C (Maxim datasheet; the
    sensor half-width of :func:`twinbench.system.scenario.paper_scenario`), ≈ 2.4 σ_reading of the pair."""
    no_news_update: bool = False
    """True: apply Wu et al.'s variance correction (T3) at ticks without a trigger (default off:
    the plain send-on-delta filter)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "delta_c", _threshold("delta_c", self.delta_c))

    def fires(self, prior_var_t: np.ndarray, innovation: np.ndarray, tick: int) -> np.ndarray:
        return np.abs(innovation) >= self.delta_c

    def silent(self, p_prior: np.ndarray, s: np.ndarray) -> np.ndarray:
        if not self.no_news_update:
            return p_prior
        beta = no_news_beta(self.delta_c / np.sqrt(s))
        col = p_prior[:, :, 0]
        return p_prior - (beta / s)[:, None, None] * col[:, :, None] * col[:, None, :]


@dataclass(frozen=True)
class PKFConfig:
    """Periodic update (T4): at ticks k with (k + 1) mod ``period_ticks`` = 0."""

    period_ticks: int = 10
    """Control ticks between updates (10: one every 30 s at the paper's 3 s period)."""

    def __post_init__(self) -> None:
        n = self.period_ticks
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise TwinbenchError(f"period_ticks must be a whole number >= 1, got {n!r}")

    def fires(self, prior_var_t: np.ndarray, innovation: np.ndarray, tick: int) -> np.ndarray:
        return np.full(prior_var_t.shape, (tick + 1) % int(self.period_ticks) == 0)

    def silent(self, p_prior: np.ndarray, s: np.ndarray) -> np.ndarray:
        return p_prior


class TriggeredState(NamedTuple):
    """Posterior of every run (x (n, 2), P (n, 2, 2)) and the index of the next tick."""

    x: np.ndarray
    p: np.ndarray
    tick: int


@dataclass(frozen=True)
class TriggeredKF:
    """A BKF that updates where ``trigger`` fires (TickEstimator protocol)."""

    kf: BatchKF
    """The per-step filter whose model, noise and (K1)-(K3) are used."""
    trigger: VKFConfig | IKFConfig | PKFConfig | RowTrigger
    name: str
    uncertainty_aware: bool = True
    fuse_output: bool = False
    """True: the controller gets the update with the current reading at *every* tick, while the
    filter's state takes it only where the trigger fires — MDTS's pattern (fuse every tick, sync
    on demand) done as a Kalman filter: the like-for-like comparator of MDTS at equal syncs."""

    def init(self, n_runs: int) -> TriggeredState:
        x, p = self.kf.init(n_runs)
        return TriggeredState(x, p, 0)

    def step(
        self, state: TriggeredState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[TriggeredState, TickEstimate]:
        heater = heater_of(inputs)
        x, p, tick = state
        if interval_s > 0:
            m = self.kf.model_for(interval_s)
            x, p = batch_kf.predict(x, p, m.inputs(heater), m)
        z = np.asarray(reading, dtype=float)
        prior_x = x[:, 0].copy()
        prior_var = p[:, 0, 0].copy()
        x_up, p_up, s = batch_kf.update(x, p, z, self.kf.model.r_c2)
        fire = np.asarray(self.trigger.fires(prior_var, z - prior_x, tick), dtype=bool)
        x_new = np.where(fire[:, None], x_up, x)
        p_new = np.where(fire[:, None, None], p_up, self.trigger.silent(p, s))
        out_x, out_p = (x_up, p_up) if self.fuse_output else (x_new, p_new)
        est = TickEstimate(
            x=out_x[:, 0].copy(),
            sigma=np.sqrt(out_p[:, 0, 0]),
            synced=fire,
            prior_x=prior_x,
            prior_sigma=np.sqrt(prior_var),
            innovation_var=s,
        )
        return TriggeredState(x_new, p_new, tick + 1), est


@dataclass(frozen=True)
class RowTrigger:
    """The triggers of several filters side by side: row i fires by (T1), (T2) or (T4) with its
    own threshold (:func:`stack`). Every comparison is the single filter's, element by element,
    so each row block's numbers are those of its filter run alone, to the last bit."""

    vkf_threshold_c2: np.ndarray
    """(n_rows,) (T1) thresholds, +inf on rows of other kinds."""
    ikf_delta_c: np.ndarray
    """(n_rows,) (T2) thresholds, +inf on rows of other kinds."""
    pkf_period_ticks: np.ndarray
    """(n_rows,) int64 (T4) periods, 0 on rows of other kinds."""

    def fires(self, prior_var_t: np.ndarray, innovation: np.ndarray, tick: int) -> np.ndarray:
        periodic = self.pkf_period_ticks > 0
        due = (tick + 1) % np.where(periodic, self.pkf_period_ticks, 1) == 0
        return (prior_var_t >= self.vkf_threshold_c2) | (np.abs(innovation) >= self.ikf_delta_c) | (periodic & due)

    def silent(self, p_prior: np.ndarray, s: np.ndarray) -> np.ndarray:
        return p_prior


def _same_filter(a: BatchKF, b: BatchKF) -> bool:
    """The two BKFs have the same model and noise (field by field, arrays by value)."""
    if a.config != b.config:
        return False
    for f in dataclasses.fields(a.model):
        x, y = getattr(a.model, f.name), getattr(b.model, f.name)
        if not (np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y):
            return False
    return True


def stack(filters: list[TriggeredKF], n_runs: int) -> TriggeredKF:
    """One filter running ``filters`` side by side, ``n_runs`` rows each, in order (for
    :func:`twinbench.engines.harness.run_tick` with the run indices tiled ``len(filters)`` times,
    then :func:`twinbench.engines.harness.split`). All must share the BKF and ``fuse_output``; the
    IKF's "no news" update is not stacked."""
    if not filters:
        raise TwinbenchError("no filters to stack")
    first = filters[0]
    v, d, n = [], [], []
    for f in filters:
        if (
            not _same_filter(f.kf, first.kf)
            or f.fuse_output != first.fuse_output
            or f.uncertainty_aware != first.uncertainty_aware
        ):
            raise TwinbenchError(f"cannot stack {f.name} with {first.name}: different filter or output")
        t = f.trigger
        v.append(t.threshold_c2 if isinstance(t, VKFConfig) else math.inf)
        if isinstance(t, IKFConfig) and t.no_news_update:
            raise TwinbenchError("the IKF's no-news update is not stacked; run it alone")
        d.append(t.delta_c if isinstance(t, IKFConfig) else math.inf)
        n.append(int(t.period_ticks) if isinstance(t, PKFConfig) else 0)
    trig = RowTrigger(np.repeat(v, n_runs), np.repeat(d, n_runs), np.repeat(np.asarray(n, dtype=np.int64), n_runs))
    return TriggeredKF(first.kf, trig, "stacked", first.uncertainty_aware, first.fuse_output)


def vkf(scenario: Scenario, threshold_c2: float, config: KFConfig | None = None) -> TriggeredKF:
    """The VKF with threshold ``threshold_c2`` (°C², inf: never) — for sweeps."""
    return TriggeredKF(batch_kf.make_batch_kf(scenario, config), VKFConfig(threshold_c2), "VKF")


def ikf(
    scenario: Scenario, delta_c: float, config: KFConfig | None = None, no_news_update: bool = False
) -> TriggeredKF:
    """The IKF with threshold ``delta_c`` (°C, inf: never) — for sweeps."""
    return TriggeredKF(batch_kf.make_batch_kf(scenario, config), IKFConfig(delta_c, no_news_update), "IKF")


def pkf(scenario: Scenario, period_ticks: int, config: KFConfig | None = None) -> TriggeredKF:
    """The PKF updating every ``period_ticks`` ticks — for sweeps."""
    return TriggeredKF(batch_kf.make_batch_kf(scenario, config), PKFConfig(period_ticks), "PKF")


def vkf_fused(scenario: Scenario, threshold_c2: float, config: KFConfig | None = None) -> TriggeredKF:
    """The VKF whose output fuses the current reading at every tick (``fuse_output``) — for sweeps."""
    return TriggeredKF(batch_kf.make_batch_kf(scenario, config), VKFConfig(threshold_c2), "VKF-F", fuse_output=True)


def make_vkf_fused(scenario: Scenario) -> TriggeredKF:
    """The VKF-F approach (factory of ``approaches.APPROACHES['VKF-F']``), default threshold."""
    return vkf_fused(scenario, VKFConfig().threshold_c2)


def make_vkf(scenario: Scenario) -> TriggeredKF:
    """The VKF approach (factory of ``approaches.APPROACHES['VKF']``), default threshold."""
    return vkf(scenario, VKFConfig().threshold_c2)


def make_ikf(scenario: Scenario) -> TriggeredKF:
    """The IKF approach (factory of ``approaches.APPROACHES['IKF']``), default δ, plain."""
    return ikf(scenario, IKFConfig().delta_c)


def make_pkf(scenario: Scenario) -> TriggeredKF:
    """The PKF approach (factory of ``approaches.APPROACHES['PKF']``), default period."""
    return pkf(scenario, PKFConfig().period_ticks)


@dataclass(frozen=True)
class TriggerSettings:
    """The thresholds of all three filters in one record (experiment files' ``[triggers]``)."""

    vkf_threshold_c2: float = VKFConfig().threshold_c2
    """VKF threshold, °C² (T1)."""
    ikf_delta_c: float = IKFConfig().delta_c
    """IKF threshold, °C (T2)."""
    pkf_period_ticks: int = PKFConfig().period_ticks
    """PKF period, ticks (T4)."""

    def __post_init__(self) -> None:
        VKFConfig(self.vkf_threshold_c2)
        IKFConfig(self.ikf_delta_c)
        PKFConfig(self.pkf_period_ticks)


def build(name: str, scenario: Scenario, settings: TriggerSettings) -> TriggeredKF:
    """The triggered filter ``name`` (VKF, IKF or PKF) with the thresholds of ``settings``."""
    if name == "VKF":
        return vkf(scenario, settings.vkf_threshold_c2)
    if name == "IKF":
        return ikf(scenario, settings.ikf_delta_c)
    if name == "PKF":
        return pkf(scenario, settings.pkf_period_ticks)
    raise TwinbenchError(f"{name!r} is not a triggered filter (known: {', '.join(TRIGGERED)})")
