"""Box temperature sensors: an averaged set of DS18S20-like sensors with uniform error.

Each sensor reads T + e_i with e_i ~ U(-a, a) (a = accuracy half-width; DS18S20 data sheet,
Maxim/Analog Devices: ±0.5 °C), optionally quantised to the resolution q (0.0625 °C for the
DS18S20's extended-resolution reading). The reported box temperature is the mean of n sensors, so
its standard uncertainty is (a / √3) / √n — for the paper's pair, 0.5 / √3 / √2 ≈ 0.204 (paper,
Secs. 3.1, 4.1; the reference code types in 0.204, here it is computed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinbench.core import arith
from twinbench.core.errors import TwinbenchError, require_non_negative

MAX_SENSORS = 1000
"""Most sensors one averaged reading may combine (each adds a random draw per run and tick)."""


@dataclass(frozen=True)
class AveragedSensor:
    """n independent sensors with uniform error on ±``half_width_c``, averaged."""

    half_width_c: float = 0.5
    """Accuracy half-width a of each sensor, °C (DS18S20: 0.5)."""
    n_sensors: int = 2
    """How many box sensors are averaged (paper: 2)."""
    quantisation_c: float = 0.0
    """Resolution each sensor rounds to, °C; 0 for none (DS18S20 extended: 0.0625)."""
    period_s: float = 0.0
    """Seconds between the sensor's samples; 0: read whenever the loop asks (every control tick and,
    for the paper MDTS, each reset instant: the authors' code). The paper's DS18S20 "can be read
    only once every two seconds" (Sec. 3.1): 2. Modelled in the incubator's lock-step loop
    (:mod:`twinbench.engines.lockstep`); at most the control period."""

    def __post_init__(self) -> None:
        require_non_negative("sensor half_width_c", self.half_width_c)
        require_non_negative("sensor quantisation_c", self.quantisation_c)
        require_non_negative("sensor period_s", self.period_s)
        if int(self.n_sensors) != self.n_sensors or not 1 <= self.n_sensors <= MAX_SENSORS:
            raise TwinbenchError(
                f"sensor n_sensors must be a whole number from 1 to {MAX_SENSORS}, got {self.n_sensors!r}"
            )

    @property
    def sigma_c(self) -> float:
        """Standard uncertainty of the averaged reading: (a/√3)/√n (quantisation adds q/√12 per sensor)."""
        per_sensor_var = (self.half_width_c / math.sqrt(3.0)) ** 2 + self.quantisation_c**2 / 12.0
        return math.sqrt(per_sensor_var / self.n_sensors)

    def read(self, true_t_c: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        """Averaged readings for a batch (:func:`twinbench.core.arith.sensor_read`, the one definition).

        ``true_t_c`` has shape (...,); ``uniforms`` has shape (..., n_sensors) with values in [0, 1)
        (one per sensor, from the run's generator). Returns shape (...,).
        """
        return arith.sensor_read_arrays(true_t_c, uniforms, self.half_width_c, self.quantisation_c)
