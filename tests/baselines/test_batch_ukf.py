"""BUKF (the UKF batched over runs, compiled) against the filterpy UKF it reimplements."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench.baselines import batch_ukf, ukf
from twinbench.engines import harness
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario

sys.path.insert(0, str(Path(__file__).parent))
from lockstep_pair import TOL, step_alike


def _pair(config: ukf.UKFConfig, duration_s: float = 2500.0):  # type: ignore[no-untyped-def]
    sc = paper_scenario(plants.paper(), duration_s)
    return ukf.make_ukf(sc, config), batch_ukf.make_batch_ukf(sc, config)


@pytest.mark.parametrize("config", [ukf.UKFConfig(), ukf.UKFConfig(augment_c_air=True)], ids=["G_box", "G_box+C_air"])
def test_step_by_step_equal_to_filterpy(config: ukf.UKFConfig) -> None:
    """Same readings and heater commands (random, so every branch of the heater is used), 300 ticks:
    every output, the state and the covariance within 1e-9 of filterpy's at every tick."""
    ref, fast = _pair(config)
    n = 4

    def same_state(sr: list, sf: batch_ukf.UKFState) -> None:
        np.testing.assert_allclose(sf.x, np.stack([f.x for f in sr]), rtol=0, atol=TOL)
        np.testing.assert_allclose(sf.p, np.stack([f.P for f in sr]), rtol=0, atol=TOL)

    step_alike(ref, fast, (ref.init(n), fast.init(n)), n, 300, 50, same_state)  # an irregular interval now and then


def test_numbers_do_not_depend_on_the_batch() -> None:
    _, fast = _pair(ukf.UKFConfig())
    rng = np.random.default_rng(3)
    ys = 30.0 + rng.normal(0.0, 1.0, (50, 5))
    hs = (rng.random((50, 5)) < 0.5).astype(float)
    whole, single = fast.init(5), fast.init(1)
    for k in range(50):
        whole, ew = fast.step(whole, ys[k], hs[k], 0.0 if k == 0 else 3.0)
        single, es = fast.step(single, ys[k, 2:3], hs[k, 2:3], 0.0 if k == 0 else 3.0)
        assert ew.x[2] == es.x[0] and ew.sigma[2] == es.sigma[0]
    assert (whole.p[2] == single.p[0]).all()


def test_closed_loop_equal_to_filterpy() -> None:
    """In the closed loop (controller fed by the filter) the two give the same heater commands and
    perceived temperatures within 1e-9 at every tick."""
    ref, fast = _pair(ukf.UKFConfig(), 300.0)
    sc = ref.scenario
    runs = np.arange(3)
    a = harness.run_tick(sc, ref, runs, 0)
    b = harness.run_tick(sc, fast, runs, 0)
    assert (a.command == b.command).all()
    np.testing.assert_allclose(b.perceived_t, a.perceived_t, rtol=0, atol=TOL)
    np.testing.assert_allclose(b.perceived_sigma, a.perceived_sigma, rtol=0, atol=TOL)
    np.testing.assert_allclose(b.innovation_var, a.innovation_var, rtol=0, atol=TOL)
