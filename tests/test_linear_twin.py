"""twinbench.estimators.linear_twin: exact Jacobians, closed forms, propagation consistency, UADT-L and MDTS-L."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness, lockstep, montecarlo
from twinbench.estimators import linear_twin as lt
from twinbench.estimators.approaches import APPROACHES, approach
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario


def scalar_decay(a: float) -> lt.ContinuousModel:
    """dx/dt = -a x, θ = [a], no input (nu = 1, B = 0)."""
    return lt.ContinuousModel(a=np.array([[-a]]), b=np.zeros((1, 1)), da=np.array([[[-1.0]]]), db=np.zeros((1, 1, 1)))


def propagate_scalar(
    disc: lt.Discretisation, x0: float, a: float, s0: float, sa: float, k: int
) -> tuple[np.ndarray, np.ndarray]:
    mean = np.array([[x0, a]])
    cov = np.diag([s0**2, sa**2])[None]
    u = np.zeros((1, 1))
    for _ in range(k):
        mean, cov = lt.predict(mean, cov, u, disc)
    return mean[0], cov[0]


def test_scalar_ode_uncertain_rate_and_x0_matches_closed_form():
    # x(t) = x0 e^{-a t}: ∂x/∂x0 = e^{-at}, ∂x/∂a = -t x0 e^{-at}, so to first order
    # Var x = e^{-2at} (σ0² + t² x0² σa²), Cov(x, a) = -t x0 e^{-at} σa².
    a, x0, s0, sa, dt, k = 0.05, 30.0, 0.4, 0.004, 3.0, 40
    mean, cov = propagate_scalar(lt.discretise(scalar_decay(a), dt), x0, a, s0, sa, k)
    t = k * dt
    e = np.exp(-a * t)
    assert mean[0] == pytest.approx(x0 * e, rel=1e-12)
    assert cov[0, 0] == pytest.approx(e**2 * (s0**2 + t**2 * x0**2 * sa**2), rel=1e-10)
    assert cov[0, 1] == pytest.approx(-t * x0 * e * sa**2, rel=1e-10)
    assert cov[1, 1] == pytest.approx(sa**2, rel=1e-14)


def test_scalar_ode_euler_variant_matches_its_closed_form():
    # N Euler steps: x = (1 - a h)^N x0, ∂x/∂a = -N h (1 - a h)^(N-1) x0.
    a, x0, s0, sa, h, dt, k = 0.05, 30.0, 0.4, 0.004, 0.1, 3.0, 10
    mean, cov = propagate_scalar(lt.discretise(scalar_decay(a), dt, "euler", h), x0, a, s0, sa, k)
    n = k * round(dt / h)
    g = 1 - a * h
    assert mean[0] == pytest.approx(g**n * x0, rel=1e-12)
    dxa = -n * h * g ** (n - 1) * x0
    assert cov[0, 0] == pytest.approx(g ** (2 * n) * s0**2 + dxa**2 * sa**2, rel=1e-10)


def test_zoh_matches_c2d_and_derivatives_match_finite_differences(paper_preset):
    tw = lt.linear_twin(paper_preset)
    ad, bd = plants.zoh_matrices(paper_preset.twin, 3.0)
    np.testing.assert_allclose(tw.disc.ad, ad, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(tw.disc.bd, bd, rtol=1e-13, atol=1e-15)
    for i, name in enumerate(plants.PARAM_NAMES):
        v = getattr(paper_preset.twin, name)
        h = 1e-5 * v
        up = plants.zoh_matrices(dataclasses.replace(paper_preset.twin, **{name: v + h}), 3.0)
        dn = plants.zoh_matrices(dataclasses.replace(paper_preset.twin, **{name: v - h}), 3.0)
        scale = max(np.abs(tw.disc.dbd[i]).max(), np.abs(tw.disc.dad[i]).max())
        np.testing.assert_allclose(tw.disc.dad[i], (up[0] - dn[0]) / (2 * h), atol=1e-7 * scale)
        np.testing.assert_allclose(tw.disc.dbd[i], (up[1] - dn[1]) / (2 * h), atol=1e-7 * scale)


def test_euler_variant_is_the_kernels_euler_stepping(paper_preset):
    # (L2) with h = 1 ms equals 3000 steps of the compiled truth stepper (same equations).
    p = dataclasses.replace(paper_preset, truth=paper_preset.twin)
    tw = lt.linear_twin(p, lt.LinearTwinConfig(solver="euler"))
    x = np.array([[25.0, 40.0], [30.0, 30.0]])
    heat = np.array([1.0, 0.0])
    want = x @ tw.disc.ad.T + tw.inputs(heat) @ tw.disc.bd.T
    got = x.copy()
    lockstep.advance_truth(
        got,
        heat,
        np.tile(p.truth.as_array(), (2, 1)),
        np.zeros(0, dtype=np.int64),
        np.zeros((2, 0, 6)),
        0,
        3000,
        p.t_room_c,
        p.solver_step_s,
    )
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_propagated_covariance_is_the_linearised_trajectory_map(paper_preset):
    # Consistency over many periods: P_K = J P_0 Jᵀ with J the finite-difference Jacobian of the
    # whole nonlinear map z0 -> x_K (simulated by montecarlo.simulate, the independent code path).
    tw = lt.linear_twin(paper_preset)
    heater = np.r_[np.ones(30), np.zeros(20)]
    dts = np.full(heater.size, 3.0)
    ol = lt.open_loop(tw, heater, dts)
    z0 = np.concatenate([tw.x0, tw.params.as_array()])

    def final(z: np.ndarray) -> np.ndarray:
        return montecarlo.simulate(z[None, 2:], z[None, :2], heater, dts, tw.t_room_c)[0, -1]

    jac = np.empty((2, lt.N_Z))
    for j in range(lt.N_Z):
        h = 1e-6 * max(abs(z0[j]), 1.0)
        e = np.zeros(lt.N_Z)
        e[j] = h
        jac[:, j] = (final(z0 + e) - final(z0 - e)) / (2 * h)
    p0 = ol.cov[0, 0]
    np.testing.assert_allclose(ol.cov[0, -1, :2, :2], jac @ p0 @ jac.T, rtol=1e-6)
    np.testing.assert_allclose(ol.mean[0, -1, :2], final(z0), rtol=1e-12)
    np.testing.assert_allclose(ol.mean[0, -1, 2:], z0[2:], rtol=0)  # parameters constant


def test_open_loop_covariance_stays_symmetric_psd_and_batches(paper_preset):
    tw = lt.linear_twin(paper_preset, lt.LinearTwinConfig(q_model_t_c2=1e-4))
    heater = np.stack([np.ones(50), (np.arange(50) % 7 < 3).astype(float)])
    ol = lt.open_loop(tw, heater)
    assert ol.mean.shape == (2, 51, 8) and ol.cov.shape == (2, 51, 8, 8)
    assert np.array_equal(ol.cov, np.swapaxes(ol.cov, -1, -2))
    assert np.linalg.eigvalsh(ol.cov[:, -1]).min() > -1e-12
    single = lt.open_loop(tw, heater[1])
    np.testing.assert_allclose(single.cov[0], ol.cov[1], rtol=1e-13, atol=1e-18)
    no_q = lt.open_loop(lt.linear_twin(paper_preset), heater[1])
    assert np.all(single.t_sigma[0, 1:] > no_q.t_sigma[0, 1:])


def test_config_validation(paper_preset):
    with pytest.raises(TwinbenchError):
        lt.LinearTwinConfig(solver="rk4")  # type: ignore[arg-type]
    with pytest.raises(TwinbenchError):
        lt.LinearTwinConfig(q_model_t_c2=-1.0)
    with pytest.raises(TwinbenchError):
        lt.linear_twin(paper_preset, lt.LinearTwinConfig(solver="euler", solver_step_s=0.7))  # 3 s / 0.7 s


# ---------------------------------------------------------------------------------------------
# estimators


def test_mdts_l_reset_is_the_joseph_form_of_a_t_only_gain(paper_preset):
    tw = lt.linear_twin(paper_preset)
    est = lt.MDTSLinear(tw, sigma_reading_c=0.204, reliability_limit_c=0.3)
    mean, cov = tw.initial(2)
    for _ in range(60):  # 180 s open loop, heater on: σ_T well above 0.3
        mean, cov = tw.predict(mean, cov, np.ones(2), 3.0)
    cov[1] = cov[0] * 0.01  # run 1 below the limit: no reset
    reading = mean[:, 0] + np.array([0.5, -0.2])
    new, e = est.step(lt.TwinState(mean.copy(), cov.copy()), reading, np.ones(2), 0.0)
    assert e.synced.tolist() == [True, False]
    vd, vp = cov[0, 0, 0], 0.204**2
    w = vd / (vd + vp)
    k = np.zeros(8)
    k[0] = w
    ikh = np.eye(8) - np.outer(k, np.eye(8)[0])
    want = ikh @ cov[0] @ ikh.T + vp * np.outer(k, k)
    np.testing.assert_allclose(new.cov[0], want, rtol=1e-12, atol=1e-18)
    assert new.cov[0, 0, 0] == pytest.approx(vd * vp / (vd + vp))
    assert e.sigma[0] == pytest.approx(np.sqrt(vd * vp / (vd + vp)))
    assert new.mean[0, 0] == pytest.approx((1 - w) * mean[0, 0] + w * reading[0])
    np.testing.assert_array_equal(new.mean[0, 1:], mean[0, 1:])  # Th and θ untouched (not a KF)
    assert np.linalg.eigvalsh(new.cov[0]).min() > -1e-12
    np.testing.assert_array_equal(new.cov[1], cov[1])
    np.testing.assert_array_equal(new.mean[1], mean[1])
    assert e.prior_x.tolist() == mean[:, 0].tolist()
    np.testing.assert_allclose(e.innovation_var, cov[:, 0, 0] + vp)


def test_approaches_registered():
    for name, cls in (("UADT-L", lt.UADTLinear), ("MDTS-L", lt.MDTSLinear)):
        a = approach(name.lower())
        assert a is APPROACHES[name] and a.code is None and a.uses_twin and a.uncertainty_aware
    sc = paper_scenario(plants.paper(), 30.0)
    assert isinstance(APPROACHES["UADT-L"].make_estimator(sc), lt.UADTLinear)
    m = APPROACHES["MDTS-L"].make_estimator(sc)
    assert isinstance(m, lt.MDTSLinear) and m.reliability_limit_c == sc.reliability_limit_c


def test_mdts_l_closed_loop_counts_resets_and_fused_sigma_below_both(short_paper_scenario):
    sc = short_paper_scenario(120.0, reliability_limit_c=0.1)
    tr = harness.run(sc, APPROACHES["MDTS-L"], 3, 7)
    u, u_reading, mu = tr.sigma_model, tr.sigma_reading, tr.perceived_sigma
    assert np.all(mu < np.minimum(u, u_reading))  # μ < min(U, U′) at every tick
    expected = (u > sc.reliability_limit_c).astype(np.int64)  # a sync exactly where U exceeds the limit
    np.testing.assert_array_equal(tr.syncs, expected)
    assert tr.syncs.sum(axis=1).min() >= 1
    np.testing.assert_allclose(tr.innovation_var, u**2 + u_reading**2)
    assert np.all(np.isfinite(tr.model_t))


def test_uadt_l_closed_loop_never_syncs_and_reports_its_twin(short_paper_scenario):
    sc = short_paper_scenario(60.0)
    tr = harness.run(sc, APPROACHES["UADT-L"], 2, 3)
    assert tr.syncs.sum() == 0
    np.testing.assert_array_equal(tr.perceived_t, tr.model_t)
    np.testing.assert_array_equal(tr.perceived_sigma, tr.sigma_model)
    ol = lt.open_loop(lt.linear_twin(sc.plant), tr.command[0, :-1].astype(float))
    np.testing.assert_allclose(tr.sigma_model[0], ol.t_sigma[0], rtol=1e-12)
