"""Fault detectors: one interface, one alarm semantics.

Every detector looks, at each control tick, at the model's prediction of the box temperature
(x⁻ ± σ⁻: the twin's T for UADT/MDTS, the prior for a Kalman filter), the reading y ± σ_y, and
the innovation variance S the approach assigns to ν = y − x⁻. In closed loop an alarm *latches*:
the controller goes to its safe state (heater off) until the end of the run, and MDTS stops fusing
and resetting.

* ``consistency`` (paper Secs. 4.3, 4.3.2): degree (x⁻ ± Kσ⁻) ≎ (y ± Kσ_y) ≤ R for n consecutive
  ticks. Paper: K = 2, R = 0.05. Variant ``consistency-authors``: K = 3, R = 0.1, 5 consecutive
  (``MitigatedControlFailureComparisonRun.java`` in atenearesearchgroup/uncertainty-mitigation-dts).
* ``nis``: ν²/S above the χ²(1) gate (default its 0.99 quantile, 6.635) for n consecutive ticks.
* ``cusum``: two-sided CUSUM on z = ν/√S (Page 1954): g⁺ = max(0, g⁺ + z − k),
  g⁻ = max(0, g⁻ − z − k); alarm when either exceeds h.
* ``upstream``: the incubator's deployed rule, |y − x⁺| ≥ 2 °C on 2 consecutive samples, x⁺ the
  Kalman posterior (:class:`UpstreamResidual`; per-tick approaches only, as ``trace-window``).

The per-tick logic of the built-ins is :func:`detector_tick`, compiled, and shared by every engine
(inside the lock-step and replay kernels, and through :meth:`Detector.step` in the tick engine).

Plug-in detectors (entry points of the group ``twinbench.detectors``, or a
``"package.module:factory"`` string; :data:`REGISTRY`) are plain Python objects with the
:class:`TickDetector` protocol over the run axis::

    state = det.init(n_runs)
    state, alarm = det.step(state, signals)     # signals: DetectorSignals; alarm: bool (n_runs,)

The registry wraps them in :class:`PluginDetector` (checked outputs, one-line errors). They run in
the per-tick engine (:func:`twinbench.engines.harness.run_tick`: every per-tick estimator, built-in or
plug-in) and in replay's Python loops (KF, UKF, plug-in estimators); the compiled paper-semantics
kernels (lock-step UADT/MDTS, replay's UADT/MDTS twins) run the built-in detectors only, and refuse
a plug-in with a one-line error (an experiment file simply does not pair them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, NamedTuple, Protocol

import numpy as np
from numba import njit

from twinbench.core import registry
from twinbench.core.arith import CONSISTENCY_K, CONSISTENCY_R, consistency_degree
from twinbench.core.arith import consistency_arrays as arith_consistency
from twinbench.core.errors import TwinbenchError, require_non_negative, require_positive

NONE, CONSISTENCY, NIS, CUSUM = 0, 1, 2, 3


@dataclass(frozen=True)
class DetectorSignals:
    """What a detector sees at one tick; arrays of shape (n_runs,)."""

    tick: int
    """Index of the control tick (or replay sample), from 0."""
    time_s: float
    """Time of the tick, s (replay: from the first sample)."""
    reading: np.ndarray
    """The averaged reading y, °C."""
    sigma_reading: float
    """σ_y of the reading, °C."""
    prior_x: np.ndarray
    """The model's prediction x⁻ of the box temperature before the reading (NaN: no model)."""
    prior_sigma: np.ndarray
    """σ⁻ of that prediction."""
    innovation_var: np.ndarray
    """S: the variance the approach assigns to ν = y − x⁻, °C²."""


class TickDetector(Protocol):
    """The detector protocol (see the module docstring); an alarm latches in closed loop."""

    def init(self, n_runs: int) -> Any:
        """The detector state of ``n_runs`` runs before the first tick."""
        ...

    def step(self, state: Any, signals: DetectorSignals) -> tuple[Any, np.ndarray]:
        """One tick: the new state and the alarm (bool, (n_runs,)) of every run."""
        ...


