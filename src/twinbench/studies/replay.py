"""Open-loop replay of a recorded run: twins and Kalman baselines on the real readings, every detector.

The recorded heater command is the input (held from one sample to the next, :mod:`twinbench.data.recordings`),
so nothing is controlled here: each approach follows the recording and each detector watches the
approach's signals at every sample — the model's prediction x⁻ ± σ⁻ of the box temperature before
the reading, the reading y ± σ_y (σ_y = 0.5/√3/√2 ≈ 0.204 °C, ``sensors.AveragedSensor().sigma_c``)
and the innovation variance S of ν = y − x⁻ (:mod:`twinbench.detectors.base`).

Approaches (:data:`APPROACHES`):

* ``UADT``: the twin alone, in the paper's semantics. Between samples it takes Euler steps of
  :func:`twinbench.engines.lockstep.twin_step_paper` (UReal arithmetic) at the preset's solver step — an
  interval Δ is cut into n = max(1, round(Δ/dt)) equal steps of Δ/n — adding the paper's numerical
  error (step²) to both σ's per step. T_room is the recorded room temperature, held like the heater.
  Prior = the twin's T ± σ_T, S = σ_T² + σ_y².
* ``MDTS``: the same twin; at each sample it fuses the twin with the reading (inverse variance,
  paper Sec. 4.2) and, when σ_T exceeds the reliability limit (0.3 °C), resets T to the fused value.
  The paper also resets Th to the mean of the twin's and a *heater reading*; the real incubator has
  no heater sensor, so Th is shifted by the same correction as T (the twin's T − Th is kept) and
  σ_Th is kept. Resets happen only at samples (there are no readings in between).
* ``MDTS-R``: MDTS with a reliability limit per state (paper Sec. 4.1: an acceptable σ "on each
  output random variable"): T is reset as MDTS's when σ_T exceeds the reliability limit, and Th
  when σ_Th exceeds :attr:`ReplayConfig.heater_reliability_limit_c`. Without a heater sensor,
  Th's reset value is a *soft reading* of the heater from the box readings through the twin's own
  T equation integrated over the last :attr:`ReplayConfig.soft_reading_window_s` (samples i..k,
  W = t_k − t_i; crisp twin parameters): C_air (y_k − y_i) = ∫ G_heater (Th − T) − G_box (T − T_room),
  so the window's mean heater temperature is Th̄ = T̄ + (C_air (y_k − y_i)/W + G_box (T̄ − T̄_room))/G_heater
  with T̄ the trapezoid mean of the readings and T̄_room the held room's mean; it is moved to t_k by
  the twin's own modelled change (its Euler increments of Th, resets left out: their value at t_k
  less their trapezoid mean over the window). Its σ is σ_y ‖c‖ for the readings' coefficients c
  (the reading noise only, parameters crisp). Th := the inverse-variance fusion of the twin's Th
  with that reading (in a T reset at the same sample Th is not shifted as well). ``MDTS`` keeps
  the paper's T-only rule.
* ``KF``: the linear Kalman filter of ``baselines/batch_kf.py`` ((K1)-(K3); model and Q of
  ``baselines/model.py``), predicting over each actual interval (its ZOH model is built per interval,
  rounded to :attr:`ReplayConfig.kf_interval_resolution_s`) with u = [heater, recorded T_room].
* ``UKF``: the unscented filter of ``baselines/ukf.py`` (state T, Th, G_box), same inputs.
* ``UADT-L``, ``MDTS-L`` (:data:`LINEAR_APPROACHES`): the linear twin of ``estimators/linear_twin.py``
  ((L3)-(L5), (R1)-(R2)), z = [T, Th, θ] one Gaussian, exact ZOH per interval (rounded as the KF's)
  with the recorded heater and room; P(0) = diag(σ_y², σ_Th0²) ⊕ Σ_θ (the preset's parameter
  covariance: :class:`~twinbench.system.plants.CalibratedPreset`, else diag σ²), Q_model the preset's
  calibrated process noise (none for a plain preset).
* ``VKF``, ``IKF``, ``PKF`` (:data:`TRIGGERED_APPROACHES`): the KF above updated only where the trigger
  of ``baselines/triggered_kf.py`` fires (defaults: P⁻₀₀ ≥ (0.3 °C)², |ν| ≥ 0.5 °C, every 10th
  sample); ``resets`` counts those updates.
* plug-in estimators (an entry point of the group ``twinbench.estimators`` or a "module:factory" string,
  :mod:`twinbench.core.registry`): the per-tick protocol (:mod:`twinbench.estimators.base`) with one run,
  built for the preset's scenario, fed the recorded heater and room temperature held over each
  actual interval (:class:`~twinbench.estimators.base.KnownInputs`) — :func:`run_estimator`.

Detectors: the built-ins (:data:`twinbench.detectors.base.DETECTORS`) by default; plug-in detectors
(``--detectors``) run on KF, UKF and plug-in estimators, not on the compiled UADT/MDTS twins.

Initial state: T(0) = the first reading ± σ_y; Th(0) = T(0) (or ``th0_c``) ± the preset's
``twin_initial.th_sigma_c``.

Re-arm rule (one rule, every approach, every detector): an alarm does not latch. At the sample of an
alarm the approach is re-synchronised with the reading — T := y, σ_T := σ_y, Th := Th + (y − T⁻)
(the model's T − Th kept), σ_Th kept, and for a Kalman filter the T row/column of P replaced by
(σ_y², 0); a plug-in estimator through its optional ``resync`` hook, applied after its step — and
the detector's state (consecutive count, CUSUM sums; a plug-in's ``init``) is reset. The next alarm can
fire from the next sample on. A detector with ``resync_on_alarm`` False (``upstream-noreinit``, the
Python loops only) re-arms without re-synchronising: the approach keeps its own state. Until the
first alarm a run is identical to the alarm-free run, which
is what :func:`choose_settings` uses.

Gaps (missing ticks) are predicted across with the recorded heater and room temperature held.

Speed: every built-in approach with a built-in detector is one compiled pass over the samples
(:mod:`twinbench.studies.replay_kernels` for the Kalman filters and the linear twin; UADT, MDTS and MDTS-R
with all their detector settings in one pass of interleaved lanes, :func:`run_twins`); the
per-sample :func:`run_kf`, :func:`run_ukf` (filterpy) and :func:`run_linear` are the references they
are tested against (1e-9) and what plug-in detectors run on. Kalman models are built once per
distinct interval and shared between approaches (:func:`model_caches`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from twinbench.core import registry
from twinbench.core.arith import fuse, fuse_weighted_arrays, mdtsl_reset_rows
from twinbench.core.errors import TwinbenchError, require_non_negative, require_positive
from twinbench.data.recordings import Events, Recording
from twinbench.detectors import base as det_mod
from twinbench.detectors.base import AnyDetector, Detector, DetectorSignals, detector_tick
from twinbench.engines import harness
from twinbench.engines.lockstep import DetectorSpec, twin_params, twin_step_paper
from twinbench.estimators import approaches as approaches_mod
from twinbench.estimators.base import KnownInputs, initial_state
from twinbench.system.plants import HEATER_RELIABILITY_LIMIT_C, RELIABILITY_LIMIT_C, PlantPreset
from twinbench.system.sensors import AveragedSensor

if TYPE_CHECKING:
    from twinbench.studies import replay_kernels as rk

APPROACHES: tuple[str, ...] = ("UADT", "MDTS", "MDTS-R", "KF", "UKF")
SOFT_READING_WINDOW_S = 30.0
"""MDTS-R's soft-reading window (s), twinbench's choice. Exact for the twin's own model (0.5 mK
off the true Th on a noise-free 3 s plant, ``tests/test_replay_mdts_r.py``); the derivative's noise
falls as 1/W: σ of the soft reading at 30 s is 0.24 °C on the paper preset, 0.74 on
``incubator-2021``, 0.15 on ``incubator-2020-calibrated`` (σ_y 0.017) and 1.5 on ``incubator``
(ten times that over one 3 s interval). 60 and 120 s gave lower σ but a larger one-step error
|y − T⁻| on the recordings in ``../shared`` (lid-2021, semi-random-2020, calibration-2023), where
the model is not the plant."""
TWIN_APPROACHES: tuple[str, ...] = ("UADT", "MDTS", "MDTS-R")
"""The paper twin's approaches, compiled together (:func:`run_twins`)."""
EVENT_MARGIN_S = 60.0
"""An alarm up to this long after a lid closes still counts as detecting that opening (a choice)."""


ESTIMATOR_SEED = 0
"""Seed of the stream a stochastic estimator (``init_random``: EnKF, PF) draws from in replay:
a recording is run 0 of this seed (:func:`twinbench.engines.harness.estimator_streams`);
:func:`run_estimator` takes another."""


@dataclass(frozen=True)
class ReplayConfig:
    """Choices of the replay; defaults documented per field."""

    sensor: AveragedSensor = field(default_factory=AveragedSensor)
    """The averaged DS18S20 pair: σ_y = 0.5/√3/√2 ≈ 0.204 °C (paper Secs. 3.1, 4.1)."""
    reliability_limit_c: float = RELIABILITY_LIMIT_C
    """MDTS resets when σ_T exceeds this (paper: 0.3 °C)."""
    heater_reliability_limit_c: float = HEATER_RELIABILITY_LIMIT_C
    """MDTS-R also resets Th when σ_Th exceeds this (°C; twinbench's choice, see the constant)."""
    soft_reading_window_s: float = SOFT_READING_WINDOW_S
    """MDTS-R's soft heater reading integrates the T equation over the last this many seconds."""
    numerical_error: bool = True
    """Paper semantics: add step² to the twin's σ's after every Euler step."""
    th0_c: float | None = None
    """Th at the first sample (°C); None: the first reading."""
    kf_interval_resolution_s: float = 0.01
    """Kalman models are built for intervals rounded to this (s): at most 5 ms off a ~3 s interval,
    while the box warms by at most ~0.1 °C/s in these recordings (≤ 0.5 mK, against σ_y = 0.2 °C)."""

    def __post_init__(self) -> None:
        require_positive("reliability_limit_c", self.reliability_limit_c)
        require_positive("heater_reliability_limit_c", self.heater_reliability_limit_c)
        require_positive("soft_reading_window_s", self.soft_reading_window_s)
        require_positive("kf_interval_resolution_s", self.kf_interval_resolution_s)


