"""twinbench.system.controllers: classical and uncertainty-aware bang-bang."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
from hypothesis import assume, given
from hypothesis import strategies as st

from twinbench.core.errors import TwinbenchError
from twinbench.system import controllers
from twinbench.system.controllers import BangBang

CFG = BangBang(lower_c=35.0, upper_c=55.0, confidence=0.95)


def step(heating, x, sigma=0.0, aware=False, cfg=CFG):
    h = np.atleast_1d(np.asarray(heating, dtype=bool))
    out = controllers.step(h, np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(sigma, float)), cfg, aware)
    return out.tolist()


def test_classical_thresholds():
    assert step(False, [34.9, 35.0, 35.1, 60.0]) == [True, True, False, False]
    assert step(True, [54.9, 55.0, 55.1, 10.0]) == [True, False, False, True]


def test_hysteresis_between_thresholds_keeps_state():
    for aware in (False, True):
        assert step([False, True], [45.0, 45.0], 0.2, aware) == [False, True]
        assert step([False, True], [35.5, 54.5], 0.0, aware) == [False, True]


def test_aware_with_zero_sigma_is_classical():
    xs = np.array([34.0, 35.0, 36.0, 54.0, 55.0, 56.0])
    for heating in (False, True):
        assert step([heating] * 6, xs, 0.0, True) == step([heating] * 6, xs, 0.0, False)


@given(st.floats(30.0, 60.0), st.floats(1e-3, 5.0), st.floats(0.5, 0.999))
def test_aware_turns_on_exactly_when_confident(x, sigma, conf):
    cfg = BangBang(35.0, 55.0, conf)
    p_on = scipy.stats.norm.cdf(35.0, loc=x, scale=sigma)
    p_off = scipy.stats.norm.sf(55.0, loc=x, scale=sigma)
    assume(abs(p_on - conf) > 1e-9 and abs(p_off - conf) > 1e-9)
    assert step(False, x, sigma, True, cfg) == [bool(p_on >= conf)]
    assert step(True, x, sigma, True, cfg) == [not bool(p_off >= conf)]


def test_aware_waits_for_confidence():
    # z_0.95 = 1.645: at sigma 0.2 the reading has to be below 35 - 0.329 to switch on
    assert step(False, [35.0, 34.7, 34.6], 0.2, True) == [False, False, True]
    assert step(True, [55.0, 55.3, 55.4], 0.2, True) == [True, True, False]


def test_probabilities():
    assert controllers.prob_le(np.array(35.0), np.array(0.0), 35.0) == 1.0
    assert controllers.prob_ge(np.array(35.0), np.array(0.0), 35.0) == 1.0
    assert controllers.prob_le(np.array(35.0), np.array(1.0), 35.0) == pytest.approx(0.5)
    assert controllers.prob_ge(np.array(36.0), np.array(1.0), 35.0) == pytest.approx(scipy.stats.norm.cdf(1.0))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lower_c": 55.0, "upper_c": 35.0},
        {"lower_c": 40.0, "upper_c": 40.0},
        {"confidence": 0.0},
        {"confidence": 1.5},
        {"lower_c": float("nan")},
        {"upper_c": float("inf")},
    ],
)
def test_bad_config_raises(kwargs):
    with pytest.raises(TwinbenchError):
        BangBang(**kwargs)


def test_confidence_one_allowed():
    assert BangBang(confidence=1.0).confidence == 1.0
