"""The reliability verdict (paper Sec. 4.1: a simulation is reliable while its output's
uncertainty stays below an explicit limit): ``runs.csv``'s ``reliable_share``, the share of ticks
with the model's σ at most the run's limit, and its way through ``compare``."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.analysis import compare
from twinbench.experiments import runner

sys.path.insert(0, str(Path(__file__).parent))
from conftest import experiment_text, make_trace

pytestmark = pytest.mark.usefixtures("one_numba_thread")


def test_the_share_counts_ticks_with_sigma_at_most_the_limit() -> None:
    tr = make_trace(
        command=np.zeros((3, 4)),
        sigma_model=np.array(
            [
                [0.1, 0.2, 0.3, 0.4],  # 0.3 itself is within the limit
                [0.5, np.nan, 0.1, np.nan],  # ticks without a σ are not counted
                [np.nan] * 4,  # no model
            ]
        ),
    )
    got = runner.per_run(tr, 0.3)["reliable_share"]
    np.testing.assert_array_equal(got[:2], [0.75, 0.5])
    assert np.isnan(got[2])


def test_uadt_becomes_unreliable_mdts_stays_reliable(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """The paper's set-up for 600 s: UADT's σ_T grows by the dt² term (about 1 mK per second) past
    0.3 °C near 300 s, so about half of its ticks are reliable; MDTS is reset at the limit, so it
    is reliable at every tick; PT has no model."""
    path = tmp_path / "r.toml"
    path.write_text(
        experiment_text(name="r", runs=2, seed=0, duration_s=600.0, approaches=["PT", "UADT", "MDTS"]),
        encoding="utf-8",
    )
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    rows = list(csv.DictReader((tmp_path / "out" / "runs.csv").open(encoding="utf-8")))
    share = {(r["approach"], r["run"]): r["reliable_share"] for r in rows}
    assert share[("PT", "0")] == ""
    uadt = [float(share[("UADT", r)]) for r in "01"]
    sigma = [
        float(r["sigma_model"])
        for r in csv.DictReader((tmp_path / "out" / "uncertainty.csv").open(encoding="utf-8"))
        if r["approach"] == "UADT" and r["run"] == "0"
    ]
    assert uadt[0] == pytest.approx(np.mean(np.array(sigma) <= 0.3), abs=1e-12)
    assert 0.3 < uadt[0] < 0.7
    assert [float(share[("MDTS", r)]) for r in "01"] == [1.0, 1.0]
    result = compare.compare([tmp_path / "out"], "MDTS", metrics=["reliable_share"])
    block = result["reliable_share"]
    assert isinstance(block, dict) and "PT" not in block  # PT has no model: no row
    assert block["MDTS"]["mean"] == 1.0 and block["UADT"]["diff"] == pytest.approx(np.mean(uadt) - 1.0)
    capsys.readouterr()


def test_the_heater_states_verdict_is_its_own(tmp_path: Path) -> None:
    """Per state (issue: "reliable share of time per state at its limit"): the twin's σ_Th at every
    tick against its 1 °C limit. UADT's σ_Th grows by the dt² term as σ_T does (past 1 °C near
    1000 s); MDTS's reset averages it with the heater "reading" and keeps it small; the KF records
    none (blank)."""
    from twinbench.engines import harness
    from twinbench.estimators.approaches import approach
    from twinbench.system import plants
    from twinbench.system.scenario import paper_scenario

    sc = paper_scenario(plants.paper())
    uadt = harness.run(sc, approach("UADT"), 2, 0)
    assert uadt.sigma_hidden is not None and uadt.sigma_hidden.shape == uadt.sigma_model.shape
    share = runner.per_run(uadt, 0.3)["reliable_share_hidden"]
    expected = np.mean(uadt.sigma_hidden <= plants.HEATER_RELIABILITY_LIMIT_C, axis=1)
    np.testing.assert_allclose(share, expected, rtol=0, atol=0)
    assert 0.2 < share[0] < 0.6  # reliable until σ_Th passes 1 °C, about 1000 s of 2500 s
    # the last tick is at 2499 s, the final σ at 2500 s: one more second of the dt² term (1 mK)
    np.testing.assert_allclose(uadt.sigma_hidden[:, -1], uadt.final_twin_sigma[:, 1] - 1e-3, rtol=0, atol=1e-5)
    mdts = runner.per_run(harness.run(sc, approach("MDTS"), 2, 0), 0.3)["reliable_share_hidden"]
    assert list(mdts) == [1.0, 1.0]
    kf = runner.per_run(harness.run(sc, approach("KF"), 2, 0), 0.3)["reliable_share_hidden"]
    assert np.isnan(kf).all()
