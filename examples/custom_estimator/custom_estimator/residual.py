"""A residual-threshold detector: |ν| > k √S for n ticks in a row (ν = y − x⁻, S its variance).

With ν Gaussian N(0, S) under no fault, one tick exceeds k = 3 with probability 0.0027 and n = 3
ticks in a row (independent) with ~2 × 10⁻⁸: a false alarm every ~50 000 h at a 3 s tick. It is
the two-sided version of twinbench's NIS detector with gate k² = 9, written as a plain Python
plug-in (:class:`twinbench.detectors.TickDetector` protocol) to show the interface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinbench.detectors import DetectorSignals


@dataclass(frozen=True)
class ResidualDetector:
    """|y − x⁻| > 3 √S for 3 consecutive ticks (a plain-Python plug-in detector)"""

    k: float = 3.0
    n_consecutive: int = 3

    def init(self, n_runs: int) -> np.ndarray:
        return np.zeros(n_runs, dtype=np.int64)  # consecutive exceedances per run

    def step(self, state: np.ndarray, signals: DetectorSignals) -> tuple[np.ndarray, np.ndarray]:
        nu = signals.reading - signals.prior_x
        s = signals.innovation_var
        valid = np.isfinite(nu) & (s > 0)  # no model yet: no evidence
        bad = valid & (np.abs(nu) > self.k * np.sqrt(np.where(valid, s, 1.0)))
        count = np.where(bad, state + 1, 0)
        return count, count >= self.n_consecutive
