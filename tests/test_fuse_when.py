"""``[mdts] fuse_when``: MDTS fusing every reading (the authors' code) or only consistent pairs
(the paper's text, Secs. 4.2 and 4.3.2), on the incubator's lock-step kernel, a plant model's
compiled and numpy loops and the DTS200's several outputs; the file key and the ``--fuse-when``
flag."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.core import arith
from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness, model_loop
from twinbench.engines.model_scenario import default_scenario
from twinbench.estimators.approaches import approach
from twinbench.experiments import spec
from twinbench.system import plants, tanks
from twinbench.system.faults import reference_fault
from twinbench.system.scenario import Scenario, paper_scenario

sys.path.insert(0, str(Path(__file__).parent))
from conftest import experiment_text

pytestmark = pytest.mark.usefixtures("one_numba_thread")


def test_the_gate_is_the_papers_consistency_above_r() -> None:
    # [1.8, 2.2] and [2.8, 3.2] (K = 2): disjoint, degree 0
    assert not arith.mdts_may_fuse(2.0, 0.1, 3.0, 0.1, True)
    assert arith.mdts_may_fuse(2.0, 0.1, 3.0, 0.1, False)  # the authors' code: always
    # [1.8, 2.2] and [2.1, 2.5]: overlap 0.1 of the union 0.7, degree 1/7 > R = 0.05
    assert arith.mdts_may_fuse(2.0, 0.1, 2.3, 0.1, True)
    # overlap 0.02 of the union 0.78: 0.0256 <= 0.05
    assert not arith.mdts_may_fuse(2.0, 0.1, 2.38, 0.1, True)
    got = arith.mdts_may_fuse_arrays(np.array([2.0, 2.0, 2.0]), 0.1, np.array([3.0, 2.3, 2.38]), 0.1, True)
    assert got.tolist() == [False, True, False]
    assert arith.mdts_may_fuse_arrays(np.zeros(3), 0.1, np.ones(3), 0.1, False).tolist() == [True] * 3


def _gate_holds(tr: harness.Trace, one_output: bool = True) -> tuple[int, int]:
    """Check the rule on a trace of MDTS without a detector: a tick's reading and twin are fused
    (finite fused σ) exactly where they are consistent; elsewhere MDTS perceives the twin and (one
    output: a trace's syncs count every output's resets) no reset happens in the interval the tick
    starts. Returns (fused ticks, unfused ticks)."""
    sr = float(np.nanmax(tr.sigma_reading))
    ok = arith.consistency_arrays(tr.reading, sr, tr.model_t, tr.sigma_model, arith.CONSISTENCY_K) > arith.CONSISTENCY_R
    fused = np.isfinite(tr.sigma_fused)
    assert np.array_equal(fused, ok)
    assert np.array_equal(tr.perceived_t[~fused], tr.model_t[~fused])
    assert np.array_equal(tr.perceived_sigma[~fused], tr.sigma_model[~fused])
    assert not one_output or not np.asarray(tr.syncs)[~fused].any()
    return int(fused.sum()), int((~fused).sum())


@pytest.fixture(scope="module")
def failure() -> Scenario:
    """The paper's failure (G_box 0.74 -> 6 at 600 s), 900 s."""
    sc = paper_scenario(plants.paper(), 900.0)
    return dataclasses.replace(sc, faults=(reference_fault(),))


def test_incubator_mdts_fuses_only_consistent_pairs(failure: Scenario) -> None:
    runs = np.arange(3)
    checked = harness.run_paper(dataclasses.replace(failure, fuse_when="consistent"), approach("MDTS"), runs, 4)
    n_fused, n_not = _gate_holds(checked)
    assert n_fused > 0 and n_not > 0  # both sides of the gate are exercised
    always = harness.run_paper(failure, approach("MDTS"), runs, 4)
    assert np.isfinite(always.sigma_fused).all()  # the authors' code fuses at every tick
    assert np.asarray(checked.syncs).sum() < np.asarray(always.syncs).sum()


