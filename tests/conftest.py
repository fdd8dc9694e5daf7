"""Shared fixtures and helpers of the twinbench test suite."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from twinbench.engines import harness
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario

# No deadlines: the suite asserts results, never timings (the first call into numba compiles).
settings.register_profile("twinbench", deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("twinbench")


@pytest.fixture
def paper_preset() -> plants.PlantPreset:
    """The paper's incubator preset (1 ms steps, 3 s control period)."""
    return plants.paper()


@pytest.fixture
def short_paper_scenario(paper_preset: plants.PlantPreset):
    """A factory: the paper's scenario shortened to ``duration_s`` (default 60 s)."""

    def make(duration_s: float = 60.0, **changes: object) -> Scenario:
        sc = paper_scenario(paper_preset, duration_s)
        return dataclasses.replace(sc, **changes) if changes else sc

    return make


def make_trace(**arrays: object) -> harness.Trace:
    """A :class:`harness.Trace` from small hand-made arrays.

    ``command`` (n_runs, n_ticks) is required; ``time_s`` defaults to 0, 3, 6, ...; every other
    required field not given is filled with NaN (per-tick float fields), zeros (``syncs``), -1
    (``alarm_tick``) or a name (``approach``); fields with defaults keep them, so the helper keeps
    working when fields are added to Trace.
    """
    command = np.asarray(arrays["command"], dtype=np.int8)
    n_runs, n_ticks = command.shape
    values: dict[str, object] = {}
    for f in dataclasses.fields(harness.Trace):
        if f.name in arrays:
            v = arrays[f.name]
            values[f.name] = v if f.name == "approach" else np.asarray(v)
        elif f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
            continue  # optional field: keep its default
        elif f.name == "approach":
            values[f.name] = "XX"
        elif f.name == "time_s":
            values[f.name] = np.arange(n_ticks) * 3.0
        elif f.name == "command":
            values[f.name] = command
        elif f.name == "syncs":
            values[f.name] = np.zeros((n_runs, n_ticks), dtype=np.int64)
        elif f.name == "alarm_tick":
            values[f.name] = np.full(n_runs, -1, dtype=np.int64)
        elif f.name == "final_twin_sigma":
            values[f.name] = np.full((n_runs, 2), np.nan)
        else:
            values[f.name] = np.full((n_runs, n_ticks), np.nan)
    values["command"] = command
    return harness.Trace(**values)  # type: ignore[arg-type]


@pytest.fixture
def trace_factory():
    """The :func:`make_trace` helper, as a fixture."""
    return make_trace


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: a test that takes several seconds (builds a wheel)")