class BuiltinState(NamedTuple):
    """State of a built-in detector per run: consecutive count, CUSUM g⁺ and g⁻."""

    count: np.ndarray
    g_pos: np.ndarray
    g_neg: np.ndarray


class DetectorRule(NamedTuple):
    """A built-in detector's numbers as the compiled code takes them (:attr:`Detector.rule`)."""

    kind: int
    """CONSISTENCY, NIS or CUSUM (NONE: never alarms)."""
    p1: float
    """K (consistency), the gate (NIS), h (CUSUM)."""
    p2: float
    """r (consistency), the drift k (CUSUM)."""
    n_consecutive: int
    """Ticks in a row with evidence before an alarm (consistency, NIS)."""


@dataclass(frozen=True)
class Detector:
    """A built-in detector: its kind and three parameters (meaning per kind, see the factories)."""

    name: str
    kind: int
    p1: float
    p2: float
    n_consecutive: int

    def __post_init__(self) -> None:
        if int(self.n_consecutive) != self.n_consecutive or self.n_consecutive < 1:
            raise TwinbenchError(f"detector {self.name}: n_consecutive must be a whole number >= 1")

    @property
    def builtin(self) -> bool:
        return True

    @property
    def rule(self) -> DetectorRule:
        """Its kind and parameters for :func:`detector_batch`."""
        return DetectorRule(int(self.kind), float(self.p1), float(self.p2), int(self.n_consecutive))

    @property
    def threshold_name(self) -> str:
        """The one threshold a sweep varies: r (consistency), gate (NIS), h (CUSUM)."""
        return "r" if self.kind == CONSISTENCY else ("gate" if self.kind == NIS else "h")

    @property
    def threshold(self) -> float:
        return self.p2 if self.kind == CONSISTENCY else self.p1

    def with_threshold(self, value: float) -> Detector:
        """This detector with its swept threshold (:attr:`threshold_name`) set to ``value``."""
        return replace(self, p2=float(value)) if self.kind == CONSISTENCY else replace(self, p1=float(value))

    def init(self, n_runs: int) -> BuiltinState:
        return BuiltinState(np.zeros(n_runs, dtype=np.int64), np.zeros(n_runs), np.zeros(n_runs))

    def step(self, state: BuiltinState, signals: DetectorSignals) -> tuple[BuiltinState, np.ndarray]:
        """:func:`detector_batch` (compiled) on the signals; updates ``state`` in place."""
        alarm = np.zeros(state.count.shape[0], dtype=np.bool_)
        detector_batch(
            self.rule,
            np.ascontiguousarray(signals.prior_x, dtype=float),
            np.ascontiguousarray(signals.prior_sigma, dtype=float),
            np.ascontiguousarray(signals.reading, dtype=float),
            float(signals.sigma_reading),
            np.ascontiguousarray(signals.innovation_var, dtype=float),
            state,
            alarm,
        )
        return state, alarm


@dataclass(frozen=True)
class PluginDetector:
    """A third-party detector behind the protocol's checks (``name``: its registered name)."""

    name: str
    impl: Any
    origin: str

    @property
    def builtin(self) -> bool:
        return False

    @property
    def what(self) -> str:
        return registry.plugin_what("detector", self.name, self.origin)

    def init(self, n_runs: int) -> Any:
        try:
            return self.impl.init(n_runs)
        except TwinbenchError:
            raise
        except registry.PLUGIN_FAULTS as exc:
            raise TwinbenchError(f"{self.what}: init raised {type(exc).__name__}: {exc}") from None

    def step(self, state: Any, signals: DetectorSignals) -> tuple[Any, np.ndarray]:
        """The plug-in's step, guarded (:data:`twinbench.core.registry.PLUGIN_FAULTS`), its alarm
        checked by :func:`check_alarm`."""
        try:
            out = self.impl.step(state, signals)
        except TwinbenchError:
            raise
        except registry.PLUGIN_FAULTS as exc:
            raise TwinbenchError(
                f"{self.what}: step raised {type(exc).__name__}: {exc} (at tick {signals.tick})"
            ) from None
        if not isinstance(out, tuple) or len(out) != 2:
            raise TwinbenchError(
                f"{self.what}: step must return (state, alarm array), got {type(out).__name__} at tick {signals.tick}"
            )
        return out[0], check_alarm(out[1], signals.reading.shape, self.what, signals.tick)