@dataclass(frozen=True)
class Signals:
    """One approach with one detector over a recording; per-sample arrays of shape (n_samples,)."""

    approach: str
    detector: str
    time_s: np.ndarray
    reading: np.ndarray
    prior_x: np.ndarray
    """The model's T before the reading, °C."""
    prior_sigma: np.ndarray
    innovation_var: np.ndarray
    """S, °C²."""
    perceived_x: np.ndarray
    """What the approach would hand a controller (twin T, fused value, KF posterior), °C."""
    perceived_sigma: np.ndarray
    alarm: np.ndarray
    """bool: the detector fired at the sample (then the re-arm rule re-synchronised the approach)."""
    resets: np.ndarray
    """int: reliability resets at the sample (MDTS, MDTS-R, MDTS-L; 0 elsewhere)."""
    alarm_resyncs: bool = True
    """An alarm re-synchronised the approach instead of its own update (the re-arm rule); False for a
    detector with ``resync_on_alarm`` False, where a Kalman filter updates at the alarm too."""

    @property
    def alarm_times_s(self) -> np.ndarray:
        return self.time_s[self.alarm]


def sigma_y(preset: PlantPreset, config: ReplayConfig) -> float:
    """σ_y of a reading in replay (°C): √R of a calibrated preset
    (:attr:`~twinbench.system.plants.CalibratedPreset.reading_noise_c2`, the Kalman filter's ML
    fit, e.g. 0.017 °C for ``incubator-2020-calibrated``) where it has one, else the sensor's
    (``config.sensor.sigma_c``, 0.204 °C for the paper's pair). The one place replay's reading
    noise comes from: the twins' fusion, the filters' R and the detectors all take it."""
    r = getattr(preset, "reading_noise_c2", None)
    return math.sqrt(r) if r is not None else float(config.sensor.sigma_c)


def preset_2021() -> PlantPreset:
    """The incubator of 2020–2021 (:func:`twinbench.system.plants.incubator_2021`)."""
    from twinbench.system import plants

    return plants.incubator_2021()


def resolve_preset(name: str) -> PlantPreset:
    """A replay preset: a name of :data:`twinbench.system.plants.PRESETS` or a preset file (.toml)."""
    from twinbench.system import plants

    return plants.preset(name)


# --- the twin (UADT, MDTS), compiled -----------------------------------------------------------


class TwinLanes(NamedTuple):
    """The paper twin of :func:`_twin_replay_lanes`: lane j is MDTS where ``mdts[j]``, else UADT,
    and MDTS-R where ``per_state[j]`` as well."""

    mdts: np.ndarray
    per_state: np.ndarray
    theta: np.ndarray
    theta_sigma: np.ndarray
    th0: float
    """The heater's initial temperature (°C) and its σ."""
    sth0: float
    dt_solver: float
    numerical_error: bool
    sigma_reading: float
    limit: float
    heater_limit: float
    window_s: float


class LaneDetectors(NamedTuple):
    """The built-in detector of each lane (:class:`twinbench.engines.lockstep.DetectorSpec`'s fields, per lane)."""

    kind: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    n_consecutive: np.ndarray


@njit(cache=True, error_model="numpy")
def _twin_replay_lanes(samples: rk.Samples, spec: TwinLanes, det: LaneDetectors, out: rk.ReplayOut) -> None:
    """UADT/MDTS over the samples with the re-arm rule (module docstring) for L (approach, detector)
    lanes at once: lane j is UADT (mdts[j] False), MDTS or MDTS-R (per_state[j]) with detector j;
    out_ arrays (L, n_samples).
    Each lane's numbers are those of a pass of its own (tested); the lanes' independent Euler steps
    are interleaved, which the twin's chain of square roots (latency-bound alone) runs ~2.4x faster."""
    time_s, y, heater, room = samples.time_s, samples.y, samples.heater, samples.room
    mdts, theta, theta_sigma, th0, sth0 = spec.mdts, spec.theta, spec.theta_sigma, spec.th0, spec.sth0
    per_state, heater_limit, window_s = spec.per_state, spec.heater_limit, spec.window_s
    dt_solver, numerical_error, sigma_reading, limit = (
        spec.dt_solver,
        spec.numerical_error,
        spec.sigma_reading,
        spec.limit,
    )
    det_kind, det_p1, det_p2, det_n = det.kind, det.p1, det.p2, det.n_consecutive
    out_prior_x, out_prior_s, out_innov, out_px, out_ps, out_alarm, out_resets = out
    tp = twin_params(theta, theta_sigma)
    n_lanes = mdts.shape[0]
    mt = np.full(n_lanes, y[0])
    st = np.full(n_lanes, sigma_reading)
    mth = np.full(n_lanes, th0)
    sth = np.full(n_lanes, sth0)
    count = np.zeros(n_lanes, dtype=np.int64)
    gp = np.zeros(n_lanes)
    gn = np.zeros(n_lanes)
    drift = np.zeros((n_lanes, y.shape[0]))  # the twin's modelled Th change (Euler increments, not resets)
    vr = sigma_reading * sigma_reading
    for k in range(y.shape[0]):
        if k > 0:
            d = time_s[k] - time_s[k - 1]
            n = max(1, int(round(d / dt_solver)))
            h = d / n
            ne = h * h if numerical_error else 0.0
            hk = heater[k - 1]
            rk = room[k - 1]
            for j in range(n_lanes):
                drift[j, k] = drift[j, k - 1] - mth[j]
            for _ in range(n):
                for j in range(n_lanes):
                    mt[j], st[j], mth[j], sth[j] = twin_step_paper(
                        hk, mt[j], st[j], mth[j], sth[j], tp, rk, h, ne, False
                    )
            for j in range(n_lanes):
                drift[j, k] += mth[j]
        for j in range(n_lanes):
            out_prior_x[j, k] = mt[j]
            out_prior_s[j, k] = st[j]
            s_var = st[j] * st[j] + vr
            out_innov[j, k] = s_var
            alarm, c, g1, g2 = detector_tick(
                det_kind[j],
                det_p1[j],
                det_p2[j],
                det_n[j],
                mt[j],
                st[j],
                y[k],
                sigma_reading,
                s_var,
                count[j],
                gp[j],
                gn[j],
            )
            count[j] = c
            gp[j] = g1
            gn[j] = g2
            out_alarm[j, k] = alarm
            out_resets[j, k] = 0
            if alarm:
                mth[j] = mth[j] + (y[k] - mt[j])
                mt[j] = y[k]
                st[j] = sigma_reading
                count[j] = 0
                gp[j] = 0.0
                gn[j] = 0.0
                out_px[j, k] = mt[j]
                out_ps[j, k] = st[j]
                continue
            if mdts[j]:
                fx, fs = fuse(y[k], sigma_reading, mt[j], st[j])
                out_px[j, k] = fx
                out_ps[j, k] = fs
                th_reset = per_state[j] and k > 0 and sth[j] > heater_limit
                if th_reset:
                    ox, os_ = heater_soft_reading(samples, drift[j], k, window_s, theta, sigma_reading)
                    mth[j], sth[j] = fuse(ox, os_, mth[j], sth[j])
                    out_resets[j, k] = 1
                if st[j] > limit:
                    if not th_reset:
                        mth[j] = mth[j] + (fx - mt[j])
                    mt[j] = fx
                    st[j] = fs
                    out_resets[j, k] = 1
            else:
                out_px[j, k] = mt[j]
                out_ps[j, k] = st[j]


@njit(cache=True, error_model="numpy")
def heater_soft_reading(
    samples: rk.Samples, drift: np.ndarray, k: int, window_s: float, theta: np.ndarray, sigma_reading: float
) -> tuple[float, float]:
    """MDTS-R's soft reading of the heater at sample k ≥ 1 (module docstring): Th (°C) from the box
    readings of the last ``window_s`` (at least one interval) through the twin's T equation (crisp
    twin parameters θ, PARAM_NAMES order), moved to t_k by the twin's modelled change ``drift``
    (per sample), and its σ from the readings' σ_y alone."""
    time_s, y, room = samples.time_s, samples.y, samples.room
    c_air, g_box, g_heater = theta[0], theta[1], theta[3]
    i = k - 1
    while i > 0 and time_s[k] - time_s[i] < window_s:
        i -= 1
    w = time_s[k] - time_s[i]
    t_bar, room_bar, drift_bar = 0.0, 0.0, 0.0
    for m in range(i + 1, k + 1):
        d = time_s[m] - time_s[m - 1]
        t_bar += 0.5 * d * (y[m - 1] + y[m]) / w
        room_bar += d * room[m - 1] / w
        drift_bar += 0.5 * d * (drift[m - 1] + drift[m]) / w
    th_bar = t_bar + (c_air * (y[k] - y[i]) / w + g_box * (t_bar - room_bar)) / g_heater
    # σ: Th̄ = Σ c_m y_m + const, c_m = (1 + G_box/G_heater) ∂T̄/∂y_m ± C_air/(G_heater W) at m = k, i.
    g, slope = 1.0 + g_box / g_heater, c_air / (g_heater * w)
    ss = 0.0
    for m in range(i, k + 1):
        wm = 0.0
        if m > i:
            wm += 0.5 * (time_s[m] - time_s[m - 1]) / w
        if m < k:
            wm += 0.5 * (time_s[m + 1] - time_s[m]) / w
        c = g * wm + (slope if m == k else 0.0) - (slope if m == i else 0.0)
        ss += c * c
    return th_bar + (drift[k] - drift_bar), sigma_reading * math.sqrt(ss)


