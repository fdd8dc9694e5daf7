"""Shared fixtures and helpers of the twinbench test suite."""

from __future__ import annotations

import dataclasses
import json
import re

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from twinbench.engines import harness
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario

# No deadlines: the suite asserts results, never timings (the first call into numba compiles).
settings.register_profile("twinbench", deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("twinbench")


def experiment_text(**keys: object) -> str:
    """An experiment file's TOML text from its keys, in the order given: values as TOML
    (``"str"``, ``3``, ``30.0``, ``["PT", "MDTS"]``, ``true``), a dict as a ``[table]`` and a list
    of dicts as ``[[tables]]`` after the plain keys. ``experiment_text(name="t", runs=3)`` is
    ``'name = "t"\nruns = 3\n'``; tests import it with ``from conftest import experiment_text``."""
    return _toml_table(keys, "")


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _toml_table(table: dict[str, object], prefix: str) -> str:
    def is_tables(v: object) -> bool:
        return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)

    text = "".join(
        f"{_toml_key(k)} = {json.dumps(v)}\n" for k, v in table.items() if not isinstance(v, dict) and not is_tables(v)
    )
    for k, v in table.items():
        name = prefix + _toml_key(k)
        if isinstance(v, dict):
            text += f"\n[{name}]\n" + _toml_table(v, name + ".")
        elif isinstance(v, list) and is_tables(v):
            text += "".join(f"\n[[{name}]]\n" + _toml_table(x, name + ".") for x in v)
    return text


@pytest.fixture(scope="module")
def one_numba_thread():  # type: ignore[no-untyped-def]
    """Kernels single-threaded for a module (``pytestmark = pytest.mark.usefixtures(...)``): the tick
    engine launches parallel kernels every tick, which on a small shared machine costs far more
    than it saves (results do not depend on it)."""
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(old)


@pytest.fixture
def case_dir(tmp_path, monkeypatch):  # type: ignore[no-untyped-def]
    """A bad-input case's folder (``tmp_path``): the working folder, where no recordings are found
    by name (``TWINBENCH_DATA`` points at a folder that does not exist)."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TWINBENCH_DATA", str(tmp_path / "no-data-here"))
    return tmp_path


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


def assert_steps_agree(ref, fast, states, n_ticks, irregular_every, same_state, tol=1e-9):  # type: ignore[no-untyped-def]
    """Step a reference tick estimator and its fast reimplementation side by side, from the states
    ``(ref_state, fast_state)`` (``n`` runs: ``len(ref_state)``, one filter a run), on the same
    random readings (30 + N(0, 2) °C) and heater commands (a fair coin a run), one generator
    seeded 11; the interval 3 s, 4.5 s at every ``irregular_every``-th tick, 0 at tick 0. At every
    tick each field of the estimates agrees within ``tol`` and ``same_state(fast_state, ref_state)``
    checks the states."""
    sr, sf = states
    n = len(sr)
    rng = np.random.default_rng(11)
    for k in range(n_ticks):
        interval = 0.0 if k == 0 else (3.0 if k % irregular_every else 4.5)
        heater = (rng.random(n) < 0.5).astype(float)
        y = 30.0 + rng.normal(0.0, 2.0, n)
        sr, er = ref.step(sr, y, heater, interval)
        sf, ef = fast.step(sf, y, heater, interval)
        for name, a, b in zip(er._fields, er, ef):
            np.testing.assert_allclose(np.asarray(b, float), np.asarray(a, float), rtol=0, atol=tol, err_msg=name)
        same_state(sf, sr)


@pytest.fixture
def steps_agree():  # type: ignore[no-untyped-def]
    """The :func:`assert_steps_agree` helper, as a fixture (for tests/baselines)."""
    return assert_steps_agree


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: a test that takes several seconds (builds a wheel)")


CUP_PLUGIN = '''
"""A third party's plant: a cup of coffee cooling, heated by a switched plate (one state)."""
import numpy as np
from twinbench.core.arith import u_mul, u_scale, u_sub
from twinbench.system.model import Parameter, PlantModel, ParameterFault, derivative, derivative_ureal
from twinbench.system.sensors import AveragedSensor


@derivative
def f(x, c, th, out):
    out[0] = th[1] * c - th[0] * (x[0] - 20.0)


@derivative_ureal
def fu(xm, xs, c, tm, ts, om, os):
    px, pu = u_scale(tm[1], ts[1], c)
    lx, lu = u_mul(tm[0], ts[0], xm[0] - 20.0, xs[0])
    om[0], os[0] = u_sub(px, pu, lx, lu)


def cup():
    """a cup of coffee on a switched hot plate (test plug-in)"""
    return PlantModel(
        name="cup", description="a cup of coffee on a switched hot plate", source="test", state_names=("T",),
        unit="°C", measured=0, actuator="plate", command_raises=True,
        parameters=(Parameter("k_per_s", "1/s", 0.01, 0.0102, 0.0002, "test"),
                    Parameter("heat_k_per_s", "K/s", 1.0, 1.0, 0.01, "test")),
        truth_x0=(60.0,), twin_x0=(60.0,), twin_x0_sigma=(0.1,), solver_step_s=0.01, control_period_s=1.0,
        duration_s=200.0, lower=60.0, upper=65.0, sensor=AveragedSensor(0.5, 2, 0.0), reliability_limit=0.3,
        derivative=f, derivative_ureal=fu,
        faults=(ParameterFault("draught", "the cup in a draught", "k_per_s", factor=3.0),),
        fault_time_s=100.0,
    )
'''
CUP_MODULE = "mycup"
"""The module name the plug-in is written under: one name and one source for every test that uses
it, so the plant-specialised kernels generated for it (keyed by its source) compile once per suite."""


@pytest.fixture
def cup_plugin(tmp_path, monkeypatch) -> str:  # type: ignore[no-untyped-def]
    """A third party's plant module written to ``tmp_path`` and importable: returns ``"mycup:cup"``."""
    (tmp_path / f"{CUP_MODULE}.py").write_text(CUP_PLUGIN, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    return f"{CUP_MODULE}:cup"