def check_alarm(alarm: object, shape: tuple[int, ...], what: str, tick: int) -> np.ndarray:
    """The one validation of a plug-in detector's alarm: booleans (bool dtype: not 0/1, ``"yes"``
    or NaN, which would all read as True or False silently) of shape ``shape``; one-line error
    naming the plug-in, the field and the tick."""
    try:
        a = np.asarray(alarm)
    except Exception:
        raise TwinbenchError(f"{what}: step's alarm is not an array ({type(alarm).__name__}) at tick {tick}") from None
    if a.shape != shape:
        raise TwinbenchError(f"{what}: step's alarm has shape {a.shape}, expected {shape} at tick {tick}")
    if a.dtype.kind != "b":
        v = a.flat[0] if a.size else None
        v = v.item() if isinstance(v, np.generic) else v
        first = f" ({str(v)[:40]!r}, ...)" if a.size else ""
        raise TwinbenchError(f"{what}: step's alarm must be booleans, got {a.dtype} values{first} at tick {tick}")
    return a


class TraceState(NamedTuple):
    """State of :class:`TraceConsistency` per run: the last ``window`` verdicts (ring), its next
    slot, the instants seen (with evidence) and the consistent ones among those counted."""

    ring: np.ndarray
    pos: np.ndarray
    seen: np.ndarray
    good: np.ndarray


@dataclass(frozen=True)
class TraceConsistency:
    """Trace (behaviour) consistency as a detector (paper Sec. 4.3.1): at each tick the verdict
    (x⁻ ± kσ⁻) ≎ (y ± kσ_y) ≥ ``c``; alarm when the share of consistent ticks among the last
    ``window`` ticks (``window`` 0: all ticks so far) falls below ``min_share``. ``window`` 0 with
    ``min_share`` 1 is the paper's X ≎ Y: an alarm at the first tick whose degree is below c.

    Ticks with non-finite signals are no evidence (skipped); a windowed alarm needs ``window``
    ticks of evidence. Runs in the per-tick engines (Python protocol, as a plug-in does); the
    compiled lock-step kernels run :class:`Detector` kinds only. Shares: :func:`twinbench.core.trace.trailing_share`.
    """

    name: str
    k: float
    c: float
    window: int
    min_share: float

    def __post_init__(self) -> None:
        require_positive(f"detector {self.name}: k", self.k)
        if not 0.0 < self.c < 1.0:
            raise TwinbenchError(f"detector {self.name}: c must be in (0, 1), got {self.c!r}")
        if int(self.window) != self.window or self.window < 0:
            raise TwinbenchError(f"detector {self.name}: window must be a whole number >= 0, got {self.window!r}")
        object.__setattr__(self, "window", int(self.window))
        if not 0.0 < self.min_share <= 1.0:
            raise TwinbenchError(f"detector {self.name}: min_share must be in (0, 1], got {self.min_share!r}")

    @property
    def builtin(self) -> bool:
        return True

    def init(self, n_runs: int) -> TraceState:
        z = np.zeros(n_runs, dtype=np.int64)
        return TraceState(np.zeros((n_runs, max(int(self.window), 1)), dtype=np.bool_), z, z.copy(), z.copy())

    def step(self, state: TraceState, signals: DetectorSignals) -> tuple[TraceState, np.ndarray]:
        """One tick for every run; updates ``state`` in place."""
        x = np.asarray(signals.prior_x, dtype=float)
        s = np.asarray(signals.prior_sigma, dtype=float)
        y = np.asarray(signals.reading, dtype=float)
        ev = np.isfinite(x) & np.isfinite(s) & np.isfinite(y)
        ok = np.zeros(x.shape[0], dtype=np.bool_)
        if ev.any():
            sy = np.full(int(ev.sum()), float(signals.sigma_reading))
            ok[ev] = arith_consistency(x[ev], s[ev], y[ev], sy, float(self.k)) >= self.c
        if self.window == 0:
            state.good[ev] += ok[ev]
            state.seen[ev] += 1
            n = state.seen
        else:
            rows = np.flatnonzero(ev)
            slot = state.pos[rows]
            state.good[rows] += ok[rows].astype(np.int64) - state.ring[rows, slot]
            state.ring[rows, slot] = ok[rows]
            state.pos[rows] = (slot + 1) % self.window
            state.seen[rows] += 1
            n = np.where(state.seen >= self.window, self.window, 0)
        alarm = (n > 0) & (state.good < self.min_share * n)
        return state, alarm