def run_twins(
    rec: Recording, preset: PlantPreset, lanes: list[tuple[str, Detector]], config: ReplayConfig
) -> list[Signals]:
    """UADT / MDTS for several (approach, built-in detector) pairs in one compiled pass
    (:func:`_twin_replay_lanes`); the same signals as one call per pair."""
    for a, det in lanes:
        if a not in TWIN_APPROACHES:
            raise TwinbenchError(f"run_twins: approach must be one of {', '.join(TWIN_APPROACHES)}, got {a!r}")
        if not isinstance(det, Detector):
            raise TwinbenchError(
                f"detector {det.name} is a plug-in: replay's compiled {a} twin runs the built-in "
                "detectors only (plug-in detectors run on KF, UKF and plug-in estimators)"
            )
    if not lanes:
        return []
    n, m = rec.n_samples, len(lanes)
    o = {k: np.empty((m, n)) for k in ("prior_x", "prior_sigma", "innovation_var", "perceived_x", "perceived_sigma")}
    o["alarm"] = np.zeros((m, n), dtype=np.bool_)
    o["resets"] = np.zeros((m, n), dtype=np.int64)
    _twin_replay_lanes(
        _samples(rec, np.zeros(0, dtype=np.int64)),
        TwinLanes(
            np.array([a in ("MDTS", "MDTS-R") for a, _ in lanes]),
            np.array([a == "MDTS-R" for a, _ in lanes]),
            preset.twin.as_array(),
            preset.twin_sigma.as_array(),
            _th0(rec, config),
            float(preset.twin_initial.th_sigma_c),
            float(preset.solver_step_s),
            bool(config.numerical_error),
            float(sigma_y(preset, config)),
            float(config.reliability_limit_c),
            float(config.heater_reliability_limit_c),
            float(config.soft_reading_window_s),
        ),
        LaneDetectors(
            np.array([int(d.kind) for _, d in lanes], dtype=np.int64),
            np.array([float(d.p1) for _, d in lanes]),
            np.array([float(d.p2) for _, d in lanes]),
            np.array([int(d.n_consecutive) for _, d in lanes], dtype=np.int64),
        ),
        _replay_out(o, o["resets"]),
    )
    return [
        Signals(a, d.name, rec.time_s, rec.box_c, **{k: v[j].copy() for k, v in o.items()})
        for j, (a, d) in enumerate(lanes)
    ]


def _empty(n: int) -> dict[str, np.ndarray]:
    return {
        "prior_x": np.empty(n),
        "prior_sigma": np.empty(n),
        "innovation_var": np.empty(n),
        "perceived_x": np.empty(n),
        "perceived_sigma": np.empty(n),
        "alarm": np.zeros(n, dtype=np.bool_),
        "resets": np.zeros(n, dtype=np.int64),
    }


def _th0(rec: Recording, config: ReplayConfig) -> float:
    return float(rec.box_c[0]) if config.th0_c is None else float(config.th0_c)


def run_twin(rec: Recording, preset: PlantPreset, approach: str, det: AnyDetector, config: ReplayConfig) -> Signals:
    """UADT or MDTS over ``rec`` with detector ``det`` (see the module docstring): one lane of
    :func:`run_twins` (which checks both)."""
    return run_twins(rec, preset, [(approach, det)], config)[0]  # type: ignore[list-item]


# --- the Kalman baselines and plug-in estimators -------------------------------------------------


def _detect(
    det: AnyDetector,
    state: object,
    k: int,
    time_s: float,
    prior_x: float,
    prior_sigma: float,
    reading: float,
    sigma_reading: float,
    innovation_var: float,
) -> tuple[object, bool]:
    """One sample of ``det`` for one run: the compiled :func:`detector_tick` for a built-in (its
    state a (count, g⁺, g⁻) tuple), the protocol's ``step`` for a plug-in."""
    if isinstance(det, Detector):
        count, gp, gn = state  # type: ignore[misc]
        alarm, count, gp, gn = detector_tick(
            det.kind,
            det.p1,
            det.p2,
            det.n_consecutive,
            prior_x,
            prior_sigma,
            reading,
            sigma_reading,
            innovation_var,
            count,
            gp,
            gn,
        )
        return (count, gp, gn), bool(alarm)
    sig = DetectorSignals(
        k,
        time_s,
        np.array([reading]),
        sigma_reading,
        np.array([prior_x]),
        np.array([prior_sigma]),
        np.array([innovation_var]),
    )
    state, alarm = det.step(state, sig)
    return state, bool(alarm[0])


def _watch(
    det: AnyDetector,
    state: object,
    o: dict[str, np.ndarray],
    k: int,
    time_s: float,
    prior_x: float,
    prior_sigma: float,
    reading: float,
    sigma_reading: float,
    innovation_var: float,
) -> tuple[object, bool]:
    """Sample k's prior into the signal arrays ``o`` and ``det`` on it (:func:`_detect`): the
    detector's next state (re-armed at an alarm) and the alarm."""
    o["prior_x"][k], o["prior_sigma"][k], o["innovation_var"][k] = prior_x, prior_sigma, innovation_var
    state, alarm = _detect(det, state, k, time_s, prior_x, prior_sigma, reading, sigma_reading, innovation_var)
    o["alarm"][k] = alarm
    return (_detector_state(det) if alarm else state), alarm


def _held(rec: Recording, k: int) -> tuple[float, np.ndarray]:
    """The interval ending at sample k (k ≥ 1) and its held input u = [[heater, room]] of sample k − 1."""
    return float(rec.time_s[k] - rec.time_s[k - 1]), np.array([[float(rec.heater[k - 1]), float(rec.room_c[k - 1])]])


def _detector_state(det: AnyDetector) -> object:
    """A fresh (re-armed) detector state for one run."""
    return (0, 0.0, 0.0) if isinstance(det, Detector) else det.init(1)


def _resyncs(det: AnyDetector) -> bool:
    """True if an alarm of ``det`` re-synchronises the approach (the re-arm rule); False for a
    detector built with ``resync_on_alarm`` False (``upstream-noreinit``): only the detector is re-armed."""
    return bool(getattr(det, "resync_on_alarm", True))


@dataclass
class _ModelCache:
    """Kalman models per rounded interval, built on demand (a per-replay cache, not global)."""

    scenario: object
    resolution_s: float
    mask: np.ndarray | None
    kf_config: object
    models: dict[int, object] = field(default_factory=dict)
    memo: dict[str, object] = field(default_factory=dict)
    """Other per-preset pieces built once (the compiled UKF's start and weights)."""
    base: _ModelCache | None = None
    """A cache of the same scenario and noise settings without ``mask``: models are taken from it with
    Σ_θ masked (``baselines/model.py`` ``build`` does exactly that), so each interval's matrices
    are built once for KF, the triggered KFs and the UKF."""

    def get(self, interval_s: float):  # type: ignore[no-untyped-def]
        from twinbench.baselines import model as mdl

        key = max(1, int(round(interval_s / self.resolution_s)))
        if key not in self.models:
            if self.base is not None and self.mask is not None:
                m = self.base.get(key * self.resolution_s)
                self.models[key] = replace(m, theta_var=np.where(np.asarray(self.mask, dtype=bool), m.theta_var, 0.0))
            else:
                self.models[key] = mdl.build(self.scenario, self.kf_config, key * self.resolution_s, self.mask)  # type: ignore[arg-type]
        return self.models[key]


def _scenario(preset: PlantPreset, config: ReplayConfig):  # type: ignore[no-untyped-def]
    """The closed-loop description replay's models are built from; with a calibrated R the
    sensor pair's uniform errors are scaled to it, so an estimator that reads
    ``scenario.sensor.sigma_c`` sees :func:`sigma_y` (to rounding)."""
    from twinbench.system.scenario import Scenario

    sensor, sy = config.sensor, sigma_y(preset, config)
    if sy != sensor.sigma_c:
        sensor = AveragedSensor(half_width_c=sy * math.sqrt(3.0 * sensor.n_sensors), n_sensors=sensor.n_sensors)
    return Scenario(plant=preset, sensor=sensor, reliability_limit_c=config.reliability_limit_c)


def _initial_cov(preset: PlantPreset, config: ReplayConfig) -> np.ndarray:
    return np.diag([sigma_y(preset, config) ** 2, max(preset.twin_initial.th_sigma_c**2, 1e-6)])


def run_kf(
    rec: Recording, preset: PlantPreset, det: AnyDetector, config: ReplayConfig, cache: _ModelCache | None = None
) -> Signals:
    """The KF baseline (``baselines/batch_kf.py`` predict/update) over ``rec`` with detector ``det``."""
    from twinbench.baselines import batch_kf

    if cache is None:
        cache = model_cache(preset, "KF", config)
    assert cache is not None
    n = rec.n_samples
    o = _empty(n)
    r_c2 = sigma_y(preset, config) ** 2
    x = np.array([[rec.box_c[0], _th0(rec, config)]])
    p = _initial_cov(preset, config)[None]
    dstate = _detector_state(det)
    resync = _resyncs(det)
    for k in range(n):
        y = float(rec.box_c[k])
        if k > 0:
            d, u = _held(rec, k)
            m = cache.get(d)
            x, p = batch_kf.predict(x, p, u, m)
        px, ps = float(x[0, 0]), math.sqrt(float(p[0, 0, 0]))
        s_var = float(p[0, 0, 0]) + r_c2
        dstate, alarm = _watch(det, dstate, o, k, float(rec.time_s[k]), px, ps, y, sigma_y(preset, config), s_var)
        if alarm and resync:
            x = np.array([[y, float(x[0, 1]) + (y - px)]])
            p = np.array([[[r_c2, 0.0], [0.0, float(p[0, 1, 1])]]])
        else:
            x, p, _ = batch_kf.update(x, p, np.array([y]), r_c2)
        o["perceived_x"][k], o["perceived_sigma"][k] = float(x[0, 0]), math.sqrt(float(p[0, 0, 0]))
    return Signals("KF", det.name, rec.time_s, rec.box_c, **o, alarm_resyncs=resync)


def _ukf_context(preset: PlantPreset, config: ReplayConfig, cache: _ModelCache | None):  # type: ignore[no-untyped-def]
    """The UKF's settings for ``preset``, its scenario and the model cache (``cache`` or a new one)."""
    from twinbench.baselines import ukf as ukf_mod

    if cache is None:
        cache = model_cache(preset, "UKF", config)
    assert cache is not None
    return ukf_mod.ukf_config(preset), _scenario(preset, config), cache


def _ukf_start(rec: Recording, preset: PlantPreset, config: ReplayConfig, x: np.ndarray, p: np.ndarray) -> None:
    """Replay's start of the UKF in place: T(0) the first reading, Th(0) :func:`_th0`, the [T, Th]
    block of P :func:`_initial_cov`, uncorrelated with the parameters."""
    x[0] = rec.box_c[0]
    x[1] = _th0(rec, config)
    p[:2, :2] = _initial_cov(preset, config)
    p[:2, 2:] = 0.0
    p[2:, :2] = 0.0


