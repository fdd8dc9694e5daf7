"""The compiled tick loop of the per-tick estimators equals the per-tick numpy loop (its reference)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twinbench.detectors import base as detectors
from twinbench.engines import model_loop as ml
from twinbench.engines import tick_loop as tl
from twinbench.estimators.approaches import approach
from twinbench.system import tanks

FIELDS = (
    "true_t",
    "perceived_t",
    "perceived_sigma",
    "reading",
    "model_t",
    "sigma_model",
    "sigma_fused",
    "innovation_var",
    "sigma_reading",
    "final_twin_sigma",
)
ESTIMATORS = ("EKF", "UKF", "UADT-L", "MDTS-L", "VKF", "IKF", "PKF")
CASES = [  # (plant, seconds, fault, detector)
    (tanks.water_tank, 10.0, None, None),
    (tanks.water_tank, 10.0, "leak", "nis"),
    (tanks.three_tank, 60.0, None, None),
    (tanks.three_tank, 60.0, "stuck-pump", "cusum"),
    (tanks.three_tank, 60.0, "clogged-pipe", "consistency"),
]


def _both(make, seconds, fault, det, name, runs=3):  # type: ignore[no-untyped-def]
    m = make()
    sc = ml.ModelScenario(m, seconds, m.reliability_limit, fault=fault, fault_start_s=seconds / 2 if fault else 0.0)
    d = None if det is None else detectors.detector(det)
    est = approach(name).make_model_estimator(m)
    fast = tl.run_compiled(sc, name, est, np.arange(runs), 5, d)
    slow = ml.run_model(sc, name, None, est, np.arange(runs), 5, d, stepwise=True)
    return fast, slow


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0].__name__}-{c[2]}-{c[3]}")
@pytest.mark.parametrize("name", ESTIMATORS)
def test_compiled_tick_loop_equals_the_numpy_loop(case, name: str) -> None:  # type: ignore[no-untyped-def]
    """Every output within 1e-12 relative, the decisions exactly. (On the project's machine the
    values are bit for bit too, except the three-tank's linear twins: the compiled loop follows
    the summation order of the OpenBLAS kernels numpy picks there, an order another CPU's kernels
    need not share, so bit-identity is not asserted.)"""
    fast, slow = _both(*case, name)
    assert fast is not None
    for f in ("command", "syncs", "alarm_tick"):
        assert np.array_equal(getattr(fast, f), getattr(slow, f)), f
    for f in FIELDS:
        a, b = getattr(fast, f), getattr(slow, f)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0.0, err_msg=f)
    assert (fast.detector, fast.fault, fast.approach) == (slow.detector, slow.fault, slow.approach)
    if case[3] is not None and case[2] is not None:
        assert (fast.alarm_tick >= 0).any() or name != "EKF"  # the EKF's detector sees the fault


def test_run_model_takes_the_compiled_loop_and_runs_do_not_depend_on_batching() -> None:
    m = tanks.three_tank()
    sc = ml.ModelScenario(m, 30.0, m.reliability_limit)
    est = approach("UKF").make_model_estimator(m)
    whole = ml.run_model(sc, "UKF", None, est, np.arange(5), 2)
    part = ml.run_model(sc, "UKF", None, est, np.array([3, 4]), 2)
    assert np.array_equal(whole.perceived_sigma[3:], part.perceived_sigma)
    compiled = tl.run_compiled(sc, "UKF", est, np.arange(5), 2, None)
    assert compiled is not None and np.array_equal(compiled.perceived_sigma, whole.perceived_sigma)


class _Quiet:
    """A plug-in detector that never alarms."""

    def init(self, n_runs: int) -> np.ndarray:
        return np.zeros(n_runs)

    def step(self, state: np.ndarray, signals: detectors.DetectorSignals) -> tuple[np.ndarray, np.ndarray]:
        return state, np.zeros(signals.reading.shape, dtype=bool)


def test_cases_it_does_not_cover_keep_the_numpy_loop() -> None:
    from twinbench.baselines.model_filters import BatchEKF
    from twinbench.system.model import derivative

    m = tanks.water_tank()
    sc = ml.ModelScenario(m, 2.0, m.reliability_limit)
    ekf = approach("EKF").make_model_estimator(m)
    runs = np.arange(2)
    plugin = detectors.PluginDetector("quiet", _Quiet(), "test")
    assert tl.run_compiled(sc, "EKF", ekf, runs, 1, plugin) is None  # a plug-in detector

    @dataclasses.dataclass(frozen=True)
    class MyEKF(BatchEKF):
        name: str = "mine"

    assert tl.run_compiled(sc, "mine", MyEKF(m), runs, 1, None) is None  # not one of the built-ins
    assert tl.run_compiled(sc, "EKF", BatchEKF(tanks.water_tank()), runs, 1, None) is None  # another model

    @derivative
    def f(x, c, th, out):  # type: ignore[no-untyped-def]  # the water tank's (the σ = 0 check at load)
        b = (1.0 / th[2]) * 9.81
        out[0] = (th[0] * (1.0 / th[1]) - (b * x[0]) * c) - th[3] * x[0]

    local = dataclasses.replace(m, derivative=f)
    assert tl.kernel(local) is None  # not importable: the numpy loop runs it
    tr = ml.run_model(ml.ModelScenario(local, 2.0, m.reliability_limit), "EKF", None, BatchEKF(local), runs, 1)
    assert np.isfinite(tr.perceived_t).all()
    tr = ml.run_model(sc, "EKF", None, ekf, runs, 1, plugin)
    assert tr.detector == "quiet" and (tr.alarm_tick == -1).all()
