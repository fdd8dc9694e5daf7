"""Randomness for estimators: one STREAM_ESTIMATOR generator per run, keyed by (seed, global run index)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pytest
from tests.test_replay import PRESET, _synthetic

from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness
from twinbench.estimators.base import KnownInputs, PluginEstimator, TickEstimate, check_estimator, initial_state
from twinbench.studies import replay
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario


@dataclass(frozen=True)
class Dice:
    """Perceives the reading plus one uniform of its run's stream per tick (to see the streams)."""

    name: str = "dice"
    uncertainty_aware: bool = False

    def init(self, n_runs: int) -> None:
        raise AssertionError("the engine must call init_random")

    def init_random(self, rngs: Sequence[np.random.Generator]) -> list[np.random.Generator]:
        return list(rngs)

    def step(
        self, state: list[np.random.Generator], reading: np.ndarray, inputs: KnownInputs, interval_s: float
    ) -> tuple[list[np.random.Generator], TickEstimate]:
        u = np.array([g.random() for g in state])
        nan = np.full(reading.shape, np.nan)
        return state, TickEstimate(reading + u, np.ones_like(u), np.zeros(u.shape, bool), nan, nan, nan)


def _sc() -> Scenario:
    return paper_scenario(plants.paper(), 30.0)


def test_streams_are_keyed_by_the_global_run_index() -> None:
    sc = _sc()
    whole = harness.run_tick(sc, Dice(), np.arange(4), 9)
    part = harness.run_tick(sc, Dice(), np.array([3, 1]), 9)
    np.testing.assert_array_equal(part.perceived_t, whole.perceived_t[[3, 1]])
    want = harness.run_stream(9, 3, harness.STREAM_ESTIMATOR).random(sc.n_ticks)
    np.testing.assert_allclose(whole.perceived_t[3] - whole.reading[3], want, rtol=0, atol=1e-12)
    assert harness.STREAM_ESTIMATOR not in (harness.STREAM_TICK_READINGS, harness.STREAM_EVENT_READINGS)


def test_plugin_wrapper_passes_streams_and_keeps_init_for_the_others() -> None:
    sc = _sc()
    wrapped = PluginEstimator("dice", check_estimator(Dice(), "approach dice"), "approach dice")
    a = harness.run_tick(sc, wrapped, np.arange(2), 4)
    b = harness.run_tick(sc, Dice(), np.arange(2), 4)
    np.testing.assert_array_equal(a.perceived_t, b.perceived_t)

    @dataclass(frozen=True)
    class Plain:
        calls: list[int]

        def init(self, n_runs: int) -> str:
            self.calls.append(n_runs)
            return "state"

    calls: list[int] = []
    plain = PluginEstimator("plain", Plain(calls), "approach plain")
    state = initial_state(plain, 3, lambda: pytest.fail("no streams for an estimator without init_random"))
    assert state.inner == "state"  # the wrapper keeps the plug-in's own state (and the tick, for its checks)
    assert calls == [3]


def test_plugin_init_random_errors_are_one_line() -> None:
    @dataclass(frozen=True)
    class Broken(Dice):
        def init_random(self, rngs: Sequence[np.random.Generator]) -> list[np.random.Generator]:
            raise ValueError("boom")

    with pytest.raises(TwinbenchError, match="approach broken: init_random raised ValueError: boom"):
        initial_state(PluginEstimator("broken", Broken(), "approach broken"), 1, lambda: [np.random.default_rng(0)])

    @dataclass(frozen=True)
    class NotCallable(Dice):
        init_random: int = 3  # type: ignore[assignment]

    with pytest.raises(TwinbenchError, match="init_random"):
        check_estimator(NotCallable(), "approach x")


def test_replay_gives_run_zero_of_its_seed() -> None:
    """Replay runs a stochastic estimator (here the PF, by its "module:factory" string) on run 0's
    stream of ``seed`` (default ``replay.ESTIMATOR_SEED``): the same seed gives the same numbers, another others."""
    rec = _synthetic(120)
    det = replay.det_mod.no_detector()
    spec = "twinbench.baselines.particle:make_pf"
    a = replay.run(rec, PRESET, spec, det, replay.ReplayConfig())
    pf = replay.replay_approach(spec)
    b = replay.run_estimator(rec, PRESET, pf, det, replay.ReplayConfig(), seed=replay.ESTIMATOR_SEED)
    c = replay.run_estimator(rec, PRESET, pf, det, replay.ReplayConfig(), seed=1)
    np.testing.assert_array_equal(a.perceived_x, b.perceived_x)
    assert not np.array_equal(a.perceived_x, c.perceived_x)
    assert np.isfinite(a.perceived_x).all()
    with pytest.raises(TwinbenchError, match="seed"):
        replay.run_estimator(rec, PRESET, pf, det, replay.ReplayConfig(), seed=-1)