def run_ukf(
    rec: Recording, preset: PlantPreset, det: AnyDetector, config: ReplayConfig, cache: _ModelCache | None = None
) -> Signals:
    """The UKF baseline (``baselines/ukf.py``: T, Th, G_box) over ``rec`` with detector ``det``."""
    from twinbench.baselines import ukf as ukf_mod

    ucfg, scenario, cache = _ukf_context(preset, config, cache)
    est = ukf_mod.make_ukf(scenario, ucfg)
    f = est.new_filter()
    nx = ucfg.dim_x
    r_c2 = sigma_y(preset, config) ** 2
    _ukf_start(rec, preset, config, f.x, f.P)
    theta = preset.twin.as_array()
    qp = np.diag(est.q_params())
    n = rec.n_samples
    o = _empty(n)
    dstate = _detector_state(det)
    resync = _resyncs(det)
    for k in range(n):
        y = float(rec.box_c[k])
        if k > 0:
            d, u = _held(rec, k)
            m = cache.get(d)
            q = np.zeros((nx, nx))
            q[:2, :2] = m.q(f.x[None, :2].copy(), u)[0]
            q[2:, 2:] = qp
            f.Q = q
            fx = ukf_mod.Transition(theta, float(rec.room_c[k - 1]), ucfg.augment_c_air)
            f.predict(dt=d, fx=fx, heater=float(rec.heater[k - 1]))
        else:
            f.sigmas_f = f.points_fn.sigma_points(f.x, f.P)
            f.x_prior = f.x.copy()
            f.P_prior = f.P.copy()
        px, ps = float(f.x[0]), math.sqrt(float(f.P[0, 0]))
        s_var = float(f.P[0, 0]) + r_c2
        dstate, alarm = _watch(det, dstate, o, k, float(rec.time_s[k]), px, ps, y, sigma_y(preset, config), s_var)
        if alarm and resync:
            f.x[1] = f.x[1] + (y - px)
            f.x[0] = y
            f.P[0, :] = 0.0
            f.P[:, 0] = 0.0
            f.P[0, 0] = r_c2
        else:
            f.update(np.array([y]))
        o["perceived_x"][k], o["perceived_sigma"][k] = float(f.x[0]), math.sqrt(float(f.P[0, 0]))
    return Signals("UKF", det.name, rec.time_s, rec.box_c, **o, alarm_resyncs=resync)


# --- the compiled Kalman paths (studies/replay_kernels.py); run_kf / run_ukf are their reference ------


def _stacked(rec: Recording, cache: _ModelCache) -> tuple[np.ndarray, rk.KalmanModels]:
    """One model per distinct rounded interval of ``rec`` (from ``cache``, as the reference builds
    them), stacked, and ``key``: key[k] indexes the model of the interval ending at sample k (key[0]
    = 0, unused)."""
    from twinbench.studies import replay_kernels

    keys = np.maximum(1, np.rint(np.diff(rec.time_s) / cache.resolution_s).astype(np.int64))
    uniq, inv = np.unique(keys, return_inverse=True)
    models = [cache.get(float(u) * cache.resolution_s) for u in uniq.tolist()]
    if not models:  # a one-sample recording: no interval
        models = [cache.get(cache.resolution_s)]
    key = np.zeros(rec.n_samples, dtype=np.int64)
    key[1:] = inv
    m0 = models[0]
    return key, replay_kernels.KalmanModels(
        np.stack([m.f for m in models]),
        np.stack([m.b for m in models]),
        np.stack([m.df for m in models]),
        np.stack([m.db for m in models]),
        np.asarray(m0.theta_var, dtype=np.float64),
        np.asarray(m0.q_model, dtype=np.float64),
        bool(m0.param_noise),
    )


