"""UKF (filterpy, G_box augmented): the closed-form ZOH, and agreement with KF when G_box is fixed."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from twinbench.baselines import kf, ukf
from twinbench.baselines import model as mdl
from twinbench.system import plants
from twinbench.system.plants import IncubatorParams
from twinbench.system.scenario import paper_scenario


@given(
    ca=st.floats(1.0, 500.0),
    gb=st.floats(0.05, 5.0),
    ch=st.floats(1.0, 500.0),
    gh=st.floats(0.05, 5.0),
    heater=st.sampled_from([0.0, 1.0]),
    t=st.floats(0.0, 80.0),
    th=st.floats(0.0, 150.0),
    dt=st.floats(0.1, 10.0),
)
def test_closed_form_zoh_matches_c2d(
    ca: float, gb: float, ch: float, gh: float, heater: float, t: float, th: float, dt: float
) -> None:
    p = IncubatorParams(ca, gb, ch, gh, 12.0, 10.0)
    f, b = plants.zoh_matrices(p, dt)
    want = f @ [t, th] + b @ [heater, 21.0]
    got = ukf.zoh_propagate(t, th, heater, 21.0, ca, gb, ch, gh, p.heater_power_w, dt)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_ukf_with_fixed_parameter_matches_kf() -> None:
    """G_box known (σ0 = 1e-9 W/K, no random walk) in the UKF and σ_G_box = 0 in the KF."""
    pre = plants.paper()
    pre = dataclasses.replace(pre, twin_sigma=dataclasses.replace(pre.twin_sigma, g_box_w_per_k=0.0))
    sc = paper_scenario(pre)
    cfg = ukf.UKFConfig(g_box_rw_w_per_k=0.0, g_box_sigma0_w_per_k=1e-9)
    u_est, k_est = ukf.make_ukf(sc, cfg), kf.make_kf(sc, cfg.kf)
    rng = np.random.default_rng(5)
    n = 3
    su, sk = u_est.init(n), k_est.init(n)
    heater, temp = np.zeros(n), np.full(n, 20.0)
    for k in range(150):
        reading = temp + rng.normal(0.0, 0.2, n)
        interval = 0.0 if k == 0 else 3.0
        su, eu = u_est.step(su, reading, heater, interval)
        sk, ek = k_est.step(sk, reading, heater, interval)
        for field in ("x", "sigma", "prior_x", "prior_sigma", "innovation_var"):
            np.testing.assert_allclose(getattr(eu, field), getattr(ek, field), rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(np.stack([f.x[:2] for f in su]), np.stack([f.x[:, 0] for f in sk]), atol=1e-7)
        np.testing.assert_allclose(np.stack([f.P[:2, :2] for f in su]), np.stack([f.P for f in sk]), atol=1e-7)
        heater = np.where(temp > 45.0, 0.0, 1.0)
        temp = temp + np.where(heater > 0, 1.0, -0.5) + rng.normal(0.0, 0.1, n)


def test_ukf_state_layout_and_c_air_option() -> None:
    sc = paper_scenario(plants.paper())
    for aug, dim in ((False, 3), (True, 4)):
        est = ukf.make_ukf(sc, ukf.UKFConfig(augment_c_air=aug))
        s = est.init(2)
        assert s[0].x.shape == (dim,)
        s, e = est.step(s, np.array([20.0, 20.1]), np.zeros(2), 0.0)
        s, e = est.step(s, np.array([21.0, 21.1]), np.ones(2), 3.0)
        assert np.all(np.isfinite(e.x)) and np.all(e.sigma > 0)
        assert s[0].x[2] > 0
    keep = ukf.state_block_mask(ukf.UKFConfig(augment_c_air=True))
    np.testing.assert_array_equal(keep, [False, False, True, True, True, True])
    m = mdl.build(sc, mdl.KFConfig(), None, keep)
    assert m.theta_var[0] == 0 and m.theta_var[1] == 0 and m.theta_var[3] > 0