class UpstreamState(NamedTuple):
    """State of :class:`UpstreamResidual` per run: samples in a row with |y − x⁺| ≥ the threshold."""

    count: np.ndarray


@dataclass(frozen=True)
class UpstreamResidual:
    """The incubator's deployed anomaly rule (INTO-CPS-Association/example_digital-twin_incubator,
    ``software/incubator/self_adaptation/self_adaptation_manager.py``, ``SelfAdaptationManager.step``,
    with ``anomaly_threshold = 2.0`` and ``ensure_anomaly_timer = 1`` set in
    ``software/digital_twin/self_adaptation/self_adaptation_manager_server.py``): an anomaly when
    |average temperature − the Kalman filter's T| ≥ ``threshold_c`` on ``n_consecutive`` samples in a
    row (the first sample at or above the threshold arms it, the next one at or above declares it,
    one below disarms it; upstream's T is the filter's posterior, published by
    ``software/digital_twin/monitoring/kalman_filter_plant_server.py`` after ``update``).

    Here the posterior residual is computed from what every approach hands a detector: for a prior
    x⁻ with innovation variance S = σ⁻² + σ_y² the Kalman update leaves y − x⁺ = (σ_y²/S)·(y − x⁻)
    (a scalar reading of T). For the Kalman filters (KF, UKF, BKF ...) that is their own posterior
    residual; for the twins it is the residual such an update of their prediction would leave.
    ``posterior`` False: the prior residual y − x⁻ instead. Upstream then gathers data,
    recalibrates and cools down before listening again; that is not modelled — in closed loop the
    alarm latches, in replay the re-arm rule re-synchronises the approach (``studies/replay.py``),
    or with ``resync_on_alarm`` False only re-arms the detector.
    Ticks with non-finite signals or S ≤ 0 are no evidence (the count is held). Python protocol:
    runs in the per-tick engines, as :class:`TraceConsistency` does.
    """

    name: str
    threshold_c: float
    n_consecutive: int
    posterior: bool = True
    resync_on_alarm: bool = True
    """Replay: an alarm re-synchronises the approach with the reading (the re-arm rule, as upstream
    re-initialises its filter at the reading after recalibrating); False (``upstream-noreinit``): the
    detector is re-armed and the approach keeps its state. Closed loop: the alarm latches either way."""

    def __post_init__(self) -> None:
        require_positive(f"detector {self.name}: threshold_c", self.threshold_c)
        if int(self.n_consecutive) != self.n_consecutive or self.n_consecutive < 1:
            raise TwinbenchError(
                f"detector {self.name}: n_consecutive must be a whole number >= 1, got {self.n_consecutive!r}"
            )
        object.__setattr__(self, "n_consecutive", int(self.n_consecutive))

    @property
    def builtin(self) -> bool:
        return True

    def init(self, n_runs: int) -> UpstreamState:
        return UpstreamState(np.zeros(n_runs, dtype=np.int64))

    def residual(self, signals: DetectorSignals) -> np.ndarray:
        """|y − x⁺| (or |y − x⁻|) of every run, NaN where there is no evidence."""
        x = np.asarray(signals.prior_x, dtype=float)
        y = np.asarray(signals.reading, dtype=float)
        s = np.asarray(signals.innovation_var, dtype=float)
        ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(s) & (s > 0.0)
        nu = np.full(x.shape, np.nan)
        nu[ok] = y[ok] - x[ok]
        if self.posterior:
            nu[ok] *= float(signals.sigma_reading) ** 2 / s[ok]
        return np.abs(nu)

    def step(self, state: UpstreamState, signals: DetectorSignals) -> tuple[UpstreamState, np.ndarray]:
        """One tick for every run; updates ``state`` in place."""
        r = self.residual(signals)
        ev = np.isfinite(r)
        over = ev & (r >= self.threshold_c)
        state.count[over] += 1
        state.count[ev & ~over] = 0
        return state, state.count >= self.n_consecutive


