"""Bang-bang controllers of the incubator heater: classical and uncertainty-aware.

Both are the two-state machine CoolingDown ⇄ Heating of the reference
(``ControllerModel.java`` and ``ControllerModelUncertaintyAware.java``, desired 45 ± 10 °C):

* classical: CoolingDown → Heating when T ≤ lower; Heating → CoolingDown when T ≥ upper;
* uncertainty-aware: CoolingDown → Heating when P(T ≤ lower) ≥ c; Heating → CoolingDown when
  P(T ≥ upper) ≥ c, with T ~ N(x, σ²) and the exact normal CDF (c = 0.95 in the paper).

The controller ticks every control period from t = 0 and starts in CoolingDown (heater off).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinbench.core import arith
from twinbench.core.errors import TwinbenchError, require_finite


@dataclass(frozen=True)
class BangBang:
    """Band [lower_c, upper_c] and the confidence c of the uncertainty-aware variant."""

    lower_c: float = 35.0
    upper_c: float = 55.0
    confidence: float = 0.95

    def __post_init__(self) -> None:
        require_finite("controller lower_c", self.lower_c)
        require_finite("controller upper_c", self.upper_c)
        if not self.lower_c < self.upper_c:
            raise TwinbenchError(f"controller lower_c={self.lower_c} must be below upper_c={self.upper_c}")
        if not 0.0 < self.confidence <= 1.0:
            raise TwinbenchError(f"controller confidence must be in (0, 1], got {self.confidence!r}")


def prob_le(x: np.ndarray, sigma: np.ndarray, c: float) -> np.ndarray:
    """P(T ≤ c), T ~ N(x, σ²); crisp where σ = 0 (:func:`twinbench.core.arith.prob_le`)."""
    return arith.prob_le_arrays(x, sigma, c)


def prob_ge(x: np.ndarray, sigma: np.ndarray, c: float) -> np.ndarray:
    """P(T ≥ c), T ~ N(x, σ²); crisp where σ = 0 (:func:`twinbench.core.arith.prob_ge`)."""
    return arith.prob_ge_arrays(x, sigma, c)


def step(heating: np.ndarray, x: np.ndarray, sigma: np.ndarray, config: BangBang, aware: bool) -> np.ndarray:
    """Next heater state for a batch (bool arrays, run axis first): :func:`twinbench.core.arith.switch`."""
    return arith.switch_arrays(heating, x, sigma, config.lower_c, config.upper_c, aware, config.confidence)
