"""twinbench.system.sensors: the averaged DS18S20-like pair with uniform error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twinbench.core.errors import TwinbenchError
from twinbench.system.sensors import AveragedSensor


def test_sigma_of_the_paper_pair():
    s = AveragedSensor()
    assert s.sigma_c == pytest.approx(0.5 / math.sqrt(3.0) / math.sqrt(2.0), rel=1e-15)
    assert s.sigma_c == pytest.approx(0.2041, abs=1e-4)


def test_sigma_with_quantisation_and_n():
    s = AveragedSensor(half_width_c=0.5, n_sensors=4, quantisation_c=0.0625)
    assert s.sigma_c == pytest.approx(math.sqrt((0.25 / 3.0 + 0.0625**2 / 12.0) / 4.0), rel=1e-15)


def test_monte_carlo_std_matches_sigma():
    s = AveragedSensor()
    rng = np.random.default_rng(12345)
    n = 200_000
    readings = s.read(np.zeros(n), rng.random((n, s.n_sensors)))
    assert readings.shape == (n,)
    assert abs(float(np.std(readings)) / s.sigma_c - 1.0) < 0.01
    assert abs(float(np.mean(readings))) < 4.0 * s.sigma_c / math.sqrt(n)
    assert np.all(np.abs(readings) <= s.half_width_c)


def test_read_is_true_plus_mean_error():
    s = AveragedSensor(half_width_c=0.5, n_sensors=2)
    t = np.array([20.0, 30.0, 40.0])
    u = np.array([[0.5, 0.5], [0.0, 0.0], [1.0, 0.25]])
    out = s.read(t, u)
    # errors -a + 2a u: (0, 0), (-0.5, -0.5), (0.5, -0.25)
    assert np.allclose(out, [20.0, 29.5, 40.125], rtol=0, atol=1e-12)


def test_read_broadcasts_over_leading_axes():
    s = AveragedSensor()
    t = np.full((3, 4), 25.0)
    u = np.random.default_rng(0).random((3, 4, 2))
    out = s.read(t, u)
    assert out.shape == (3, 4)
    assert np.allclose(out, 25.0 + (-0.5 + u).sum(axis=-1) / 2.0, atol=1e-12)


def test_quantisation_rounds_each_sensor():
    q = 0.0625
    rng = np.random.default_rng(7)
    t = rng.uniform(20.0, 50.0, 1000)
    u = rng.random((1000, 2))
    s = AveragedSensor(half_width_c=0.5, n_sensors=2, quantisation_c=q)
    out = s.read(t, u)
    per_sensor = np.round((t[:, None] + (-0.5 + u)) / q) * q
    assert np.allclose(out, per_sensor.mean(axis=1), atol=1e-12)
    # the mean of two multiples of q is a multiple of q / 2
    assert np.allclose(out * 2 / q, np.round(out * 2 / q), atol=1e-9)
    # rounding each sensor is not rounding the mean: somewhere the two differ
    assert np.any(np.abs(out - np.round(out / q) * q) > 1e-9)
    one = AveragedSensor(half_width_c=0.5, n_sensors=1, quantisation_c=q).read(t, u[:, :1])
    assert np.allclose(one / q, np.round(one / q), atol=1e-9)
    assert np.all(np.abs(one - t) <= 0.5 + q / 2 + 1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_sensors": 0},
        {"n_sensors": 1.5},
        {"half_width_c": -0.1},
        {"quantisation_c": -1.0},
        {"half_width_c": float("nan")},
    ],
)
def test_bad_sensor_raises(kwargs):
    with pytest.raises(TwinbenchError):
        AveragedSensor(**kwargs)


def test_unquantised_read_accepts_a_scalar():
    assert AveragedSensor().read(20.0, np.array([0.5, 0.5])) == 20.0


def test_quantised_read_accepts_a_scalar():
    s = AveragedSensor(quantisation_c=0.0625)
    assert s.read(20.0, np.array([0.5, 0.5])) == 20.0
