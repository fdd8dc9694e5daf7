"""The tick-level exact engine: convergence of Euler to it, chunking invariance, agreement with MDTS-L."""

from __future__ import annotations

import numpy as np

from twinbench.analysis import metrics
from twinbench.engines import exact as exact_engine
from twinbench.engines import harness
from twinbench.estimators.approaches import approach
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario


def _scenario(duration_s: float = 600.0) -> Scenario:
    return paper_scenario(plants.paper(), duration_s)


def test_euler_converges_to_the_exact_engine_linearly() -> None:
    sc = _scenario(300.0)
    schedule = (np.arange(sc.n_ticks) % 40 < 25).astype(float)  # open loop: on 75 s, off 45 s
    exact = exact_engine.run(sc, 2, 0, mitigate=False, schedule=schedule)
    errors = []
    for step in (0.1, 0.05, 0.025, 0.0125):
        eul = exact_engine.run(sc, 2, 0, mitigate=False, solver="euler", solver_step_s=step, schedule=schedule)
        errors.append(
            max(
                abs(eul.final_true_t_c[0] - exact.final_true_t_c[0]),
                abs(eul.final_twin_t_c[0] - exact.final_twin_t_c[0]),
                abs(eul.final_twin_sigma_c[0] - exact.final_twin_sigma_c[0]),
            )
        )
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert errors[-1] < errors[0] / 6
    assert np.all((ratios > 1.8) & (ratios < 2.2)), ratios


def test_chunking_does_not_change_any_run() -> None:
    sc = _scenario(300.0)
    whole = exact_engine.run(sc, 7, 3, chunk_runs=7)
    parts = exact_engine.run(sc, 7, 3, chunk_runs=2)
    for f in ("sum_abs_switch_error_c", "switches", "syncs", "covered_ticks", "sum_sq_error_c2", "final_twin_sigma_c"):
        assert np.array_equal(getattr(whole, f), getattr(parts, f)), f


def test_agrees_with_the_per_tick_mdts_l() -> None:
    """Same twin, same readings; the per-tick harness integrates the truth by 1 ms Euler instead."""
    sc = _scenario(600.0)
    ex = exact_engine.run(sc, 20, 5)
    tr = harness.run(sc, approach("MDTS-L"), 20, 5)
    se = metrics.switch_errors(tr)
    assert np.array_equal(ex.switches, np.bincount(se.run, minlength=20).astype(float))
    assert np.array_equal(ex.syncs, tr.syncs.sum(axis=1).astype(float))
    assert abs(ex.sum_abs_switch_error_c.sum() / ex.switches.sum() - np.abs(se.error).mean()) < 2e-3
    covered = np.abs(tr.perceived_t - tr.true_t) <= 2.0 * tr.perceived_sigma
    assert abs(ex.coverage_2sigma.mean() - covered.mean()) < 0.01


def test_uadt_l_never_syncs_and_its_sigma_grows() -> None:
    res = exact_engine.run(_scenario(900.0), 3, 0, mitigate=False)
    assert np.all(res.syncs == 0)
    assert np.all(res.final_twin_sigma_c > 0.1)
