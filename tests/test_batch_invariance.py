"""Every registered approach gives each run the same numbers whatever the batch it runs in."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twinbench.engines import harness
from twinbench.estimators.approaches import APPROACHES, approach
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario


@pytest.mark.parametrize("name", sorted(APPROACHES))
def test_split_batches_equal_one_batch(name: str) -> None:
    sc = paper_scenario(plants.paper(), 60.0)
    whole = harness.run_indices(sc, approach(name), np.arange(4), 11)
    parts = harness.concat(
        [
            harness.run_indices(sc, approach(name), np.array([0]), 11),
            harness.run_indices(sc, approach(name), np.array([1, 2, 3]), 11),
        ]
    )
    for f in dataclasses.fields(whole):
        a, b = getattr(whole, f.name), getattr(parts, f.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b, equal_nan=True), f"{name}: {f.name} depends on the batch"
        else:
            assert a == b
