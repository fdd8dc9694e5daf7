"""``twinbench tune``: grid edges, extension, disjoint seeds, the choice recomputed, bad flags."""

from __future__ import annotations

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from twinbench.analysis import metrics
from twinbench.baselines import kf as kf_mod
from twinbench.baselines import model as mdl
from twinbench.cli import main
from twinbench.engines import harness
from twinbench.estimators.approaches import approach
from twinbench.experiments import spec
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario

SMALL = ["--approaches", "KF", "--runs", "3", "--train-runs", "3", "--duration", "1200", "--quiet"]


def _one_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_default_scales_leave_the_kf_bit_identical_and_other_scales_change_it() -> None:
    sc = paper_scenario(plants.paper(), 300.0)
    ref = harness.run(sc, approach("KF"), 2, 5)
    ones = harness.run(sc, approach("KF").with_params((("q_scale", 1.0), ("r_scale", 1.0))), 2, 5)
    assert np.array_equal(ref.perceived_t, ones.perceived_t) and np.array_equal(ref.innovation_var, ones.innovation_var)
    other = harness.run(sc, approach("KF").with_params((("q_scale", 2.0), ("r_scale", 1.0))), 2, 5)
    assert not np.array_equal(ref.perceived_sigma, other.perceived_sigma)


def test_a_grid_edge_is_one_error_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # two values: the minimum is always at an edge
    code = main(
        ["tune", *SMALL, "--detectors", "none", "--q-scales", "1,2", "--r-scales", "1", "--out", str(tmp_path / "a")]
    )
    assert code == 2
    assert "edge of its grid: not tuned" in _one_error(capsys)
    assert not (tmp_path / "a").exists()
    # a threshold grid whose smallest value already has no false alarm: an edge too
    code = main(["tune", *SMALL, "--detectors", "cusum", "--q-scales", "1", "--r-scales", "1",
                 "--cusum-h", "1000,2000", "--out", str(tmp_path / "b")])  # fmt: skip
    assert code == 2
    assert "cusum" in _one_error(capsys)
    # --extend-grid is bounded: 8 halvings of 1e6 still keep every alarm away
    code = main(["tune", *SMALL, "--detectors", "cusum", "--q-scales", "1", "--r-scales", "1",
                 "--cusum-h", "1e6,2e6", "--extend-grid", "--out", str(tmp_path / "c")])  # fmt: skip
    assert code == 2
    assert "after 8 extensions: not tuned" in _one_error(capsys)
    assert not (tmp_path / "c").exists()