def upstream(
    threshold_c: float = 2.0, n_consecutive: int = 2, name: str = "upstream", resync_on_alarm: bool = True
) -> UpstreamResidual:
    """The incubator's deployed rule, see :class:`UpstreamResidual` (defaults: upstream's 2 °C and
    two consecutive samples, ``ensure_anomaly_timer = 1``)."""
    return UpstreamResidual(name, float(threshold_c), n_consecutive, True, bool(resync_on_alarm))


AnyDetector = Detector | PluginDetector | TraceConsistency | UpstreamResidual


def consistency(
    k: float = CONSISTENCY_K, r: float = CONSISTENCY_R, n_consecutive: int = 5, name: str = "consistency"
) -> Detector:
    """The paper's consistency detector: degree ≤ ``r`` with ±``k``σ intervals, n ticks in a row.

    Paper: K = 2, R = 0.05 (Sec. 4.3). n = 5 as in the authors' failure run.
    """
    require_positive("consistency k", k)
    if not 0.0 <= r < 1.0:
        raise TwinbenchError(f"consistency r must be in [0, 1), got {r!r}")
    return Detector(name, CONSISTENCY, float(k), float(r), int(n_consecutive))


CHI2_1_099 = 6.6348966010212145
"""The χ²(1) 0.99 quantile, ``float(scipy.stats.chi2.ppf(0.99, 1))`` (scipy 1.x; checked in
tests/test_detectors.py), spelled out so that importing the detectors does not import scipy.stats."""


def nis(gate: float = CHI2_1_099, n_consecutive: int = 3, name: str = "nis") -> Detector:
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


def trace_consistency(
    k: float = 2.0, c: float = 0.95, window: int = 0, min_share: float = 1.0, name: str = "trace-consistency"
) -> TraceConsistency:
    """Trace consistency (paper Sec. 4.3.1) as a detector, see :class:`TraceConsistency`."""
    return TraceConsistency(name, float(k), float(c), window, float(min_share))


TRACE_SHARE_C, TRACE_SHARE_WINDOW, TRACE_SHARE_MIN = 0.05, 20, 0.5
"""``trace-window``: level c (the paper's R = 0.05 of Sec. 4.3.2 as the level), window 20 ticks (60 s),
minimum share 0.5 — twinbench's choice. Measured with :func:`twinbench.engines.harness.run`, 20 runs,
seed 1234, on ``paper_scenario`` of the ``paper`` preset (and of ``incubator``): fault-free, the
lowest 20-tick share is 0.90 for BKF and MDTS-L (incubator: 0.80 and 1.00), no alarm; every run
alarms on the reference fault (600 s onset) at 630–633 s, and on the small fault at 633–636 s
(incubator: from 675 s, medians 686 s MDTS-L and 695 s BKF)."""

TRACE_DETECTORS = {
    "trace-consistency": lambda: trace_consistency(),
    "trace-window": lambda: trace_consistency(
        c=TRACE_SHARE_C, window=TRACE_SHARE_WINDOW, min_share=TRACE_SHARE_MIN, name="trace-window"
    ),
}
"""Built-in detectors of the per-tick engines only (Python :class:`TraceConsistency`); not in
:data:`DETECTORS`, which the compiled kernels and replay's defaults run."""
TRACE_DETECTOR_DESCRIPTIONS = {
    "trace-consistency": "paper Sec. 4.3.1 as stated: alarm at the first tick with degree (K=2) < c=0.95; "
    "alarms in the first ticks of fault-free runs too (per-tick approaches)",
    "trace-window": "fewer than half of the last 20 ticks with degree (K=2) >= 0.05 (per-tick approaches)",
}