def test_a_plant_models_compiled_and_numpy_loops_agree_on_the_gate() -> None:
    sc = dataclasses.replace(default_scenario(tanks.water_tank(), "clogged-drain"), duration_s=60.0, fault_start_s=30.0)
    sc = dataclasses.replace(sc, fuse_when="consistent")
    a = approach("MDTS")
    runs = np.arange(5)
    fast = model_loop.run_model(sc, a.name, a.code, None, runs, 2, None, True)
    ref = model_loop.run_model(sc, a.name, a.code, None, runs, 2, None, True, stepwise=True)
    for f in ("command", "syncs", "alarm_tick", "reading", "true_t"):
        assert np.array_equal(np.asarray(getattr(fast, f)), np.asarray(getattr(ref, f)), equal_nan=True), f
    assert np.array_equal(np.isfinite(fast.sigma_fused), np.isfinite(ref.sigma_fused))
    np.testing.assert_allclose(fast.perceived_t, ref.perceived_t, rtol=1e-12)
    n_fused, n_not = _gate_holds(fast)
    assert n_fused > 0 and n_not > 0


def test_each_output_of_the_dts200_is_gated_on_its_own() -> None:
    m = tanks.dts200()
    sc = dataclasses.replace(default_scenario(m), duration_s=120.0, fuse_when="consistent")
    a = approach("MDTS")
    tr = model_loop.run_model(sc, a.name, a.code, None, np.arange(3), 1, None, True)
    seen = [_gate_holds(t, one_output=False) for t in (tr, *tr.channels)]
    assert len(seen) == 2 and all(f > 0 for f, _ in seen)


def _file(tmp_path, **mdts: object) -> str:
    text = experiment_text(name="f", runs=2, seed=1, duration_s=60.0, approaches=["PT", "MDTS"])
    if mdts:
        text += experiment_text(mdts=mdts)
    path = tmp_path / "f.toml"
    path.write_text(text, encoding="utf-8")
    return str(path)


def test_the_file_key_reaches_the_scenario(tmp_path) -> None:
    (e,) = spec.load(_file(tmp_path, fuse_when="consistent"))
    assert isinstance(e.scenario, Scenario) and e.scenario.fuse_when == "consistent"
    (e,) = spec.load(_file(tmp_path))
    assert e.scenario.fuse_when == "always"  # type: ignore[union-attr]
    text = experiment_text(name="t", runs=2, duration_s=20.0, approaches=["MDTS"])
    text += experiment_text(plant={"model": "water-tank"}, mdts={"fuse_when": "consistent"})
    (tmp_path / "t.toml").write_text(text, encoding="utf-8")
    (e,) = spec.load(tmp_path / "t.toml")
    assert isinstance(e.scenario, spec.ModelSetup) and e.scenario.build().fuse_when == "consistent"


@pytest.mark.parametrize(
    "mdts,approaches,text",
    [
        ({"fuse_when": "sometimes"}, None, "mdts.fuse_when: expected one of always, consistent, got 'sometimes'"),
        ({"fuse_when": 1}, None, "mdts.fuse_when"),
        ({"fuse_when": "consistent"}, ["MDTS", "MDTS-L"], "MDTS-L is listed"),
        ({"fuse_when": "consistent"}, ["PT", "UADT"], "no listed approach is MDTS"),
    ],
)
def test_bad_fuse_when_is_one_line_naming_the_key(tmp_path, capsys, mdts, approaches, text) -> None:
    path = _file(tmp_path, **mdts)
    if approaches is not None:
        body = (tmp_path / "f.toml").read_text(encoding="utf-8").replace('["PT", "MDTS"]', json.dumps(approaches))
        (tmp_path / "f.toml").write_text(body, encoding="utf-8")
    with pytest.raises(TwinbenchError, match="fuse_when"):
        spec.load(path)
    assert cli.main(["run", path, "--out", str(tmp_path / "r"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and text in err[0] and not (tmp_path / "r").exists()


def test_the_flag_overrides_the_file(tmp_path, capsys) -> None:
    path = _file(tmp_path)
    out = {}
    for when in ("always", "consistent"):
        folder = tmp_path / when
        assert cli.main(["run", path, "--fuse-when", when, "--out", str(folder), "--quiet"]) == 0
        out[when] = (folder / "runs.csv").read_text(encoding="utf-8")
    assert out["always"] != out["consistent"]
    # PT does not fuse: its rows are the same under both
    pt = {w: [r for r in t.splitlines() if r.startswith("PT,")] for w, t in out.items()}
    assert pt["always"] == pt["consistent"] and pt["always"]
    (e,) = spec.load(path)
    with pytest.raises(TwinbenchError, match="--fuse-when"):
        spec.with_overrides([dataclasses.replace(e, approaches=("PT",))], None, None, "consistent")
    capsys.readouterr()
