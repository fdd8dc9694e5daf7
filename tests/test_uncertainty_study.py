"""twinbench.studies.uncertainty: the paper twin open loop, calibration, ablation plumbing, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from twinbench import cli
from twinbench.analysis import solver_error as se
from twinbench.engines import harness
from twinbench.estimators.approaches import APPROACHES
from twinbench.studies import uncertainty as us


def test_paper_open_loop_reproduces_the_kernels_twin(short_paper_scenario):
    # The open-loop paper twin under UADT's own commands is bit-identical to the lock-step kernel.
    sc = short_paper_scenario(60.0)
    sched, tr = us.uadt_schedule(sc, 0)
    mean, sigma = us.paper_open_loop(sc.plant, sched, True)
    assert sigma.size == tr.time_s.size  # the last tick falls on the duration: it is the final state
    np.testing.assert_array_equal(sigma, tr.sigma_model[0])
    np.testing.assert_array_equal(mean, tr.model_t[0])
    assert sigma[-1] == tr.final_twin_sigma[0, 0]
    sc2 = short_paper_scenario(61.0)
    sched2, tr2 = us.uadt_schedule(sc2, 0)
    _, sigma2 = us.paper_open_loop(sc2.plant, sched2, True)
    np.testing.assert_array_equal(sigma2[:-1], tr2.sigma_model[0])
    assert sigma2[-1] == tr2.final_twin_sigma[0, 0]
    _, sigma0 = us.paper_open_loop(sc.plant, sched, False)
    # the h² term accumulates linearly on σ: (t/h + 1) h² on top of the rest (sub-additively)
    assert sigma[-1] - sigma0[-1] == pytest.approx(se.paper_dt2_term(np.array([60.0]), 0.001)[0], rel=0.05)


def test_uadt_schedule_covers_the_duration(short_paper_scenario):
    sc = short_paper_scenario(61.0)
    sched, tr = us.uadt_schedule(sc, 0)
    assert sched.time_s[-1] == pytest.approx(61.0)
    assert sched.heater.size == tr.command.shape[1]
    assert harness.run(sc, APPROACHES["UADT"], 1, 1).command.tolist() == tr.command.tolist()  # no reading used


def test_calibration_csv_and_summary(short_paper_scenario):
    sc = short_paper_scenario(300.0)
    cal = us.calibrate(sc, 2000, 0)
    s = us.calibration_summary(cal)
    assert s["linear_vs_mc"]["max_relative_deviation_sigma"] < 0.05
    assert 0.93 <= s["coverage_vs_mc"]["linear"] <= 0.97
    text = us.sigma_csv(cal).splitlines()
    assert text[0].split(",") == list(us.SIGMA_COLUMNS)
    assert len(text) == cal.time_s.size + 1
    assert s["error_budget_at_end_c"]["paper_dt2_term"] == pytest.approx(0.300001)


def test_small_study_writes_its_folder(short_paper_scenario, tmp_path):
    proto = us.UncertaintyProtocol(
        scenario=short_paper_scenario(90.0),
        samples=300,
        runs=3,
        sweep_runs=2,
        seed=1,
        approaches=("UAPT", "UADT", "MDTS", "UADT-L", "MDTS-L"),
        limits_c=(0.05, 0.3),
    )
    res = us.run_study(proto)
    out = tmp_path / "unc"
    us.write_folder(out, res, proto, ["twinbench", "test"])
    assert {p.name for p in out.iterdir()} >= {
        "summary.json",
        "manifest.json",
        "sigma_t.csv",
        "ablation.csv",
        "flow_pipes.png",
        "flow_pipes.svg",
    }
    summary = json.loads((out / "summary.json").read_text())
    assert [r["approach"] for r in summary["ablation"]] == list(proto.approaches)
    assert [r["reliability_limit_c"] for r in summary["limit_sweep"]] == [0.05, 0.3]
    assert len(summary["findings"]) >= 6
    lines = (out / "ablation.csv").read_text().splitlines()
    assert lines[0].split(",") == list(us.ABLATION_COLUMNS) and len(lines) == 1 + 5 + 2
    sweep = {r["reliability_limit_c"]: r for r in summary["limit_sweep"]}
    assert sweep[0.05]["syncs_per_run"] > sweep[0.3]["syncs_per_run"]
    assert "MDTS-L" in us.table(res.summary)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["resolved"]["samples"] == 300


@pytest.mark.parametrize(
    "argv",
    [
        ["reproduce", "uncertainty", "--samples", "0"],
        ["reproduce", "uncertainty", "--runs", "x"],
        ["reproduce", "uncertainty", "--bogus"],
    ],
)
def test_cli_bad_input_is_one_line_exit_2(argv, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")


def test_cli_refuses_non_empty_out(tmp_path, capsys):
    (tmp_path / "x").write_text("")
    assert cli.main(["reproduce", "uncertainty", "--out", str(tmp_path), "--quiet"]) == 2
    assert "not empty" in capsys.readouterr().err
