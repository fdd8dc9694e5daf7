"""Bootstrap PF: systematic resampling counts, the KF posterior as the particle count grows, streams."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twinbench.baselines import batch_ukf, particle, ukf
from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=40), st.floats(0.0, 0.999999), st.integers(1, 300))
def test_systematic_counts_within_one_of_n_w(raw: list[float], u: float, n: int) -> None:
    """Kitagawa (1996): particle i gets ⌊N wᵢ⌋ or ⌈N wᵢ⌉ copies (up to rounding of the cumulative sum)."""
    w = np.asarray(raw) + 1e-3
    w /= w.sum()
    idx = np.empty(n, dtype=np.int64)
    particle.systematic_indices(w, u, idx)
    counts = np.bincount(idx, minlength=len(w))
    assert counts.sum() == n and (np.diff(idx) >= 0).all()
    assert (np.abs(counts - n * w) < 1 + 1e-9).all()


def test_approaches_the_kalman_posterior() -> None:
    """G_box known (σ0 1e-9 W/K, no jitter): the model is linear-Gaussian, where the UKF is the exact
    KF posterior; with 20 000 particles the PF's mean and σ of T are within Monte Carlo error of it
    over 40 ticks (shared readings, drawn from the KF's predictive distribution, and heater commands; 2 runs)."""
    cfg = ukf.UKFConfig(g_box_rw_w_per_k=0.0, g_box_sigma0_w_per_k=1e-9)
    sc = paper_scenario(plants.paper(), 2500.0)
    kf = batch_ukf.make_batch_ukf(sc, cfg)
    pf = particle.make_pf_n(sc, 20000, cfg, g_box_jitter_w_per_k=None)
    n = 2
    sk, sp = kf.init(n), pf.init_random(harness.estimator_streams(3, np.arange(n)))
    rng = np.random.default_rng(1)
    worst_x, worst_s, worst_p = 0.0, 0.0, 0.0
    for k in range(40):
        heater = (rng.random(n) < 0.5).astype(float)
        dt = 0.0 if k == 0 else 3.0
        _, probe = kf.step(sk, np.zeros(n), heater, dt)  # readings the model finds plausible: from its prior
        y = probe.prior_x + rng.normal(0.0, 1.0, n) * np.sqrt(probe.innovation_var)
        sk, ek = kf.step(sk, y, heater, dt)
        sp, ep = pf.step(sp, y, heater, dt)
        worst_x = max(worst_x, float(np.max(np.abs(ep.x - ek.x) / ek.sigma)))
        worst_s = max(worst_s, float(np.max(np.abs(ep.sigma / ek.sigma - 1))))
        worst_p = max(worst_p, float(np.max(np.abs(ep.prior_x - ek.prior_x) / ek.prior_sigma)))
    assert worst_x < 0.05 and worst_s < 0.03 and worst_p < 0.05, (worst_x, worst_s, worst_p)


def test_batch_invariance_and_seed() -> None:
    sc = paper_scenario(plants.paper(), 150.0)
    pf = particle.make_pf_n(sc, 30)
    b = harness.run_tick(sc, pf, np.arange(3), 7)
    c = harness.run_tick(sc, pf, np.array([2]), 7)
    assert (c.perceived_t[0] == b.perceived_t[2]).all() and (c.perceived_sigma[0] == b.perceived_sigma[2]).all()
    d = harness.run_tick(sc, pf, np.arange(3), 8)
    assert not np.array_equal(d.perceived_t, b.perceived_t)
    assert np.isfinite(b.perceived_sigma).all() and (b.perceived_sigma > 0).all()


def test_bad_counts() -> None:
    sc = paper_scenario(plants.paper(), 30.0)
    for bad in (1, -3, 7.0, None):
        with pytest.raises(TwinbenchError, match="particles"):
            particle.make_pf_n(sc, bad)  # type: ignore[arg-type]
    with pytest.raises(TwinbenchError, match="g_box_jitter_w_per_k"):
        particle.make_pf_n(sc, 10, g_box_jitter_w_per_k=-1.0)
    with pytest.raises(TwinbenchError, match="init_random"):
        particle.make_pf(sc).init(2)


def test_jitter_choice() -> None:
    sc = paper_scenario(plants.paper(), 30.0)
    assert particle.make_pf(sc).q_rw[0] == pytest.approx(1e-6)
    assert particle.make_pf_n(sc, 10, g_box_jitter_w_per_k=None).q_rw[0] == pytest.approx(
        ukf.UKFConfig().g_box_rw_w_per_k ** 2
    )
    aug = particle.make_pf_n(sc, 10, ukf.UKFConfig(augment_c_air=True))
    assert aug.q_rw.shape == (2,) and aug.q_rw[1] == pytest.approx(ukf.UKFConfig().c_air_rw_j_per_k ** 2)
