"""BKF (numpy, all runs at once) equals the filterpy KF step by step."""

from __future__ import annotations

import numpy as np
import pytest

from twinbench.baselines import batch_kf, kf
from twinbench.baselines import model as mdl
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario


@pytest.mark.parametrize("param_noise", [True, False])
def test_batch_equals_filterpy_step_by_step(param_noise: bool) -> None:
    sc = paper_scenario(plants.paper())
    cfg = mdl.KFConfig(param_noise=param_noise)
    a, b = kf.make_kf(sc, cfg), batch_kf.make_batch_kf(sc, cfg)
    rng = np.random.default_rng(3)
    n, n_ticks = 7, 120
    sa, sb = a.init(n), b.init(n)
    heater = np.zeros(n)
    temp = np.full(n, 20.0)
    for k in range(n_ticks):
        reading = temp + rng.normal(0.0, 0.5, n)
        interval = 0.0 if k == 0 else sc.plant.control_period_s
        sa, ea = a.step(sa, reading, heater, interval)
        sb, eb = b.step(sb, reading, heater, interval)
        xa = np.stack([f.x[:, 0] for f in sa])
        pa = np.stack([f.P for f in sa])
        np.testing.assert_allclose(sb.x, xa, rtol=0, atol=1e-10)
        np.testing.assert_allclose(sb.p, pa, rtol=0, atol=1e-10)
        for field in ("x", "sigma", "prior_x", "prior_sigma", "innovation_var"):
            np.testing.assert_allclose(getattr(eb, field), getattr(ea, field), rtol=0, atol=1e-10)
        np.testing.assert_array_equal(eb.synced, ea.synced)
        heater = (rng.random(n) < 0.5).astype(float)
        temp = temp + rng.normal(0.3, 1.0, n)


def test_batch_shapes_run_axis_first() -> None:
    sc = paper_scenario(plants.paper())
    b = batch_kf.make_batch_kf(sc)
    s = b.init(4)
    assert s.x.shape == (4, 2) and s.p.shape == (4, 2, 2)
    s, e = b.step(s, np.full(4, 20.0), np.ones(4), 3.0)
    assert s.x.shape == (4, 2) and s.p.shape == (4, 2, 2)
    assert all(getattr(e, f).shape == (4,) for f in e._fields)


def test_other_interval_uses_its_own_discretisation() -> None:
    sc = paper_scenario(plants.paper())
    b = batch_kf.make_batch_kf(sc)
    m6 = b.model_for(6.0)
    np.testing.assert_allclose(m6.f, b.model.f @ b.model.f, rtol=1e-12)
