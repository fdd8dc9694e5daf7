"""EnKF (batched, compiled) against filterpy's EnsembleKalmanFilter fed the same draws."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench.baselines import ensemble, ukf
from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario

sys.path.insert(0, str(Path(__file__).parent))
from lockstep_pair import TOL, step_alike


def _streams(n: int, seed: int = 5) -> list[np.random.Generator]:
    return harness.estimator_streams(seed, np.arange(n))


@pytest.mark.parametrize("config", [ukf.UKFConfig(), ukf.UKFConfig(augment_c_air=True)], ids=["G_box", "G_box+C_air"])
def test_step_by_step_equal_to_filterpy(config: ukf.UKFConfig) -> None:
    """Same readings, heater commands and generators, 120 ticks (an irregular interval now and then):
    every output, the ensemble, x and P within 1e-9 of filterpy's at every tick."""
    sc = paper_scenario(plants.paper(), 2500.0)
    fast = ensemble.make_enkf_n(sc, 20, config)
    ref = ensemble.FilterpyEnKF(fast)
    n = 3
    sr, sf = ref.init_random(_streams(n)), fast.init_random(_streams(n))
    np.testing.assert_allclose(sf.ens, np.stack([f.kf.sigmas for f in sr]), rtol=0, atol=TOL)

    def same_state(sr: list, sf: ensemble.EnKFState) -> None:
        np.testing.assert_allclose(sf.ens, np.stack([f.kf.sigmas for f in sr]), rtol=0, atol=TOL)
        np.testing.assert_allclose(sf.x, np.stack([f.kf.x for f in sr]), rtol=0, atol=TOL)
        np.testing.assert_allclose(sf.p, np.stack([f.kf.P for f in sr]), rtol=0, atol=TOL)

    step_alike(ref, fast, (sr, sf), n, 120, 40, same_state)


def test_closed_loop_equal_to_filterpy_and_batch_invariant() -> None:
    """Closed loop: same commands and estimates as filterpy's (1e-9); run 2 alone equals run 2 of a batch."""
    sc = paper_scenario(plants.paper(), 150.0)
    fast = ensemble.make_enkf_n(sc, 10)
    a = harness.run_tick(sc, ensemble.FilterpyEnKF(fast), np.arange(3), 7)
    b = harness.run_tick(sc, fast, np.arange(3), 7)
    assert (a.command == b.command).all()
    np.testing.assert_allclose(b.perceived_t, a.perceived_t, rtol=0, atol=TOL)
    np.testing.assert_allclose(b.perceived_sigma, a.perceived_sigma, rtol=0, atol=TOL)
    c = harness.run_tick(sc, fast, np.array([2]), 7)
    assert (c.perceived_t[0] == b.perceived_t[2]).all()
    d = harness.run_tick(sc, fast, np.arange(3), 8)
    assert not np.array_equal(d.perceived_t, b.perceived_t)


def test_draw_and_factor() -> None:
    c = np.array([[4.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    f = ensemble.factor(c)
    np.testing.assert_allclose(f.T @ f, c, atol=1e-12)
    x = ensemble.draw(np.random.default_rng(0), np.array([1.0, 2.0, 3.0]), c, 40000)
    np.testing.assert_allclose(np.cov(x.T), c, atol=0.1)
    assert (x[:, 2] == 3.0).all()


def test_normal_streams_do_not_depend_on_blocks() -> None:
    a = ensemble.NormalStreams(_streams(2), 3)
    b = ensemble.NormalStreams(_streams(2), 1000)
    got_a = np.concatenate([a.take(k) for k in (2, 5, 1, 7)], axis=1)
    got_b = np.concatenate([b.take(k) for k in (2, 5, 1, 7)], axis=1)
    assert np.array_equal(got_a, got_b)
    assert np.array_equal(got_a[1], _streams(2)[1].standard_normal(15))


def test_bad_counts_and_init() -> None:
    sc = paper_scenario(plants.paper(), 30.0)
    for bad in (1, 0, 2.5, True):
        with pytest.raises(TwinbenchError, match="members"):
            ensemble.make_enkf_n(sc, bad)  # type: ignore[arg-type]
    with pytest.raises(TwinbenchError, match="init_random"):
        ensemble.make_enkf(sc).init(3)
