"""twinbench.engines.montecarlo: batched discretisation, seeding, the 1/√n rate, agreement with linear."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.linalg import expm

from twinbench.core.errors import TwinbenchError
from twinbench.engines import montecarlo as mc
from twinbench.estimators import linear_twin as lt
from twinbench.system import plants


def test_expm_batch_matches_scipy():
    m = np.random.Generator(np.random.PCG64(5)).standard_normal((20, 4, 4)) * np.array([0.01, 1.0, 5.0, 20.0])[
        :, None, None
    ].repeat(5, 0)
    np.testing.assert_allclose(mc.expm_batch(m), expm(m), rtol=1e-11, atol=1e-13 * np.abs(expm(m)).max())


def test_discretise_batch_matches_plants(paper_preset):
    rows = np.stack([paper_preset.twin.as_array(), paper_preset.truth.as_array()])
    ad, bd = mc.discretise_batch(rows, 3.0)
    ae, be = mc.discretise_batch(rows, 3.0, "euler", 0.001)
    for r, p in enumerate((paper_preset.twin, paper_preset.truth)):
        a, b = plants.zoh_matrices(p, 3.0)
        np.testing.assert_allclose(ad[r], a, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(bd[r], b, rtol=1e-12, atol=1e-15)
        f, g = plants.euler_matrices(p, 0.001)
        np.testing.assert_allclose(ae[r], np.linalg.matrix_power(f, 3000), rtol=1e-12)
    with pytest.raises(TwinbenchError):
        mc.discretise_batch(rows, 3.0, "euler", None)


def test_seeding_is_explicit_and_reproducible(paper_preset):
    a = mc.sample_twin(paper_preset, 50, mc.mc_seed(3))
    np.random.seed(12345)  # the global generator plays no part
    b = mc.sample_twin(paper_preset, 50, mc.mc_seed(3))
    c = mc.sample_twin(paper_preset, 50, mc.mc_seed(4))
    np.testing.assert_array_equal(a.params, b.params)
    np.testing.assert_array_equal(a.x0, b.x0)
    assert not np.array_equal(a.params, c.params)
    with pytest.raises(TwinbenchError):
        mc.sample_twin(paper_preset, 1, mc.mc_seed(0))


def test_mc_converges_at_one_over_sqrt_n_on_a_closed_form_case(paper_preset):
    # Only the initial state uncertain: the model is linear in x0, so mean and σ of T are exactly
    # the linear propagation's. The RMS error of the MC mean and σ over replicates must fall
    # as n^-1/2.
    p = dataclasses.replace(
        paper_preset,
        twin_sigma=plants.ParamUncertainty(0, 0, 0, 0, 0, 0),
        twin_initial=plants.InitialState(20.0, 30.0, 1.0, 2.0),
    )
    heater = np.r_[np.ones(5), np.zeros(5)]
    dts = np.full(10, 3.0)
    ol = lt.open_loop(lt.linear_twin(p), heater, dts)
    mean_exact, sigma_exact = ol.t_mean[0, -1], ol.t_sigma[0, -1]
    ns = np.array([100, 300, 1000, 3000, 10000])
    reps = 30
    err_mean, err_sigma = [], []
    for n in ns:
        em, es = [], []
        for r in range(reps):
            res = mc.run_mc(p, heater, dts, int(n), np.random.SeedSequence(1000 + r, spawn_key=(int(n),)))
            em.append(res.mean[-1, 0] - mean_exact)
            es.append(res.sigma[-1, 0] - sigma_exact)
        err_mean.append(np.sqrt(np.mean(np.square(em))))
        err_sigma.append(np.sqrt(np.mean(np.square(es))))
    for err in (err_mean, err_sigma):
        slope = np.polyfit(np.log(ns), np.log(err), 1)[0]
        assert -0.6 <= slope <= -0.4, slope
    # and the level is the standard error: σ/√n for the mean, σ/√(2n) for σ (within noise)
    assert err_mean[-1] == pytest.approx(sigma_exact / np.sqrt(ns[-1]), rel=0.35)
    assert err_sigma[-1] == pytest.approx(sigma_exact / np.sqrt(2 * ns[-1]), rel=0.35)


def test_mc_agrees_with_linear_on_the_paper_twin(paper_preset):
    # A shortened open loop (600 s, heater on 150 s): linear σ within 5 % of a 4000-sample MC.
    heater = np.r_[np.ones(50), np.zeros(150)]
    dts = np.full(heater.size, 3.0)
    res = mc.run_mc(paper_preset, heater, dts, 4000, mc.mc_seed(0))
    ol = lt.open_loop(lt.linear_twin(paper_preset), heater, dts)
    rel = np.abs(ol.t_sigma[0] - res.sigma[:, 0]) / res.sigma[:, 0]
    assert rel.max() < 0.05
    cov = res.coverage(ol.t_mean[0], ol.t_sigma[0], 2.0)
    assert 0.93 <= cov.mean() <= 0.97
    assert res.sigma_se.shape == res.sigma.shape
    # Euler at 1 ms on the same samples: σ indistinguishable from exact at this scale
    res_e = mc.run_mc(paper_preset, heater, dts, 4000, mc.mc_seed(0), "euler", 0.001)
    np.testing.assert_allclose(res_e.sigma[:, 0], res.sigma[:, 0], rtol=1e-3)


def test_simulate_checks_schedule_shapes(paper_preset):
    with pytest.raises(TwinbenchError):
        mc.simulate(paper_preset.twin.as_array()[None], np.zeros((1, 2)), np.ones(3), np.ones(4), 21.0)
