"""KF (filterpy): steady-state gain against control.dlqe; closed-loop consistency and syncs."""

from __future__ import annotations

import control
import numpy as np
import pytest

from twinbench.analysis import metrics
from twinbench.baselines import kf
from twinbench.baselines import model as mdl
from twinbench.engines import harness
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import APPROACHES
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario


@pytest.mark.parametrize("q", [1e-4, 1e-2])
def test_steady_state_gain_matches_dlqe(q: float) -> None:
    """Constant Q, R: after many steps filterpy's K satisfies F K = L of dlqe (predictor form).

    dlqe's estimator is x̂⁻_{k+1} = F x̂⁻_k + B u + L (y_k − H x̂⁻_k), so L = F P Hᵀ S⁻¹ = F K
    with P the steady prior covariance, which is dlqe's P.
    """
    sc = paper_scenario(plants.paper())
    m = mdl.build(sc, mdl.KFConfig(q_model_t_c2=q, q_model_th_c2=q, param_noise=False))
    f = kf.new_filter(m)
    for _ in range(2000):
        f.predict(u=np.array([[1.0], [21.0]]), B=m.b, F=m.f, Q=m.q_model)
        f.update(z=30.0)
    big_l, p, _ = control.dlqe(m.f, np.eye(2), mdl.H, m.q_model, np.array([[m.r_c2]]))
    np.testing.assert_allclose(m.f @ f.K, big_l, rtol=0, atol=1e-6)
    np.testing.assert_allclose(f.K, np.linalg.solve(m.f, big_l), rtol=0, atol=1e-6)
    np.testing.assert_allclose(f.P_prior, p, rtol=0, atol=1e-6)


@pytest.fixture(scope="module")
def kf_trace() -> Trace:
    """KF in the closed loop on the paper preset: 20 runs x 600 s."""
    sc = paper_scenario(plants.paper(), 600.0)
    return harness.run(sc, APPROACHES["KF"], 20, 0)


def test_closed_loop_nis_inside_chi2_band(kf_trace: Trace) -> None:
    """Default Q (Q_param + (0.01 °C)² per tick): NIS, averaged over runs, inside its 95 % band.

    Measured at the defaults: NIS mean 0.85 in [0.48, 1.71]; 92 % of ticks inside the band.
    """
    ni = metrics.nis(kf_trace)
    assert ni is not None and ni.n_runs == 20
    lo, hi = ni.band95
    assert lo < ni.mean < hi
    assert ni.frac_in_band95 > 0.85
    ne = metrics.nees(kf_trace)
    assert ne is not None and ne.band95[0] < ne.mean < ne.band95[1]


def test_closed_loop_coverage(kf_trace: Trace) -> None:
    assert 0.9 < metrics.coverage(kf_trace, 2.0) <= 1.0


def test_syncs_every_tick(kf_trace: Trace) -> None:
    n_ticks = kf_trace.time_s.size
    assert n_ticks == 201
    assert np.all(kf_trace.syncs.sum(axis=1) == n_ticks)
    assert metrics.syncs_per_run(kf_trace) == n_ticks


def test_registered_baselines_build_their_estimators() -> None:
    sc = paper_scenario(plants.paper(), 30.0)
    for name in ("KF", "UKF", "BKF"):
        a = APPROACHES[name]
        assert a.code is None and a.uncertainty_aware
        est = a.make_estimator(sc)
        assert est.name == name and est.uncertainty_aware


def _same_trace(a: Trace, b: Trace) -> bool:
    return all(
        np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True)
        for f in (
            "true_t",
            "perceived_t",
            "perceived_sigma",
            "command",
            "model_t",
            "innovation_var",
            "syncs",
            "alarm_tick",
        )
    )


@pytest.mark.parametrize("n_runs", [1, 5])
def test_stacked_kf_is_filterpy_bit_for_bit_step_by_step(n_runs: int) -> None:
    """StackedKF (the KF approach) = one filterpy KalmanFilter per run, every tick, to the last bit."""
    sc = paper_scenario(plants.paper(), 60.0)
    ref, new = kf.make_kf(sc), kf.make_stacked_kf(sc)
    rs, ns = ref.init(n_runs), new.init(n_runs)
    rng = np.random.default_rng(3)
    for tick in range(40):
        z = 21.0 + rng.normal(0.0, 0.5, n_runs)
        heat = rng.integers(0, 2, n_runs).astype(float)
        rs, a = ref.step(rs, z, heat, 0.0 if tick == 0 else 3.0)
        ns, b = new.step(ns, z, heat, 0.0 if tick == 0 else 3.0)
        for fa, fb in zip(a, b):
            assert np.array_equal(fa, fb)
        assert np.array_equal(np.stack([f.x for f in rs]), ns.x)
        assert np.array_equal(np.stack([f.P for f in rs]), ns.p)


def test_stacked_kf_closed_loop_with_fault_and_detector_equals_filterpy() -> None:
    """Closed loop, insulation fault, NIS detector: the same traces as the filterpy KF."""
    import dataclasses

    from twinbench.detectors import base as detectors
    from twinbench.system.faults import InsulationLoss

    sc = dataclasses.replace(
        paper_scenario(plants.paper(), 300.0), faults=(InsulationLoss(start_s=100.0, g_box_factor=2.0),)
    )
    det = detectors.detector("nis")
    a = harness.run_tick(sc, kf.make_kf(sc), np.arange(6), 0, det)
    b = harness.run_tick(sc, kf.make_stacked_kf(sc), np.arange(6), 0, det)
    assert _same_trace(a, b)