PYTHON_DETECTORS = {
    "upstream": lambda: upstream(),
    "upstream-noreinit": lambda: upstream(name="upstream-noreinit", resync_on_alarm=False),
}
"""Other built-in detectors of the per-tick engines only (Python protocol), beside :data:`TRACE_DETECTORS`."""
PYTHON_DETECTOR_DESCRIPTIONS = {
    "upstream": "the incubator's deployed rule: |reading - KF posterior T| >= 2 C on 2 consecutive samples "
    "(per-tick approaches)",
    "upstream-noreinit": "upstream, and in replay an alarm does not re-synchronise the approach (per-tick approaches)",
}


def _plugin(obj: object, name: str, origin: str) -> PluginDetector:
    """A plug-in's loaded object (a class or factory of no arguments, or an instance) as a detector."""
    what = registry.plugin_what("detector", name, origin)
    has_protocol = callable(getattr(obj, "init", None)) and callable(getattr(obj, "step", None))
    if isinstance(obj, type) or not has_protocol:
        obj = registry.call_factory(obj, (), what)
    missing = [m for m in ("init", "step") if not callable(getattr(obj, m, None))]
    if missing:
        raise TwinbenchError(f"{what}: {type(obj).__name__} is not a detector (missing {', '.join(missing)})")
    return PluginDetector(name, obj, origin)


def _builtins() -> dict[str, registry.Entry[AnyDetector]]:
    out: dict[str, registry.Entry[AnyDetector]] = {
        k: registry.Entry(k, DETECTOR_DESCRIPTIONS[k], registry.BUILT_IN, f) for k, f in DETECTORS.items()
    }
    out.update(
        (k, registry.Entry(k, TRACE_DETECTOR_DESCRIPTIONS[k], registry.BUILT_IN, f)) for k, f in TRACE_DETECTORS.items()
    )
    out.update(
        (k, registry.Entry(k, PYTHON_DETECTOR_DESCRIPTIONS[k], registry.BUILT_IN, f))
        for k, f in PYTHON_DETECTORS.items()
    )
    return out


REGISTRY: registry.Registry[AnyDetector] = registry.track(registry.Registry("detector", _builtins, _plugin))
"""Built-in detectors (:data:`DETECTORS`, at their defaults) and plug-ins (group ``twinbench.detectors``)."""


def detector(name: str, where: str = "") -> AnyDetector:
    """The named detector at its default setting (or a plug-in); a one-line error naming the known ones."""
    return REGISTRY.get(name, where)


def no_detector() -> Detector:
    """The absent detector (never alarms)."""
    return Detector("none", NONE, 0.0, 0.0, 1)


@njit(cache=True, error_model="numpy")
def detector_tick(
    kind: int,
    p1: float,
    p2: float,
    n_consecutive: int,
    prior_x: float,
    prior_sigma: float,
    reading: float,
    sigma_reading: float,
    innovation_var: float,
    count: int,
    g_pos: float,
    g_neg: float,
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
    rule: DetectorRule,
    prior_x: np.ndarray,
    prior_sigma: np.ndarray,
    reading: np.ndarray,
    sigma_reading: float,
    innovation_var: np.ndarray,
    state: BuiltinState,
    alarm: np.ndarray,
) -> None:
    """:func:`detector_tick` for every run, ``state`` and ``alarm`` updated in place (the tick
    engine's call; serial: tiny work)."""
    count, g_pos, g_neg = state.count, state.g_pos, state.g_neg
    for r in range(prior_x.shape[0]):
        a, c, gp, gn = detector_tick(
            rule.kind,
            rule.p1,
            rule.p2,
            rule.n_consecutive,
            prior_x[r],
            prior_sigma[r],
            reading[r],
            sigma_reading,
            innovation_var[r],
            count[r],
            g_pos[r],
            g_neg[r],
        )
        alarm[r] = a
        count[r] = c
        g_pos[r] = gp
        g_neg[r] = gn
