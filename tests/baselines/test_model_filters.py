"""The batched EKF and UKF on the tank plants equal filterpy's filters step by step (1e-9)."""

from __future__ import annotations

import numpy as np
import pytest

from twinbench.baselines.model_filters import BatchEKF, BatchUKF, FilterpyEKF, FilterpyUKF
from twinbench.estimators.base import PlantInputs
from twinbench.system import tanks


@pytest.mark.parametrize("make", [tanks.three_tank, tanks.water_tank])
@pytest.mark.parametrize("pair", [(BatchEKF, FilterpyEKF), (BatchUKF, FilterpyUKF)])
def test_batched_filter_equals_filterpy(make, pair) -> None:  # type: ignore[no-untyped-def]
    m = make()
    fast, ref = pair[0](m), pair[1](m)
    n = 3
    rng = np.random.default_rng(7)
    sf, sr = fast.init(n), ref.init(n)
    x = np.tile(np.asarray(m.truth_x0), (n, 1))
    worst = 0.0
    for k in range(60):
        c = (rng.random(n) < 0.5).astype(float)
        x = x + 0.002 * rng.standard_normal(x.shape) * (k > 0)
        y = x[:, m.measured] + m.sigma_reading * rng.standard_normal(n)
        dt = 0.0 if k == 0 else m.control_period_s * (2.0 if k % 17 == 0 else 1.0)
        sf, ef = fast.step(sf, y, PlantInputs(command=c), dt)
        sr, er = ref.step(sr, y, PlantInputs(command=c), dt)
        for f in ("x", "sigma", "prior_x", "prior_sigma", "innovation_var"):
            worst = max(worst, float(np.abs(getattr(ef, f) - getattr(er, f)).max()))
        full = np.array([f.x.ravel() for f in sr])
        worst = max(worst, float(np.abs(sf.x - full).max()))
        worst = max(worst, float(np.abs(sf.p - np.array([f.P for f in sr])).max()))
    assert worst < 1e-9


def test_triggered_ekf_always_firing_is_the_ekf_and_never_firing_is_open_loop() -> None:
    from twinbench.baselines.model_filters import TriggeredEKF

    m = tanks.three_tank()
    ekf, always, never = BatchEKF(m), TriggeredEKF(m, "VKF", 0.0), TriggeredEKF(m, "IKF", np.inf)
    se, sa, sn = ekf.init(2), always.init(2), never.init(2)
    rng = np.random.default_rng(3)
    for k in range(30):
        y = 0.45 + 0.01 * rng.standard_normal(2)
        c = PlantInputs(command=np.array([1.0, 0.0]))
        dt = 0.0 if k == 0 else m.control_period_s
        se, ee = ekf.step(se, y, c, dt)
        sa, ea = always.step(sa, y, c, dt)
        sn, en = never.step(sn, y, c, dt)
        assert np.array_equal(ee.x, ea.x) and ea.synced.all()
        assert not en.synced.any() and np.array_equal(en.x, en.prior_x)