def _inputs(rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return (
        np.ascontiguousarray(rec.time_s, dtype=np.float64),
        np.ascontiguousarray(rec.box_c, dtype=np.float64),
        rec.heater.astype(np.float64),
        np.ascontiguousarray(rec.room_c, dtype=np.float64),
    )


TRIGGERED_APPROACHES: tuple[str, ...] = ("VKF", "IKF", "PKF")
"""The event-triggered KFs replay runs compiled (``baselines/triggered_kf.py``, default thresholds)."""


def _trigger(approach: str) -> tuple[int, float]:
    """(kernel trigger code, threshold) of a Kalman approach: KF, or a triggered KF at its default."""
    from twinbench.baselines import triggered_kf as tkf
    from twinbench.studies import replay_kernels as rk

    if approach == "KF":
        return rk.TRIGGER_EVERY, 0.0
    if approach == "VKF":
        return rk.TRIGGER_VARIANCE, float(tkf.VKFConfig().threshold_c2)
    if approach == "IKF":
        return rk.TRIGGER_INNOVATION, float(tkf.IKFConfig().delta_c)
    if approach == "PKF":
        return rk.TRIGGER_PERIODIC, float(tkf.PKFConfig().period_ticks)
    raise TwinbenchError(f"not a compiled Kalman replay approach: {approach!r}")


def run_kf_fast(
    rec: Recording,
    preset: PlantPreset,
    det: Detector,
    config: ReplayConfig,
    cache: _ModelCache | None = None,
    approach: str = "KF",
) -> Signals:
    """:func:`run_kf` compiled (:func:`twinbench.studies.replay_kernels.kf_replay`), built-in detectors;
    ``approach`` VKF / IKF / PKF: the triggered KF (update only where its trigger fires; ``resets``
    counts those updates), with the same initial state, model and re-arm rule."""
    from twinbench.studies import replay_kernels as rk

    if cache is None:
        cache = model_cache(preset, "KF", config)
    assert cache is not None
    trig, value = _trigger(approach)
    key, models = _stacked(rec, cache)
    n = rec.n_samples
    o = _empty(n)
    syncs = np.zeros(n, dtype=np.int64)
    r_c2 = float(sigma_y(preset, config) ** 2)
    rk.kf_replay(
        _samples(rec, key),
        rk.KFSpec(
            models,
            np.array([float(rec.box_c[0]), _th0(rec, config)]),
            _initial_cov(preset, config),
            r_c2,
            float(sigma_y(preset, config)),
            trig,
            value,
        ),
        _detector_spec(det),
        _replay_out(o, syncs),
    )
    if approach != "KF":  # the KF's "resets" stay 0 (a per-step filter has no resets); syncs: its updates
        o["resets"] = syncs
    return Signals(approach, det.name, rec.time_s, rec.box_c, **o)


def _samples(rec: Recording, key: np.ndarray) -> rk.Samples:
    """The recording as the replay kernels read it."""
    from twinbench.studies import replay_kernels

    t, y, heater, room = _inputs(rec)
    return replay_kernels.Samples(t, y, heater, room, key)


def _detector_spec(det: Detector) -> DetectorSpec:
    return DetectorSpec(int(det.kind), float(det.p1), float(det.p2), int(det.n_consecutive))


def _replay_out(o: dict[str, np.ndarray], events: np.ndarray) -> rk.ReplayOut:
    """The kernels' outputs: views of the signal arrays ``o`` and ``events``."""
    from twinbench.studies import replay_kernels

    return replay_kernels.ReplayOut(
        o["prior_x"], o["prior_sigma"], o["innovation_var"], o["perceived_x"], o["perceived_sigma"], o["alarm"], events
    )


def run_ukf_fast(
    rec: Recording, preset: PlantPreset, det: Detector, config: ReplayConfig, cache: _ModelCache | None = None
) -> Signals:
    """:func:`run_ukf` compiled (:func:`twinbench.studies.replay_kernels.ukf_replay`), built-in detectors."""
    from twinbench.baselines import batch_ukf
    from twinbench.studies import replay_kernels as rk

    ucfg, scenario, cache = _ukf_context(preset, config, cache)
    if "batch_ukf" not in cache.memo:
        cache.memo["batch_ukf"] = batch_ukf.make_batch_ukf(scenario, ucfg)
    bu = cache.memo["batch_ukf"]
    assert isinstance(bu, batch_ukf.BatchUKF)
    x0 = np.array(bu.x0, dtype=np.float64)
    p0 = np.array(bu.p0, dtype=np.float64)
    _ukf_start(rec, preset, config, x0, p0)
    key, models = _stacked(rec, cache)
    n = rec.n_samples
    o = _empty(n)
    rk.ukf_replay(
        _samples(rec, key),
        rk.UKFSpec(
            models,
            np.asarray(bu.q_rw, dtype=np.float64),
            preset.twin.as_array(),
            bool(ucfg.augment_c_air),
            bu.weights(),
            x0,
            p0,
            float(sigma_y(preset, config) ** 2),
            float(sigma_y(preset, config)),
        ),
        _detector_spec(det),
        _replay_out(o, np.zeros(n, dtype=np.int64)),
    )
    return Signals("UKF", det.name, rec.time_s, rec.box_c, **o)


# --- the linear twin (UADT-L, MDTS-L) in replay --------------------------------------------------

LINEAR_APPROACHES: tuple[str, ...] = ("UADT-L", "MDTS-L")
"""The linear-semantics twins (``estimators/linear_twin.py``) replay runs beside UADT and MDTS."""


@dataclass
class _LinearCache:
    """The linear twin's exact ZOH per rounded interval (a per-replay cache, not global)."""

    twin: object
    """The :class:`twinbench.estimators.linear_twin.LinearTwin` of the preset."""
    resolution_s: float
    models: dict[int, object] = field(default_factory=dict)

    def get(self, interval_s: float):  # type: ignore[no-untyped-def]
        from twinbench.estimators import linear_twin as lt

        key = max(1, int(round(interval_s / self.resolution_s)))
        if key not in self.models:
            tw = self.twin
            assert isinstance(tw, lt.LinearTwin)
            self.models[key] = lt.discretise(tw.model, key * self.resolution_s, "zoh")
        return self.models[key]


def _linear_start(rec: Recording, preset: PlantPreset, config: ReplayConfig) -> tuple[np.ndarray, np.ndarray]:
    """z(0) = [first reading, Th(0), θ̂] and P(0) = diag(σ_y², σ_Th0², σ_θ²) (replay's start, the
    twin's parameter belief: the preset's parameter covariance when it carries one)."""
    theta = preset.twin.as_array()
    z0 = np.concatenate([[float(rec.box_c[0]), _th0(rec, config)], theta])
    p0 = np.zeros((8, 8))
    p0[0, 0] = sigma_y(preset, config) ** 2
    p0[1, 1] = float(preset.twin_initial.th_sigma_c) ** 2
    p0[2:, 2:] = _param_cov(preset)
    return z0, p0


def linear_config(preset: PlantPreset):  # type: ignore[no-untyped-def]
    """The linear twin's settings for a preset: exact ZOH; Q_model the calibrated process noise of a
    :class:`~twinbench.system.plants.CalibratedPreset` (none for a plain preset)."""
    from twinbench.estimators import linear_twin as lt
    from twinbench.system.plants import CalibratedPreset

    if isinstance(preset, CalibratedPreset):
        return lt.LinearTwinConfig(q_model_t_c2=preset.process_noise_t_c2, q_model_th_c2=preset.process_noise_th_c2)
    return lt.LinearTwinConfig()


def _param_cov(preset: PlantPreset) -> np.ndarray:
    """Σ_θ of the twin's parameters (6, 6): the preset's covariance if it has one, else diag(σ²)."""
    cov = getattr(preset, "twin_cov", None)
    if cov is not None:
        return np.array(cov, dtype=np.float64)
    return np.diag(preset.twin_sigma.as_array() ** 2)


def run_linear(
    rec: Recording,
    preset: PlantPreset,
    approach: str,
    det: AnyDetector,
    config: ReplayConfig,
    cache: _LinearCache | None = None,
) -> Signals:
    """UADT-L or MDTS-L over ``rec``, per sample in numpy (the reference of :func:`run_linear_fast`).

    The linear twin's (L3)-(L5) over each interval (rounded as the KF's) with the recorded heater
    and room temperature, (R1)-(R2) for MDTS-L, the detector and the re-arm rule (module docstring).
    """
    from twinbench.estimators import linear_twin as lt

    if approach not in LINEAR_APPROACHES:
        raise TwinbenchError(f"run_linear: approach must be UADT-L or MDTS-L, got {approach!r}")
    if cache is None:
        cache = model_cache(preset, approach, config)  # type: ignore[assignment]
    assert isinstance(cache, _LinearCache)
    tw = cache.twin
    assert isinstance(tw, lt.LinearTwin)
    z0, p0 = _linear_start(rec, preset, config)
    mean, cov = z0[None].copy(), p0[None].copy()
    vp = sigma_y(preset, config) ** 2
    sr = float(sigma_y(preset, config))
    n = rec.n_samples
    o = _empty(n)
    dstate = _detector_state(det)
    resync = _resyncs(det)
    for k in range(n):
        y = float(rec.box_c[k])
        if k > 0:
            d, u = _held(rec, k)
            disc = cache.get(d)
            q = tw.q_for(max(1, int(round(d / cache.resolution_s))) * cache.resolution_s)
            mean, cov = lt.predict(mean, cov, u, disc, q if q.any() else None)
        px, vd = float(mean[0, 0]), float(cov[0, 0, 0])
        dstate, alarm = _watch(det, dstate, o, k, float(rec.time_s[k]), px, math.sqrt(vd), y, sr, vd + vp)
        if alarm and resync:
            mean[0, 1] += y - px
            mean[0, 0] = y
            cov[0, 0, :] = 0.0
            cov[0, :, 0] = 0.0
            cov[0, 0, 0] = vp
            o["perceived_x"][k], o["perceived_sigma"][k] = y, sr
            continue
        if approach == "MDTS-L":
            fx, fv, w = (float(v[0]) for v in fuse_weighted_arrays(np.array([px]), np.array([vd]), np.array([y]), vp))
            o["perceived_x"][k], o["perceived_sigma"][k] = fx, math.sqrt(fv)
            if math.sqrt(vd) > config.reliability_limit_c:
                mdtsl_reset_rows(mean, cov, np.zeros(1, dtype=np.int64), 0, np.array([fx]), np.array([w]), vp)  # (R2)
                o["resets"][k] = 1
        else:
            o["perceived_x"][k], o["perceived_sigma"][k] = px, math.sqrt(vd)
    return Signals(approach, det.name, rec.time_s, rec.box_c, **o)


def run_linear_fast(
    rec: Recording,
    preset: PlantPreset,
    approach: str,
    det: Detector,
    config: ReplayConfig,
    cache: _LinearCache | None = None,
) -> Signals:
    """:func:`run_linear` compiled (:func:`twinbench.studies.replay_kernels.linear_replay`), built-in detectors."""
    from twinbench.estimators import linear_twin as lt
    from twinbench.studies import replay_kernels as rk

    if approach not in LINEAR_APPROACHES:
        raise TwinbenchError(f"run_linear_fast: approach must be UADT-L or MDTS-L, got {approach!r}")
    if cache is None:
        cache = model_cache(preset, approach, config)  # type: ignore[assignment]
    assert isinstance(cache, _LinearCache)
    tw = cache.twin
    assert isinstance(tw, lt.LinearTwin)
    keys = np.maximum(1, np.rint(np.diff(rec.time_s) / cache.resolution_s).astype(np.int64))
    uniq, inv = np.unique(keys, return_inverse=True)
    if uniq.size == 0:
        uniq = np.array([1], dtype=np.int64)
    discs = [cache.get(float(u) * cache.resolution_s) for u in uniq.tolist()]
    key = np.zeros(rec.n_samples, dtype=np.int64)
    key[1:] = inv
    qs = np.array([np.diag(tw.q_for(float(u) * cache.resolution_s)) for u in uniq.tolist()])
    z0, p0 = _linear_start(rec, preset, config)
    n = rec.n_samples
    o = _empty(n)
    _, y, heater, room = _inputs(rec)
    rk.linear_replay(
        _samples(rec, key),
        rk.LinearSpec(
            approach == "MDTS-L",
            np.stack([d.ad for d in discs]),
            np.stack([d.bd for d in discs]),
            np.ascontiguousarray(np.stack([d.dad for d in discs])),
            np.ascontiguousarray(np.stack([d.dbd for d in discs])),
            np.ascontiguousarray(qs[:, 0]),
            np.ascontiguousarray(qs[:, 1]),
            z0,
            p0,
            float(sigma_y(preset, config)),
            float(config.reliability_limit_c),
        ),
        _detector_spec(det),
        _replay_out(o, o["resets"]),
    )
    return Signals(approach, det.name, rec.time_s, rec.box_c, **o)


def run_estimator(
    rec: Recording,
    preset: PlantPreset,
    approach: approaches_mod.Approach,
    det: AnyDetector,
    config: ReplayConfig,
    seed: int = ESTIMATOR_SEED,
) -> Signals:
    """A per-tick (plug-in) estimator over ``rec``, one run, with detector ``det`` and the re-arm rule.

    Sample k: ``step`` with the reading, the heater command and room temperature recorded at
    sample k − 1 (held over the interval; at k = 0 those of sample 0 and interval 0), then the
    detector on the estimate's prior; on an alarm the estimator's ``resync`` hook (if any) is
    applied to the post-step state, the perceived value becomes the reading ± σ_y, and the
    detector is re-armed. ``resets`` counts the estimator's syncs. A stochastic estimator
    (``init_random``) draws from run 0's stream of ``seed``.
    """
    require_non_negative("seed", seed)
    est = approach.make_estimator(_scenario(preset, config))
    resync = getattr(est, "resync", None)
    sr = float(sigma_y(preset, config))
    n = rec.n_samples
    o = _empty(n)
    state = initial_state(est, 1, lambda: harness.estimator_streams(seed, np.array([0])))
    dstate = _detector_state(det)
    for k in range(n):
        y = np.array([float(rec.box_c[k])])
        j = max(k - 1, 0)
        inputs = KnownInputs(heater=np.array([float(rec.heater[j])]), room_c=np.array([float(rec.room_c[j])]))
        interval = float(rec.time_s[k] - rec.time_s[k - 1]) if k > 0 else 0.0
        state, e = est.step(state, y, inputs, interval)
        px, ps, s_var = float(e.prior_x[0]), float(e.prior_sigma[0]), float(e.innovation_var[0])
        dstate, alarm = _watch(det, dstate, o, k, float(rec.time_s[k]), px, ps, float(y[0]), sr, s_var)
        o["resets"][k] = int(bool(e.synced[0]))
        o["perceived_x"][k], o["perceived_sigma"][k] = float(e.x[0]), float(e.sigma[0])
        if alarm and resync is not None and _resyncs(det):
            state = resync(state, y, sr, np.array([True]))
            o["perceived_x"][k], o["perceived_sigma"][k] = float(y[0]), sr
    return Signals(approach.name, det.name, rec.time_s, rec.box_c, **o)


def model_cache(preset: PlantPreset, approach: str, config: ReplayConfig = ReplayConfig()) -> _ModelCache | None:
    """A cache of Kalman models for one preset and approach (None for the twins), to share across runs."""
    from twinbench.baselines import ukf as ukf_mod
    from twinbench.baselines.model import kf_config

    if approach in ("KF", *TRIGGERED_APPROACHES):
        return _ModelCache(_scenario(preset, config), config.kf_interval_resolution_s, None, kf_config(preset))
    if approach in LINEAR_APPROACHES:
        from twinbench.estimators import linear_twin as lt

        return _LinearCache(lt.linear_twin(preset, linear_config(preset)), config.kf_interval_resolution_s)  # type: ignore[return-value]
    if approach == "UKF":
        ucfg = ukf_mod.ukf_config(preset)
        return _ModelCache(
            _scenario(preset, config), config.kf_interval_resolution_s, ukf_mod.state_block_mask(ucfg), ucfg.kf
        )
    return None


def model_caches(
    preset: PlantPreset, approaches: tuple[str, ...], config: ReplayConfig = ReplayConfig()
) -> dict[str, object]:
    """:func:`model_cache` for each approach, shared where the models are the same: one for KF and
    the triggered KFs, the UKF's taken from it (Σ_θ masked), one for UADT-L and MDTS-L."""
    from twinbench.baselines import ukf as ukf_mod
    from twinbench.baselines.model import kf_config

    out: dict[str, object] = {}
    kf: _ModelCache | None = None
    lin: object = None
    for a in approaches:
        if a in ("KF", *TRIGGERED_APPROACHES, "UKF"):
            if kf is None:
                kf = model_cache(preset, "KF", config)
            if a == "UKF":
                uc = model_cache(preset, "UKF", config)
                assert uc is not None
                out[a] = replace(uc, base=kf) if ukf_mod.ukf_config(preset).kf == kf_config(preset) else uc
            else:
                out[a] = kf
        elif a in LINEAR_APPROACHES:
            lin = model_cache(preset, a, config) if lin is None else lin
            out[a] = lin
        else:
            out[a] = model_cache(preset, a, config)
    return out


def run(
    rec: Recording,
    preset: PlantPreset,
    approach: str,
    det: AnyDetector,
    config: ReplayConfig = ReplayConfig(),
    cache: _ModelCache | None = None,
) -> Signals:
    """One approach with one detector over ``rec`` (dispatch to run_twin / run_kf / run_ukf, or
    :func:`run_estimator` for a plug-in); ``cache``: from :func:`model_cache` for the same preset
    and approach, or None."""
    if approach in TWIN_APPROACHES:
        return run_twin(rec, preset, approach, det, config)
    if approach == "KF":
        if isinstance(det, Detector):
            return run_kf_fast(rec, preset, det, config, cache)
        return run_kf(rec, preset, det, config, cache)
    if approach == "UKF":
        if isinstance(det, Detector):
            return run_ukf_fast(rec, preset, det, config, cache)
        return run_ukf(rec, preset, det, config, cache)
    if approach in TRIGGERED_APPROACHES:
        if not isinstance(det, Detector):
            raise TwinbenchError(
                f"detector {det.name} is a plug-in: replay's compiled {approach} runs the built-in "
                "detectors only (plug-in detectors run on KF, UKF and plug-in estimators)"
            )
        return run_kf_fast(rec, preset, det, config, cache, approach)
    if approach in LINEAR_APPROACHES:
        if isinstance(det, Detector):
            return run_linear_fast(rec, preset, approach, det, config, cache)  # type: ignore[arg-type]
        return run_linear(rec, preset, approach, det, config, cache)  # type: ignore[arg-type]
    return run_estimator(rec, preset, replay_approach(approach), det, config)


def all_approaches() -> tuple[str, ...]:
    """Every built-in replay approach: :data:`APPROACHES` (the default set), the linear twins and the
    triggered KFs."""
    return APPROACHES + LINEAR_APPROACHES + TRIGGERED_APPROACHES


def replay_approach(name: str) -> approaches_mod.Approach:
    """A plug-in approach for replay; built-ins other than :func:`all_approaches` are refused."""
    if not registry.is_spec(name) and approaches_mod.REGISTRY.entry(name, "replay").builtin:
        raise TwinbenchError(
            f"unknown replay approach {name!r} (known: {', '.join(all_approaches())}, or a plug-in estimator)"
        )
    return approaches_mod.approach(name, "replay")


def parse_approaches(text: str) -> tuple[str, ...]:
    """Comma-separated replay approaches (built-in or plug-in), checked."""
    names: list[str] = []
    for a in (t.strip() for t in text.split(",") if t.strip()):
        name = a if a in all_approaches() else replay_approach(a).name
        if name in names:
            raise TwinbenchError(f"replay approach {name} listed twice")
        names.append(name)
    if not names:
        raise TwinbenchError("no replay approach given")
    return tuple(names)


def runs_detector(approach: str, det: AnyDetector) -> bool:
    """True if replay pairs ``approach`` with ``det`` (the compiled twins and triggered KFs run built-ins only)."""
    return isinstance(det, Detector) or approach not in (*TWIN_APPROACHES, *TRIGGERED_APPROACHES)


def parse_detectors(text: str | None) -> tuple[str, ...]:
    """``--detectors``: comma-separated names (built-in, plug-in, "module:factory"); None: the built-ins."""
    if text is None:
        return tuple(det_mod.DETECTORS)
    names: list[str] = []
    for d in (t.strip() for t in text.split(",") if t.strip()):
        entry = det_mod.REGISTRY.entry(d, "--detectors")
        entry.load()
        if entry.name in names:
            raise TwinbenchError(f"detector {entry.name} listed twice in --detectors")
        names.append(entry.name)
    if not names:
        raise TwinbenchError("--detectors is empty")
    return tuple(names)


# --- detector settings ---------------------------------------------------------------------------

SWEEP_GRIDS: dict[str, tuple[str, tuple[float, ...]]] = {
    "consistency": ("r", (0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9)),
    "consistency-authors": ("r", (0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9)),
    "nis": ("gate", (1000.0, 500.0, 200.0, 100.0, 50.0, 30.0, 20.0, 15.0, 10.83, 6.635, 3.841, 2.706)),
    "cusum": ("h", (256.0, 128.0, 64.0, 48.0, 32.0, 24.0, 16.0, 12.0, 8.0, 6.0, 4.0, 2.0)),
}
"""The one threshold swept per detector, least to most sensitive (the others stay at their defaults:
consistency K and n, NIS n = 3, CUSUM drift 0.5). NIS gates include the χ²₁ 0.90/0.95/0.99/0.999
quantiles 2.706, 3.841, 6.635, 10.83."""


def with_threshold(name: str, value: float) -> Detector:
    """The named built-in detector at its defaults with its swept threshold set to ``value``."""
    d = det_mod.detector(name)
    if not isinstance(d, Detector):
        raise TwinbenchError(f"detector {name} is a plug-in: it has no threshold to tune")
    return d.with_threshold(value)


def threshold_of(name: str, d: Detector) -> float:
    """The swept threshold's value of a detector."""
    return d.threshold


def first_alarm(sig: Signals, d: AnyDetector, sigma_reading: float) -> int:
    """Index of the first sample where ``d`` fires on ``sig``'s signals (-1: never)."""
    if isinstance(d, Detector):
        from twinbench.studies import replay_kernels as rk

        return int(
            rk.first_alarm(
                int(d.kind),
                float(d.p1),
                float(d.p2),
                int(d.n_consecutive),
                np.ascontiguousarray(sig.prior_x, dtype=np.float64),
                np.ascontiguousarray(sig.prior_sigma, dtype=np.float64),
                np.ascontiguousarray(sig.reading, dtype=np.float64),
                float(sigma_reading),
                np.ascontiguousarray(sig.innovation_var, dtype=np.float64),
            )
        )
    state = _detector_state(d)
    for k in range(sig.time_s.shape[0]):
        state, a = _detect(
            d,
            state,
            k,
            float(sig.time_s[k]),
            float(sig.prior_x[k]),
            float(sig.prior_sigma[k]),
            float(sig.reading[k]),
            sigma_reading,
            float(sig.innovation_var[k]),
        )
        if a:
            return k
    return -1


@dataclass(frozen=True)
class Setting:
    """A detector setting chosen for one approach, and how."""

    approach: str
    detector: AnyDetector
    threshold_name: str
    """The tuned threshold's name ("" for a plug-in detector: none)."""
    threshold: float
    """Its value (NaN for a plug-in detector)."""
    clean: bool
    """True: no alarm on the tuning recording; False: every grid value alarmed (least sensitive kept)."""
    how: str


def choose_settings(
    rec: Recording,
    preset: PlantPreset,
    approaches: tuple[str, ...],
    config: ReplayConfig = ReplayConfig(),
    detector_names: tuple[str, ...] | None = None,
) -> dict[tuple[str, str], Setting]:
    """Per approach and detector, the most sensitive grid threshold (:data:`SWEEP_GRIDS`) with no
    alarm on ``rec`` (a lid-closed run: every alarm there is false). A detector without a grid (a
    plug-in) keeps its default. ``detector_names`` None: those of :data:`SWEEP_GRIDS`.

    By the re-arm rule a run equals the alarm-free run up to its first alarm, so "no alarm" is
    checked on the alarm-free signals (one replay per approach).
    """
    names = tuple(SWEEP_GRIDS) if detector_names is None else detector_names
    out: dict[tuple[str, str], Setting] = {}
    free = alarm_free(rec, preset, approaches, config)
    for a in approaches:
        sig = free[a]
        for name in names:
            if name not in SWEEP_GRIDS:
                out.update(default_settings((a,), (name,)))
                continue
            key, grid = SWEEP_GRIDS[name]
            chosen: float | None = None
            for v in grid:
                if first_alarm(sig, with_threshold(name, v), sigma_y(preset, config)) < 0:
                    chosen = v
                else:
                    break
            clean = chosen is not None
            value = chosen if chosen is not None else grid[0]
            how = (
                f"most sensitive {key} on the grid with no alarm on {rec.name}"
                if clean
                else f"every {key} on the grid alarms on {rec.name}; least sensitive kept"
            )
            out[(a, name)] = Setting(a, with_threshold(name, value), key, float(value), clean, how)
    return out


def default_settings(
    approaches: tuple[str, ...],
    detector_names: tuple[str, ...] | None = None,
) -> dict[tuple[str, str], Setting]:
    """Every detector of ``detector_names`` (None: the built-ins, :data:`twinbench.detectors.base.DETECTORS`)
    at its default for every approach that runs it (:func:`runs_detector`)."""
    names = tuple(det_mod.DETECTORS) if detector_names is None else detector_names
    out = {}
    for a in approaches:
        for name in names:
            d = det_mod.detector(name)
            if not runs_detector(a, d):
                continue
            if isinstance(d, Detector):
                out[(a, name)] = Setting(a, d, d.threshold_name, d.threshold, True, "default")
            else:
                out[(a, name)] = Setting(a, d, "", float("nan"), True, "default (plug-in, no threshold)")
    return out


def replay(
    rec: Recording,
    preset: PlantPreset,
    settings: dict[tuple[str, str], Setting],
    config: ReplayConfig = ReplayConfig(),
    caches: dict[str, object] | None = None,
) -> list[Signals]:
    """Every (approach, detector) of ``settings`` over ``rec``, in the settings' order; ``caches``:
    from :func:`model_caches` for the same preset and config (None: built here)."""
    if caches is None:
        caches = model_caches(preset, tuple(dict.fromkeys(a for a, _ in settings)), config)
    twins = [(key, s) for key, s in settings.items() if key[0] in TWIN_APPROACHES and isinstance(s.detector, Detector)]
    done = dict(
        zip((key for key, _ in twins), run_twins(rec, preset, [(a, s.detector) for (a, _), s in twins], config))
    )  # type: ignore[misc]
    return [
        replace(
            done[(a, name)] if (a, name) in done else run(rec, preset, a, s.detector, config, caches[a]),  # type: ignore[arg-type]
            detector=name,
        )
        for (a, name), s in settings.items()
    ]


def alarm_free(
    rec: Recording,
    preset: PlantPreset,
    approaches: tuple[str, ...],
    config: ReplayConfig = ReplayConfig(),
    caches: dict[str, object] | None = None,
) -> dict[str, Signals]:
    """Each approach without a detector (the figure's lines, :func:`choose_settings`' signals);
    UADT and MDTS in one compiled pass."""
    if caches is None:
        caches = model_caches(preset, approaches, config)
    twins = [a for a in approaches if a in TWIN_APPROACHES]
    done = dict(zip(twins, run_twins(rec, preset, [(a, det_mod.no_detector()) for a in twins], config)))
    return {
        a: done[a] if a in done else run(rec, preset, a, det_mod.no_detector(), config, caches.get(a))  # type: ignore[arg-type]
        for a in approaches
    }


# --- metrics and output ----------------------------------------------------------------------------

ALARM_COLUMNS = ("approach", "detector", "time_s")
EVENT_COLUMNS = ("event", "kind", "time_s")


def alarms_csv(signals: list[Signals]) -> str:
    """``alarms.csv``: approach,detector,time_s (s from the first sample)."""
    lines = [",".join(ALARM_COLUMNS)]
    for s in signals:
        lines += [f"{s.approach},{s.detector},{t:.15g}" for t in s.alarm_times_s.tolist()]
    return "\n".join(lines) + "\n"


def events_csv(events: Events) -> str:
    """``events.csv`` of a results folder: event,kind,time_s (event numbered from 1, kind open/close)."""
    lines = [",".join(EVENT_COLUMNS)]
    lines += [f"{i + 1},{k},{t:.15g}" for i, (k, t) in enumerate(zip(events.kind, events.time_s.tolist()))]
    return "\n".join(lines) + "\n"


def event_metrics(sig: Signals, events: Events | None, margin_s: float = EVENT_MARGIN_S) -> dict[str, object]:
    """Latency per lid opening and false alarms (``summary.json``, the printed table).

    Window of opening i: [open_i, close_i + ``margin_s``]. Latency = first alarm in the window −
    open_i (None: missed). False alarms and their rate per hour are those of :func:`window_metrics`
    — the one definition, as in ``metrics.csv``: the alarms outside every lid *and object* window,
    per hour of the time outside all of them.
    """
    t = sig.alarm_times_s
    wm = window_metrics(sig, events, margin_s)
    out: dict[str, object] = {"alarms": int(t.size)}
    if events is not None:
        per_event = []
        for i, (lo, hi) in enumerate(events.intervals):
            w = (t >= lo) & (t <= hi + margin_s)
            per_event.append(
                {
                    "opening": i + 1,
                    "open_s": lo,
                    "close_s": hi if math.isfinite(hi) else None,
                    "latency_s": float(t[w][0] - lo) if w.any() else None,
                    "alarms_in_window": int(w.sum()),
                }
            )
        out["openings"] = per_event
    out["false_alarms"] = wm.false_alarms
    out["false_alarms_per_hour"] = wm.false_alarms_per_hour
    return out


def synced_samples(sig: Signals) -> np.ndarray:
    """(n_samples,) bool: the samples at which the approach took the reading into its state by its
    own rule — KF and UKF every sample without an alarm (their update; every sample where an alarm
    does not re-synchronise), MDTS / MDTS-L their reliability resets, the triggered KFs their
    triggered updates, a plug-in estimator its ``synced`` ticks, UADT / UADT-L none. The re-arm
    rule's re-synchronisations are the alarms, counted apart."""
    if sig.approach in ("KF", "UKF"):
        return ~sig.alarm if sig.alarm_resyncs else np.ones(sig.alarm.shape[0], dtype=bool)
    return np.asarray(sig.resets) > 0


def syncs_of(sig: Signals) -> int:
    """Samples with a sync (:func:`synced_samples`); a sample holds one reset at most."""
    if sig.approach in ("KF", "UKF"):
        return int(synced_samples(sig).sum())
    return int(sig.resets.sum())


RESET_SHARE_COLUMNS = ("approach", "detector", "hour", "samples", "synced", "reset_share")
"""Columns of ``reset_share.csv``: per approach, detector and hour of the recording (0-based, from
its first sample), the samples, those with a sync (:func:`synced_samples`) and their share."""


def reset_share_by_hour(sig: Signals) -> list[tuple[int, int, int]]:
    """(hour, samples, synced samples) per whole hour of the recording from its first sample (the
    last, partial hour included): how the share of samples with a reset grows as an approach's σ
    stops shrinking (a share of 1: the twin reads the sensor at every sample and is no twin)."""
    t = np.asarray(sig.time_s, dtype=float)
    hour = np.floor((t - t[0]) / 3600.0).astype(np.int64) if t.size else np.zeros(0, dtype=np.int64)
    synced = synced_samples(sig)
    return [(int(h), int((hour == h).sum()), int(synced[hour == h].sum())) for h in np.unique(hour)]


def reset_share_csv(signals: list[Signals]) -> str:
    """The text of ``reset_share.csv`` (:data:`RESET_SHARE_COLUMNS`)."""
    lines = [",".join(RESET_SHARE_COLUMNS)]
    for s in signals:
        for h, n, k in reset_share_by_hour(s):
            lines.append(f"{s.approach},{s.detector},{h},{n},{k},{_g(k / n)}")
    return "\n".join(lines) + "\n"


class WindowLatency(NamedTuple):
    """Detection of one labelled window (a lid opening or an object in the box) by one detector."""

    label: str
    """'lid', 'object' or 'setpoint' (a set-point change: scored, never excluded from false alarms)."""
    index: int
    """1-based, per label."""
    start_s: float
    end_s: float
    """Close / removal time (inf: never closed)."""
    latency_s: float | None
    """First alarm in [start, end + margin] − start (None: missed)."""
    alarms_in_window: int


class WindowMetrics(NamedTuple):
    """Per-event metrics of one (approach, detector) over a recording (:func:`window_metrics`)."""

    windows: tuple[WindowLatency, ...]
    alarms: int
    false_alarms: int
    """Alarms outside every window (lid and object, each to its end + margin)."""
    outside_h: float
    """Hours of the recording outside every window."""
    false_alarms_per_hour: float | None
    syncs: int
    syncs_per_hour: float | None
    duration_h: float


def _union_length(spans: list[tuple[float, float]]) -> float:
    total, cur_lo, cur_hi = 0.0, None, None
    for lo, hi in sorted(spans):
        if cur_hi is None or lo > cur_hi:
            if cur_hi is not None:
                total += cur_hi - cur_lo  # type: ignore[operator]
            cur_lo, cur_hi = lo, hi
        else:
            cur_hi = max(cur_hi, hi)
    if cur_hi is not None:
        total += cur_hi - cur_lo  # type: ignore[operator]
    return total


SETPOINT_CODE = "set_temperature_desired"
"""The event code of a set-point change (upstream's events files), scored by :func:`window_metrics`."""


def window_metrics(sig: Signals, events: Events | None, margin_s: float = EVENT_MARGIN_S) -> WindowMetrics:
    """Latency per lid opening and per object window, false alarms outside all of them, syncs.

    Window of a lid opening i: [open_i, close_i + ``margin_s``]; of object j: [add_j, remove_j +
    ``margin_s``] (the object changes the box's heat capacity and losses while it is in: the model
    is wrong all that time). Latency = first alarm in the window − its start (None: missed). False
    alarms are the alarms outside every window, per hour of the time outside them. A set-point
    change (code ``set_temperature_desired``) is scored as an event of its own — label
    ``setpoint``, window [change, change + ``margin_s``], its first alarm and its alarms — but opens
    no window: the recorded heater command is replay's input, so the model follows the change and
    an alarm there is still a false alarm. Other annotations are not scored. Every detector is run with the same re-arm
    rule (module docstring), so the counts compare like with like.
    """
    t = sig.alarm_times_s
    t0, t1 = float(sig.time_s[0]), float(sig.time_s[-1])
    total_s = t1 - t0
    inside = np.zeros(t.shape, dtype=bool)
    rows: list[WindowLatency] = []
    spans: list[tuple[float, float]] = []
    if events is not None:
        from twinbench.data.recordings import LABELS

        for label in LABELS:
            for i, (lo, hi) in enumerate(events.windows(label)):
                end = hi + margin_s
                w = (t >= lo) & (t <= end)
                inside |= w
                a, b = max(lo, t0), min(end, t1)
                if b > a:
                    spans.append((a, b))
                rows.append(
                    WindowLatency(
                        label, i + 1, float(lo), float(hi), float(t[w][0] - lo) if w.any() else None, int(w.sum())
                    )
                )
        changes = [a.time_s for a in events.annotations if a.code == SETPOINT_CODE]
        for i, lo in enumerate(changes):
            w = (t >= lo) & (t <= lo + margin_s)
            first = float(t[w][0] - lo) if w.any() else None
            rows.append(WindowLatency("setpoint", i + 1, float(lo), float(lo), first, int(w.sum())))
    outside_s = max(total_s - _union_length(spans), 0.0)
    fa = int((~inside).sum())
    n_sync = syncs_of(sig)
    return WindowMetrics(
        tuple(rows),
        int(t.size),
        fa,
        outside_s / 3600.0,
        (fa / (outside_s / 3600.0)) if outside_s > 0 else None,
        n_sync,
        (n_sync / (total_s / 3600.0)) if total_s > 0 else None,
        total_s / 3600.0,
    )


METRIC_COLUMNS = (
    "approach",
    "detector",
    "threshold_name",
    "threshold",
    "duration_h",
    "alarms",
    "resets",
    "syncs",
    "syncs_per_hour",
    "lid_windows",
    "lid_detected",
    "lid_latency_mean_s",
    "object_windows",
    "object_detected",
    "object_latency_mean_s",
    "false_alarms",
    "outside_h",
    "false_alarms_per_hour",
)
"""Columns of ``metrics.csv`` (one row per approach and detector)."""
LATENCY_COLUMNS = ("approach", "detector", "label", "window", "start_s", "end_s", "latency_s", "alarms_in_window")
"""Columns of ``window_latency.csv`` (one row per approach, detector and labelled window)."""


def _g(v: float | None) -> str:
    return "" if v is None or not math.isfinite(v) else f"{v:.15g}"


def metrics_csv(
    signals: list[Signals],
    settings: dict[tuple[str, str], Setting],
    events: Events | None,
    margin_s: float = EVENT_MARGIN_S,
) -> tuple[str, str]:
    """``metrics.csv`` and ``window_latency.csv`` (columns :data:`METRIC_COLUMNS`, :data:`LATENCY_COLUMNS`;
    blank: none / missed / not applicable)."""
    lines = [",".join(METRIC_COLUMNS)]
    lat = [",".join(LATENCY_COLUMNS)]
    for s in signals:
        st = settings[(s.approach, s.detector)]
        m = window_metrics(s, events, margin_s)
        cells: list[str] = [
            s.approach,
            s.detector,
            st.threshold_name,
            _g(st.threshold),
            _g(m.duration_h),
            str(m.alarms),
            str(syncs_of(s)),  # resets: the syncs of every approach (a KF's updates too, as a plug-in's)
            str(m.syncs),
            _g(m.syncs_per_hour),
        ]
        for label in ("lid", "object"):
            ws = [w for w in m.windows if w.label == label]
            got = [w.latency_s for w in ws if w.latency_s is not None]
            cells += [str(len(ws)), str(len(got)), _g(float(np.mean(got)) if got else None)]
        cells += [str(m.false_alarms), _g(m.outside_h), _g(m.false_alarms_per_hour)]
        lines.append(",".join(cells))
        lat += [
            f"{s.approach},{s.detector},{w.label},{w.index},{_g(w.start_s)},{_g(w.end_s)},{_g(w.latency_s)},"
            f"{w.alarms_in_window}"
            for w in m.windows
        ]
    return "\n".join(lines) + "\n", "\n".join(lat) + "\n"


def metrics_table(
    signals: list[Signals],
    settings: dict[tuple[str, str], Setting],
    events: Events | None,
    margin_s: float = EVENT_MARGIN_S,
) -> str:
    """Text table of ``metrics.csv``: syncs per hour, lid and object detection, false alarms per hour."""
    head = (
        f"{'approach':<7} {'detector':<20} {'syncs/h':>8} {'lid det':>8} {'lid lat':>8} {'obj det':>8} "
        f"{'obj lat':>8} {'FA/h':>7}"
    )
    lines = [head]
    for s in signals:
        m = window_metrics(s, events, margin_s)
        cells = []
        for label in ("lid", "object"):
            ws = [w for w in m.windows if w.label == label]
            got = [w.latency_s for w in ws if w.latency_s is not None]
            cells += [f"{len(got)}/{len(ws)}" if ws else "-", f"{np.mean(got):.0f} s" if got else "-"]
        fah = "-" if m.false_alarms_per_hour is None else f"{m.false_alarms_per_hour:.1f}"
        sph = "-" if m.syncs_per_hour is None else f"{m.syncs_per_hour:.0f}"
        lines.append(
            f"{s.approach:<7} {s.detector:<20} {sph:>8} {cells[0]:>8} {cells[1]:>8} {cells[2]:>8} "
            f"{cells[3]:>8} {fah:>7}"
        )
    return "\n".join(lines)


def summary(
    rec: Recording,
    preset: PlantPreset,
    settings: dict[tuple[str, str], Setting],
    signals: list[Signals],
    events: Events | None,
    config: ReplayConfig,
    margin_s: float = EVENT_MARGIN_S,
) -> dict[str, object]:
    """``summary.json`` content: inputs, settings and per (approach, detector) metrics."""
    rows = []
    for s in signals:
        st = settings[(s.approach, s.detector)]
        m = event_metrics(s, events, margin_s)
        rows.append(
            {
                "approach": s.approach,
                "detector": s.detector,
                "threshold_name": st.threshold_name,
                "threshold": st.threshold,
                "setting_clean": st.clean,
                "setting_how": st.how,
                "n_consecutive": st.detector.n_consecutive if isinstance(st.detector, Detector) else None,
                "resets": syncs_of(s),
                "reset_share_by_hour": [k / n for _, n, k in reset_share_by_hour(s)],
                **m,
            }
        )
    return {
        "recording": str(rec.source),
        "n_samples": rec.n_samples,
        "duration_s": float(rec.time_s[-1]),
        "layout": rec.layout,
        "preset": preset.name,
        "preset_source": preset.source,
        "sigma_reading_c": sigma_y(preset, config),
        "config": config,
        "events": None
        if events is None
        else {"file": str(events.source), "intervals_s": events.intervals, "margin_s": margin_s},
        "re_arm_rule": (
            "on alarm: T := reading, sigma_T := sigma_reading, Th shifted by the same amount, "
            "detector state zeroed; the next alarm can fire from the next sample"
        ),
        "results": rows,
    }


def table(summ: dict[str, object]) -> str:
    """Text table: approach × detector → threshold, latency per opening, false alarms."""
    rows = summ["results"]
    assert isinstance(rows, list)
    n_open = max((len(r.get("openings", [])) for r in rows), default=0)
    head = (
        f"{'approach':<6} {'detector':<20} {'threshold':>12}"
        + "".join(f" {'lat' + str(i + 1) + ' (s)':>9}" for i in range(n_open))
        + f" {'false':>6} {'FA/h':>7} {'resets':>6}"
    )
    lines = [head]
    for r in rows:
        lat = ""
        for e in r.get("openings", []):
            v = e["latency_s"]
            lat += f" {('miss' if v is None else f'{v:.0f}'):>9}"
        fah = r["false_alarms_per_hour"]
        thr = (f"{r['threshold_name']}={r['threshold']:g}" if r["threshold_name"] else "-") + (
            "" if r["setting_clean"] else "!"
        )
        lines.append(
            f"{r['approach']:<6} {r['detector']:<20} {thr:>12}{lat} {r['false_alarms']:>6} "
            f"{('-' if fah is None else f'{fah:.1f}'):>7} {r['resets']:>6}"
        )
    return "\n".join(lines)


FIGURE_DETECTOR = "nis"
"""The detector whose scored runs the replay figure plots (when it ran; else the first one)."""


def figure_detector(signals: list[Signals]) -> str | None:
    """The detector of the runs the replay figure draws: :data:`FIGURE_DETECTOR` if it ran, else the
    first detector of ``signals`` (None: no signals)."""
    dets = list(dict.fromkeys(s.detector for s in signals))
    return FIGURE_DETECTOR if FIGURE_DETECTOR in dets else (dets[0] if dets else None)


def write_folder(
    out: Path,
    rec: Recording,
    preset: PlantPreset,
    settings: dict[tuple[str, str], Setting],
    signals: list[Signals],
    events: Events | None,
    config: ReplayConfig,
    command: list[str],
    caches: dict[str, object] | None = None,
    style: str | None = "screen",
) -> dict[str, object]:
    """Write alarms.csv, summary.json, manifest.json, (events.csv) and the figures atomically to ``out``
    (``style``: the figures', screen or paper; None: no figures, ``--no-figures``)."""
    from twinbench.output import results

    summ = summary(rec, preset, settings, signals, events, config)
    with results.atomic_dir(out) as tmp:
        results.write_text(tmp, "alarms.csv", alarms_csv(signals))
        if events is not None:
            results.write_text(tmp, "events.csv", events_csv(events))
        results.write_text(tmp, "summary.json", results.dumps(summ))
        per_run, per_window = metrics_csv(signals, settings, events)
        results.write_text(tmp, "metrics.csv", per_run)
        results.write_text(tmp, "reset_share.csv", reset_share_csv(signals))
        if events is not None:
            results.write_text(tmp, "window_latency.csv", per_window)
        resolved = {
            "recording": str(rec.source),
            "preset": preset,
            "config": config,
            "settings": {f"{a}/{d}": s for (a, d), s in settings.items()},
        }
        results.write_text(tmp, "manifest.json", results.dumps(results.manifest(resolved, 0, command)))
        if style is not None:
            draw_figures(tmp, rec, preset, signals, events, config, caches, style)
    return summ


def draw_figures(
    folder: Path,
    rec: Recording,
    preset: PlantPreset,
    signals: list[Signals],
    events: Events | None,
    config: ReplayConfig,
    caches: dict[str, object] | None,
    style: str,
) -> None:
    """The replay figure (each approach's prior ± 2σ, alarms, event windows) and the reset shares by
    hour; the alarm-free runs they draw are replayed here (``caches``: the models, None: made)."""
    from twinbench.output import figures  # matplotlib: imported only when the figures are drawn

    names = tuple(dict.fromkeys(s.approach for s in signals))
    if caches is None:
        caches = model_caches(preset, names, config)
    free = alarm_free(rec, preset, names, config, caches)
    scored = figure_detector(signals)
    runs = {s.approach: s for s in signals if s.detector == scored}
    figures.replay_figure(
        rec.time_s,
        rec.box_c,
        {
            a: (runs[a].prior_x, runs[a].prior_sigma) if a in runs else (f.prior_x, f.prior_sigma)
            for a, f in free.items()
        },
        {f"{s.approach}/{s.detector}": s.alarm_times_s for s in signals},
        None if events is None else events.intervals,
        folder,
        object_windows_s=() if events is None else events.windows("object"),
        annotations=() if events is None else tuple((a.time_s, a.text or a.code) for a in events.annotations),
        style=figures.STYLES[style],
        scoring=figures.ReplayScoring(scored, EVENT_MARGIN_S),
    )
    by_hour = {a: np.array(reset_share_by_hour(s), dtype=float).reshape(-1, 3) for a, s in free.items()}
    figures.reset_share_figure(
        {a: (h[:, 0], h[:, 2] / h[:, 1]) for a, h in by_hour.items()}, folder, style=figures.STYLES[style]
    )
