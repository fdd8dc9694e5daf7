"""Replay's compiled passes against their per-sample references (1e-9), and the triggered KFs' rules."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from twinbench.data import recordings as data
from twinbench.detectors import base as detectors
from twinbench.studies import calibration, replay
from twinbench.system import plants

PRESET = plants.incubator()
CONFIG = replay.ReplayConfig(th0_c=30.0)
FIELDS = ("prior_x", "prior_sigma", "innovation_var", "perceived_x", "perceived_sigma")


def _recording(n: int = 240, seed: int = 1) -> data.Recording:
    """The preset's true plant under a random heater schedule, jittered intervals (3.00-3.12 s and
    one 9 s gap), readings N(0, 0.2²) and a 3 °C drop over samples 100-119 (a lid-like event, so
    the detectors alarm and the re-arm rule runs)."""
    rng = np.random.default_rng(seed)
    dt = np.round(3.0 + rng.uniform(0.0, 0.12, n - 1), 2)
    dt[60] = 9.0
    t = np.r_[0.0, np.cumsum(dt)]
    h = (rng.uniform(size=n) < 0.5).astype(np.int8)
    h = np.repeat(h[::15], 15)[:n]
    room = 21.0 + 0.5 * np.sin(t / 600.0)
    tmpl = data.Recording("fast", t, np.full(n, 30.0), room, h, Path("fast"), 0, data.LAYOUTS["cal2023"])
    rec = calibration.simulate_recording(tmpl, PRESET.truth, 30.0, 0.2, seed)
    y = rec.box_c.copy()
    y[100:120] -= 3.0
    return dataclasses.replace(rec, box_c=y)


REC = _recording()


def _close(a: replay.Signals, b: replay.Signals) -> None:
    np.testing.assert_array_equal(a.alarm, b.alarm)
    np.testing.assert_array_equal(a.resets, b.resets)
    for f in FIELDS:
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0.0, atol=1e-9, err_msg=f)


@pytest.mark.parametrize("name", list(detectors.DETECTORS) + ["none"])
def test_compiled_kf_and_ukf_equal_the_per_sample_filters(name: str) -> None:
    det = detectors.no_detector() if name == "none" else detectors.detector(name)
    assert isinstance(det, detectors.Detector)
    kc, uc = replay.model_cache(PRESET, "KF", CONFIG), replay.model_cache(PRESET, "UKF", CONFIG)
    fast_kf = replay.run_kf_fast(REC, PRESET, det, CONFIG, kc)  # type: ignore[arg-type]
    _close(fast_kf, replay.run_kf(REC, PRESET, det, CONFIG, kc))  # type: ignore[arg-type]
    fast_ukf = replay.run_ukf_fast(REC, PRESET, det, CONFIG, uc)  # type: ignore[arg-type]
    _close(fast_ukf, replay.run_ukf(REC, PRESET, det, CONFIG, uc))  # type: ignore[arg-type]
    if name != "none":
        assert fast_kf.alarm.any() and fast_ukf.alarm.any()  # the re-arm path was taken


@pytest.mark.parametrize("approach", replay.LINEAR_APPROACHES)
@pytest.mark.parametrize("name", ["consistency", "nis", "cusum", "none"])
def test_compiled_linear_twin_equals_the_per_sample_numpy_one(approach: str, name: str) -> None:
    det = detectors.no_detector() if name == "none" else detectors.detector(name)
    assert isinstance(det, detectors.Detector)
    preset = dataclasses.replace(PRESET, twin_sigma=plants.ParamUncertainty(*(3 * PRESET.twin_sigma.as_array())))
    config = dataclasses.replace(CONFIG, reliability_limit_c=0.15)  # low enough for resets on 240 samples
    cache = replay.model_cache(preset, approach, config)
    fast = replay.run_linear_fast(REC, preset, approach, det, config, cache)  # type: ignore[arg-type]
    _close(fast, replay.run_linear(REC, preset, approach, det, config, cache))  # type: ignore[arg-type]
    if approach == "MDTS-L" and name == "none":
        assert fast.resets.sum() > 0  # the (R2) reset path was taken


def test_uadt_l_never_syncs_and_an_alarm_resets_its_t_to_the_reading() -> None:
    uadt = replay.run(REC, PRESET, "UADT-L", detectors.no_detector(), CONFIG)
    assert uadt.resets.sum() == 0
    sig = replay.run(REC, PRESET, "UADT-L", detectors.detector("nis"), CONFIG)
    k = int(np.flatnonzero(sig.alarm)[0])
    assert sig.perceived_x[k] == REC.box_c[k] and sig.perceived_sigma[k] == CONFIG.sensor.sigma_c
    np.testing.assert_array_equal(sig.prior_x[: k + 1], uadt.prior_x[: k + 1])


def test_triggered_kfs_follow_their_triggers() -> None:
    from twinbench.baselines import triggered_kf as tkf

    none = detectors.no_detector()
    kf = replay.run(REC, PRESET, "KF", none, CONFIG)
    ikf = replay.run(REC, PRESET, "IKF", none, CONFIG)
    delta = tkf.IKFConfig().delta_c
    np.testing.assert_array_equal(ikf.resets == 1, np.abs(REC.box_c - ikf.prior_x) >= delta)
    pkf = replay.run(REC, PRESET, "PKF", none, CONFIG)
    n = tkf.PKFConfig().period_ticks
    np.testing.assert_array_equal(np.flatnonzero(pkf.resets), np.arange(n - 1, REC.n_samples, n))
    vkf = replay.run(REC, PRESET, "VKF", none, CONFIG)
    np.testing.assert_array_equal(vkf.resets == 1, vkf.prior_sigma**2 >= tkf.VKFConfig().threshold_c2)
    # between syncs the triggered filter only predicts: its perceived value is its prior
    quiet = pkf.resets == 0
    np.testing.assert_array_equal(pkf.perceived_x[quiet], pkf.prior_x[quiet])
    # at a sync it is the KF's update of the same prior (the KF's arithmetic, K2-K3)
    assert kf.resets.sum() == 0 and ikf.resets.sum() > 0


def test_compiled_first_alarm_equals_the_loop() -> None:
    free = replay.run(REC, PRESET, "KF", detectors.no_detector(), CONFIG)
    for name in detectors.DETECTORS:
        for v in replay.SWEEP_GRIDS[name][1]:
            d = replay.with_threshold(name, v)
            state, loop = replay._detector_state(d), -1
            for k in range(REC.n_samples):
                state, a = replay._detect(
                    d,
                    state,
                    k,
                    float(free.time_s[k]),
                    float(free.prior_x[k]),
                    float(free.prior_sigma[k]),
                    float(free.reading[k]),
                    CONFIG.sensor.sigma_c,
                    float(free.innovation_var[k]),
                )
                if a:
                    loop = k
                    break
            assert replay.first_alarm(free, d, CONFIG.sensor.sigma_c) == loop, (name, v)


def test_new_replay_approaches_are_known_and_plugin_detectors_refused_where_compiled_only() -> None:
    assert replay.parse_approaches("UADT-L,MDTS-L,VKF,IKF,PKF") == ("UADT-L", "MDTS-L", "VKF", "IKF", "PKF")
    assert not replay.runs_detector("VKF", object())  # type: ignore[arg-type]
    assert replay.runs_detector("MDTS-L", object())  # type: ignore[arg-type]
    with pytest.raises(replay.TwinbenchError, match="plug-in"):
        replay.run(REC, PRESET, "VKF", _PlugIn(), CONFIG)  # type: ignore[arg-type]


class _PlugIn:
    """A plug-in detector (not a built-in): never alarms."""

    name = "plug"

    def init(self, n_runs: int) -> None:
        return None

    def step(self, state: None, signals: object) -> tuple[None, np.ndarray]:
        return None, np.zeros(1, dtype=bool)


def test_twins_in_lanes_equal_one_pass_each() -> None:
    lanes = [(a, detectors.detector(n)) for a in replay.TWIN_APPROACHES for n in detectors.DETECTORS]
    lanes += [(a, detectors.no_detector()) for a in replay.TWIN_APPROACHES]
    multi = replay.run_twins(REC, PRESET, lanes, CONFIG)  # type: ignore[arg-type]
    assert any(s.alarm.any() for s in multi) and any(s.resets.any() for s in multi)
    for (a, d), m in zip(lanes, multi):
        one = replay.run_twin(REC, PRESET, a, d, CONFIG)
        assert (m.approach, m.detector) == (a, d.name)
        for f in (*FIELDS, "alarm", "resets"):
            np.testing.assert_array_equal(getattr(m, f), getattr(one, f), err_msg=f"{a}/{d.name} {f}")