@pytest.fixture(scope="module")
def extended(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tune") / "out"
    argv = ["tune", *SMALL, "--detectors", "nis", "--q-scales", "1,2", "--r-scales", "1",
            "--gates", "20,40", "--extend-grid", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    return out


def test_extend_grid_moves_the_choice_inside(extended: Path) -> None:
    man = json.loads((extended / "manifest.json").read_text())
    qs = man["grids"]["KF"]["q_scale"]
    tuned = tomllib.loads((extended / "tuned.toml").read_text())
    q = tuned["approach_params"]["KF"]["q_scale"]
    assert len(qs) > 2 and qs[0] < q < qs[-1]
    gates = man["grids"]["KF/nis"]["gate"]
    gate = tuned["thresholds"]["KF"]["nis"]["gate"]
    assert gates[0] < gate and gates[0] < 20  # extended downwards past the edge
    rows = [
        r for r in csv.DictReader((extended / "tuning.csv").open()) if r["detector"] == "nis" and r["set"] == "train"
    ]
    fa = {float(r["threshold"]): float(r["false_alarms_per_hour"]) for r in rows}
    below = max(g for g in fa if g < gate)
    assert fa[gate] <= 1.0 < fa[below]  # the smallest passing threshold, bracketed


def test_training_and_evaluation_seeds_are_disjoint(extended: Path) -> None:
    man = json.loads((extended / "manifest.json").read_text())
    assert man["training"]["seed_entropy"] != man["evaluation"]["seed_entropy"] == man["seed_entropy"] == 0
    assert man["training"]["seed_entropy"] == int(np.random.SeedSequence(0).spawn(1)[0].generate_state(1)[0])
    rows = list(csv.DictReader((extended / "tuning.csv").open()))
    assert {r["seed_entropy"] for r in rows if r["set"] == "train"} == {str(man["training"]["seed_entropy"])}
    assert {r["seed_entropy"] for r in rows if r["set"] == "eval"} == {"0"}


def test_the_choice_is_the_grid_minimum_recomputed(extended: Path) -> None:
    man = json.loads((extended / "manifest.json").read_text())
    entropy = man["training"]["seed_entropy"]
    sc = paper_scenario(plants.paper(), 1200.0)
    got = {}
    for q in man["grids"]["KF"]["q_scale"]:  # built directly, not through the approach registry
        est = kf_mod.StackedKF(sc, mdl.KFConfig(q_scale=q), mdl.build(sc, mdl.KFConfig(q_scale=q)))
        tr = harness.run_tick(sc, est, np.arange(3), entropy)
        se = metrics.switch_errors(tr)
        got[q] = float(np.abs(se.error).mean())
    tuned = tomllib.loads((extended / "tuned.toml").read_text())
    assert tuned["approach_params"]["KF"]["q_scale"] == min(got, key=got.__getitem__)
    rows = [
        r for r in csv.DictReader((extended / "tuning.csv").open()) if r["stage"] == "noise" and r["set"] == "train"
    ]
    for r in rows:
        assert float(r["mean_abs_switch_error_c"]) == pytest.approx(got[float(r["q_scale"])], rel=1e-5)


def test_tuned_toml_is_accepted_by_an_experiment_file(extended: Path, tmp_path: Path) -> None:
    block = (extended / "tuned.toml").read_text().split("# detector thresholds")[0]
    exp = tmp_path / "e.toml"
    exp.write_text(
        'name = "t"\nruns = 2\nseed = 0\nduration_s = 300.0\napproaches = ["KF"]\n[plant]\npreset = "paper"\n' + block
    )
    (e,) = spec.load(exp)
    q = tomllib.loads(block)["approach_params"]["KF"]["q_scale"]
    assert dict(e.approach("KF").params) == {"q_scale": q, "r_scale": 1.0}


@pytest.mark.parametrize(
    ("flags", "says"),
    [
        (["--q-scales", "0,1"], "--q-scales"),
        (["--r-scales", "a"], "--r-scales"),
        (["--approaches", "MDTS"], "no noise scales"),
        (["--detectors", "consistency"], "not tunable"),
        (["--seed", "3", "--train-seed", "3"], "training and evaluation must differ"),
        (["--max-false-alarms-per-h", "-1"], "max-false-alarms-per-h"),
        (["--duration", "800"], "--duration"),
        (["--objective", "rmse"], "objective"),
    ],
)
def test_bad_flags_exit_2(flags: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tune", "--quiet", "--out", str(tmp_path / "o"), *flags]) == 2
    assert says in _one_error(capsys)


def test_builtin_params_checked() -> None:
    from twinbench.core.errors import TwinbenchError

    with pytest.raises(TwinbenchError, match="takes no factory parameters alpha"):
        approach("KF").with_params((("alpha", 1.0),))
    with pytest.raises(TwinbenchError, match="must be a number > 0"):
        approach("UKF").with_params((("q_scale", 0.0),))
    with pytest.raises(TwinbenchError, match="takes no factory parameters"):
        approach("MDTS").with_params((("q_scale", 2.0),))


def test_a_one_value_grid_is_fixed_not_tuned(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # no detectors: no fault runs, so a run shorter than the fault's start is fine
    argv = ["tune", *SMALL, "--detectors", "none", "--q-scales", "1", "--r-scales", "1", "--objective", "nis"]
    argv += ["--duration", "300"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "KF: q_scale = 1 (fixed), r_scale = 1 (fixed)" in out and "(tuned)" not in out
    assert "not tuned" in (tmp_path / "o" / "tuned.toml").read_text()
    assert "|mean NIS - 1|" in json.loads((tmp_path / "o" / "manifest.json").read_text())["objective"]
