"""Drive a reference filter and its batched reimplementation on the same random inputs (shared by
the baselines' step-by-step tests)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

TOL = 1e-9


def step_alike(
    ref: Any, fast: Any, states: tuple[Any, Any], n: int, ticks: int, every: int, check: Callable[[Any, Any], None]
) -> None:
    """Step ``ref`` and ``fast`` (states ``states``) ``ticks`` times on the same random heater
    commands and readings of ``n`` runs (seed 11): no interval at the first tick, 4.5 s at every
    ``every``-th, else 3 s. At every tick each output of the two estimates agrees within
    :data:`TOL`, then ``check(ref_state, fast_state)`` compares the states."""
    rng = np.random.default_rng(11)
    sr, sf = states
    for k in range(ticks):
        interval = 0.0 if k == 0 else (3.0 if k % every else 4.5)
        heater = (rng.random(n) < 0.5).astype(float)
        y = 30.0 + rng.normal(0.0, 2.0, n)
        sr, er = ref.step(sr, y, heater, interval)
        sf, ef = fast.step(sf, y, heater, interval)
        for name, a, b in zip(er._fields, er, ef):
            np.testing.assert_allclose(np.asarray(b, float), np.asarray(a, float), rtol=0, atol=TOL, err_msg=name)
        check(sr, sf)
