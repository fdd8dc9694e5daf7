"""twinbench.engines.harness: scenarios, seeds and streams, and the closed-loop traces."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness
from twinbench.estimators.approaches import APPROACHES, approach
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario
from twinbench.system.sensors import AveragedSensor


def array_fields(tr: harness.Trace) -> dict[str, np.ndarray]:
    return {f.name: getattr(tr, f.name) for f in dataclasses.fields(tr) if isinstance(getattr(tr, f.name), np.ndarray)}


def assert_traces_identical(a: harness.Trace, b: harness.Trace) -> None:
    fa, fb = array_fields(a), array_fields(b)
    assert fa.keys() == fb.keys()
    for name in fa:
        assert fa[name].dtype == fb[name].dtype, name
        assert np.array_equal(fa[name], fb[name], equal_nan=True), name


def concat_traces(parts: list[harness.Trace]) -> dict[str, np.ndarray]:
    """Run-axis concatenation of every per-run array (time_s is shared)."""
    out = {}
    for name, first in array_fields(parts[0]).items():
        if name == "time_s":
            out[name] = first
        else:
            out[name] = np.concatenate([array_fields(p)[name] for p in parts], axis=0)
    return out


# ---------------------------------------------------------------------------------------------
# scenario arithmetic and validation


def test_scenario_step_and_tick_counts(paper_preset):
    sc = paper_scenario(paper_preset)
    assert sc.duration_s == 2500.0
    assert sc.steps_per_tick == 3000
    assert sc.n_steps == 2_500_001  # t = 0, dt, ..., 2500 s
    assert sc.n_ticks == 834  # ticks at 0, 3, ..., 2499 s
    assert sc.tick_times_s[-1] == 2499.0
    short = paper_scenario(paper_preset, 60.0)
    assert short.n_ticks == 21 and short.tick_times_s[-1] == 60.0


def test_scenario_validation(paper_preset):
    with pytest.raises(TwinbenchError):
        paper_scenario(paper_preset, 0.0001)  # shorter than one solver step
    with pytest.raises(TwinbenchError):
        paper_scenario(paper_preset, -5.0)
    with pytest.raises(TwinbenchError):
        Scenario(plant=paper_preset, reliability_limit_c=0.0)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_check_runs_rejects(bad):
    with pytest.raises(TwinbenchError):
        harness.check_runs(bad)


def test_check_runs_accepts():
    assert harness.check_runs(3) == 3 and harness.check_runs(2.0) == 2


def test_negative_seed_rejected(short_paper_scenario):
    with pytest.raises(TwinbenchError):
        harness.run(short_paper_scenario(3.0), approach("PT"), 1, -1)


def test_run_streams_are_seedsequence_children():
    """Run i, purpose p is the child SeedSequence(entropy).spawn(.)[i].spawn(.)[p]."""
    root = np.random.SeedSequence(1234)
    child = root.spawn(4)[3].spawn(2)[1]
    expected = np.random.Generator(np.random.PCG64(child)).random(5)
    assert np.array_equal(harness.run_stream(1234, 3, 1).random(5), expected)
    a = harness.tick_uniforms(7, np.array([0, 1, 2]), 10, 2)
    b = harness.tick_uniforms(7, np.array([2]), 10, 2)
    assert a.shape == (3, 10, 2) and np.array_equal(a[2], b[0])
    assert not np.array_equal(a[0], a[1])
    # the event pool is a prefix of one stream: a larger pool starts with the smaller one
    small = harness.event_uniforms(7, np.array([0, 1]), 16, 2)
    big = harness.event_uniforms(7, np.array([0, 1]), 64, 2)
    assert np.array_equal(big[:, :16], small)


# ---------------------------------------------------------------------------------------------
# the paper's numbers


def test_uadt_sigma_at_2500s_is_the_papers(paper_preset):
    sc = paper_scenario(paper_preset)
    tr = harness.run(sc, approach("UADT"), 1, 0)
    assert abs(tr.final_twin_sigma[0, 0] - 2.52) <= 0.01
    # the twin never looks at the plant: its σ only grows
    assert np.all(np.diff(tr.sigma_model[0]) > 0)


# ---------------------------------------------------------------------------------------------
# reproducibility and common random numbers


def test_same_seed_bit_identical_mdts(short_paper_scenario):
    sc = short_paper_scenario(300.0)
    a = harness.run(sc, approach("MDTS"), 3, 42)
    b = harness.run(sc, approach("MDTS"), 3, 42)
    assert_traces_identical(a, b)
    c = harness.run(sc, approach("MDTS"), 3, 43)
    assert not np.array_equal(a.perceived_t, c.perceived_t)


@pytest.mark.parametrize("name", ["MDTS", "PT"])
def test_results_independent_of_batching(short_paper_scenario, name):
    sc = short_paper_scenario(360.0)  # long enough for MDTS to reset its twin
    a = approach(name)
    whole = harness.run_paper(sc, a, np.arange(10), 5)
    if name == "MDTS":
        assert np.all(whole.syncs.sum(axis=1) > 0)
    parts = [harness.run_paper(sc, a, np.arange(0, 5), 5), harness.run_paper(sc, a, np.arange(5, 10), 5)]
    joined = concat_traces(parts)
    for key, value in array_fields(whole).items():
        assert np.array_equal(value, joined[key], equal_nan=True), key
    # and a single run in isolation is the same run
    alone = harness.run_paper(sc, a, np.array([7]), 5)
    assert np.array_equal(alone.perceived_t[0], whole.perceived_t[7])


def test_batching_with_event_pool_redraw():
    """MDTS resetting every few steps overflows the first event pool (64): the harness redraws
    a larger prefix of the same stream, so the result still does not depend on the batch."""
    plant = plants.paper()
    sc = Scenario(
        plant=plant,
        sensor=AveragedSensor(half_width_c=1e-6, n_sensors=2),
        reliability_limit_c=5e-6,
        duration_s=9.0,
    )
    a = approach("MDTS")
    whole = harness.run_paper(sc, a, np.arange(4), 11)
    assert whole.syncs.sum(axis=1).min() > 64  # the pool really ran out
    parts = [harness.run_paper(sc, a, np.array([0, 1]), 11), harness.run_paper(sc, a, np.array([2, 3]), 11)]
    joined = concat_traces(parts)
    for key, value in array_fields(whole).items():
        assert np.array_equal(value, joined[key], equal_nan=True), key


def test_common_random_numbers_pt_uapt(short_paper_scenario):
    sc = short_paper_scenario(60.0)
    pt = harness.run(sc, approach("PT"), 6, 9)
    uapt = harness.run(sc, approach("UAPT"), 6, 9)
    assert np.array_equal(pt.perceived_t[:, 0], uapt.perceived_t[:, 0])
    assert np.array_equal(pt.true_t[:, 0], uapt.true_t[:, 0])
    # the perceived value is the reading: truth + mean error of the pre-drawn tick uniforms
    u = harness.tick_uniforms(9, np.arange(6), sc.n_ticks, 2)
    expected = AveragedSensor().read(pt.true_t, u)
    assert np.allclose(pt.perceived_t, expected, rtol=0, atol=1e-12)
    assert not np.array_equal(pt.perceived_t[0], pt.perceived_t[1])


# ---------------------------------------------------------------------------------------------
# the approaches


def test_mdts_invariants(short_paper_scenario):
    sc = short_paper_scenario(600.0)
    tr = harness.run(sc, approach("MDTS"), 3, 0)
    sigma_c = AveragedSensor().sigma_c
    assert np.all(tr.sigma_reading == sigma_c)
    assert np.all(tr.sigma_model <= 0.3 + 1e-5)
    assert np.all(tr.sigma_fused < np.minimum(tr.sigma_model, tr.sigma_reading))
    assert np.all(tr.syncs.sum(axis=1) > 0)
    assert np.array_equal(tr.perceived_sigma, tr.sigma_fused)
    # μ is the inverse-variance fusion of U and U'
    expected = np.sqrt(tr.sigma_model**2 * sigma_c**2 / (tr.sigma_model**2 + sigma_c**2))
    assert np.allclose(tr.sigma_fused, expected, rtol=1e-12)


def test_gt_perceives_the_truth(short_paper_scenario):
    tr = harness.run(short_paper_scenario(120.0), approach("GT"), 2, 0)
    assert np.array_equal(tr.perceived_t, tr.true_t)
    assert np.all(tr.perceived_sigma == 0.0)
    assert np.all(np.isnan(tr.sigma_reading)) and np.all(np.isnan(tr.sigma_model))
    assert np.all(np.isnan(tr.sigma_fused)) and np.all(np.isnan(tr.final_twin_sigma))


@pytest.mark.parametrize("name", ["GT", "PT", "UAPT", "UADT", "MDTS"])
def test_trace_shapes_and_nan_pattern(short_paper_scenario, name):
    sc = short_paper_scenario(30.0)
    a = APPROACHES[name]
    tr = harness.run(sc, a, 2, 1)
    assert tr.approach == name and tr.n_runs == 2
    assert np.array_equal(tr.time_s, sc.tick_times_s)
    for arr in (tr.true_t, tr.perceived_t, tr.perceived_sigma, tr.command, tr.sigma_model, tr.sigma_fused, tr.syncs):
        assert arr.shape == (2, sc.n_ticks)
    assert tr.final_twin_sigma.shape == (2, 2)
    assert set(np.unique(tr.command)) <= {0, 1}
    assert np.isnan(tr.sigma_reading).all() == (not a.uses_reading)
    assert np.isnan(tr.sigma_model).all() == (not a.uses_twin)
    assert np.isnan(tr.sigma_fused).all() == (name != "MDTS")
    if name == "UAPT":
        assert np.all(tr.perceived_sigma == AveragedSensor().sigma_c)
    if name in ("GT", "PT"):
        assert np.all(tr.perceived_sigma == 0.0)


def test_controller_switches_on_at_t0(short_paper_scenario):
    """Every approach starts off and is well below the band at t = 0, so it switches on."""
    sc = short_paper_scenario(30.0)
    for name in ("GT", "PT", "UAPT", "UADT", "MDTS"):
        tr = harness.run(sc, approach(name), 2, 3)
        assert np.all(tr.command[:, 0] == 1), name


@pytest.mark.parametrize("bad", [float("inf"), float("nan"), "abc"])
def test_check_runs_non_numbers_give_twinbench_error(bad):
    with pytest.raises(TwinbenchError):
        harness.check_runs(bad)
