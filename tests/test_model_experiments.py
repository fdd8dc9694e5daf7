"""Experiment files on a plant model (``[plant] model = NAME``): resolution, overrides, one-line
errors, and results equal to :func:`twinbench.engines.model_loop.run` on the same scenario and seed."""

from __future__ import annotations

import contextlib
import csv
import io
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.core.errors import TwinbenchError
from twinbench.detectors import base as detectors
from twinbench.engines import model_loop
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import approach
from twinbench.experiments import backends, runner
from twinbench.experiments import spec as experiments
from twinbench.output import results
from twinbench.system.faults import SensorBias

sys.path.insert(0, str(Path(__file__).parent))
from conftest import experiment_text
from test_experiments import write

SMALL = experiment_text(
    name="tank-small", runs=3, seed=7, duration_s=40.0, approaches=["PT", "MDTS", "EKF"], detectors=["nis"]
) + experiment_text(plant={"model": "three-tank"}, faults=[{"kind": "leak", "start_s": 20.0}])


pytestmark = pytest.mark.usefixtures("one_numba_thread")


def test_a_model_file_resolves_to_the_model_defaults(tmp_path):
    (e,) = experiments.load(write(tmp_path, 'name = "t"\napproaches = ["MDTS"]\n[plant]\nmodel = "water-tank"\n'))
    s = e.scenario
    assert isinstance(s, experiments.ModelSetup)
    sc = s.build()
    ref = model_loop.default_scenario(sc.model)
    assert sc.duration_s == ref.duration_s == 100.0 and sc.reliability_limit == ref.reliability_limit
    assert sc.fault is None and sc.sensor_faults == () and sc.numerical_error is True
    assert sc.model.parameters == ref.model.parameters and sc.model.sensor == ref.model.sensor
    assert (sc.model.lower, sc.model.upper, sc.model.confidence) == (1.0, 2.0, 0.95)
    assert s.unit == "m" and s.n_steps == sc.n_steps and s.n_ticks == sc.n_ticks
    assert pickle.loads(pickle.dumps(e)) == e  # tasks travel to process pools and dask workers


def test_overrides_by_the_models_names(tmp_path):
    text = """\
    name = "t"
    approaches = ["PT", "UADT"]
    duration_s = 700.0
    semantics = "linear"
    [plant]
    model = "three-tank"
    solver_step_s = 0.002
    [plant.truth]
    a12 = 0.45
    [plant.twin]
    pump_m3_per_s = 1.0e-4
    [plant.twin_sigma]
    a3 = 0.02
    [plant.truth_initial]
    h2 = 0.3
    [plant.twin_initial]
    h1 = 0.41
    [plant.twin_initial_sigma]
    h3 = 0.01
    [sensor]
    half_width_c = 0.004
    [controller]
    upper_c = 0.52
    confidence = 0.9
    [mdts]
    reliability_limit_c = 0.006
    [[faults]]
    kind = "clogged-pipe"
    [[faults]]
    kind = "sensor_bias"
    start_s = 10.0
    bias_c = 0.01
    """
    (e,) = experiments.load(write(tmp_path, text))
    assert e.approaches == ("PT", "UADT-L")
    sc = e.scenario.build()  # type: ignore[union-attr]
    m = sc.model
    p = {q.name: q for q in m.parameters}
    assert p["a12"].truth == 0.45 and p["a12"].twin == 0.51  # only the named value changes
    assert p["pump_m3_per_s"].twin == 1.0e-4 and p["a3"].twin_sigma == 0.02
    assert m.truth_x0 == (0.40, 0.3, 0.10) and m.twin_x0 == (0.41, 0.25, 0.10)
    assert m.twin_x0_sigma == (0.002, 0.005, 0.01) and m.solver_step_s == 0.002
    assert m.sensor.half_width_c == 0.004 and m.sensor.n_sensors == 2
    assert (m.lower, m.upper, m.confidence) == (0.40, 0.52, 0.9)
    assert sc.reliability_limit == 0.006 and sc.duration_s == 700.0 and sc.numerical_error is False
    # a plant fault without start_s starts at the model's fault time; the sensor fault is shared
    assert sc.fault == "clogged-pipe" and sc.fault_start_s == m.fault_time_s == 600.0
    assert sc.sensor_faults == (SensorBias(start_s=10.0, bias_c=0.01),)


def test_sweeps_on_a_model(tmp_path):
    text = SMALL + '\n[sweep]\n"faults.0.start_s" = [10.0, 30.0]\n"mdts.reliability_limit_c" = [0.002, 0.004]\n'
    exps = experiments.load(write(tmp_path, text))
    got = [(e.scenario.fault_start_s, e.scenario.reliability_limit_c) for e in exps]  # type: ignore[union-attr]
    assert got == [(10.0, 0.002), (10.0, 0.004), (30.0, 0.002), (30.0, 0.004)]


def _labels(outcomes: list[runner.Outcome]) -> list[tuple[str, str]]:
    return [(o.trace.approach, o.trace.detector) for o in outcomes]


def _reference(sc: model_loop.ModelScenario, o: runner.Outcome, runs: int, seed: int) -> Trace:
    """``model_loop.run`` of the outcome's approach and detector on the scenario: what it must equal."""
    det = None if o.trace.detector == "none" else detectors.detector(o.trace.detector)
    return model_loop.run(sc, approach(o.trace.approach), runs, seed, det)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def test_results_equal_model_loop_run_for_the_same_scenario_and_seed(tmp_path):
    (e,) = experiments.load(write(tmp_path, SMALL))
    sc = e.scenario.build()  # type: ignore[union-attr]
    outcomes = runner.run_experiments([e], block_runs=2)  # blocks of 2 + 1 runs
    labels = _labels(outcomes)
    assert (
        labels
        == backends.configs(e)
        == [
            ("PT", "none"),
            ("MDTS", "none"),
            ("MDTS", "nis"),
            ("EKF", "none"),
            ("EKF", "nis"),
        ]
    )
    for o in outcomes:
        ref = _reference(sc, o, 3, 7)
        for f in ("true_t", "perceived_t", "perceived_sigma", "command", "reading", "syncs", "alarm_tick"):
            assert _same(getattr(o.trace, f), getattr(ref, f)), (o.label, f)
        assert o.trace.fault == ref.fault == "leak" and o.fault_time_s == 20.0
        assert results.switch_errors_csv([o.trace]) == results.switch_errors_csv([ref])
    assert any(o.trace.alarm_tick.max() >= 0 for o in outcomes if o.trace.detector == "nis")


@pytest.fixture(scope="module")
def small_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``twinbench run`` of :data:`SMALL`, once for the module (a test that writes into it copies it)."""
    base = tmp_path_factory.mktemp("small")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli.main(["run", str(write(base, SMALL)), "--out", str(base / "r"), "--quiet"]) == 0
    return base / "r"


def test_run_writes_the_incubators_files_and_columns(small_folder):
    out = small_folder
    assert sorted(p.name for p in out.iterdir()) == [
        "detections.csv",
        "manifest.json",
        "runs.csv",
        "summary.json",
        "switch_errors.csv",
        "trace_run0.csv",
        "uncertainty.csv",
    ]
    head = (out / "runs.csv").read_text(encoding="utf-8").splitlines()[0]
    assert head == ",".join(runner.RUNS_COLUMNS)
    assert (out / "switch_errors.csv").read_text().splitlines()[0] == ",".join(
        results.SWITCH_COLUMNS
    ) + ",detector,actuator"
    det = list(csv.DictReader((out / "detections.csv").open()))
    assert {r["fault"] for r in det} == {"leak"} and {r["fault_time_s"] for r in det} == {"20"}
    import json

    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    d = summary["metrics"]["detection"]["EKF/nis"]
    assert d["runs"] == 3 and d["heater_energy_after_fault_kj_mean"] is None
    manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    resolved = manifest["resolved"][0]["scenario"]
    assert resolved["plant"] == "three-tank" and resolved["unit"] == "m" and resolved["fault"] == "leak"
    assert dict(resolved["truth"])["a12"] == 0.5
    jsonschema = pytest.importorskip("jsonschema")
    from twinbench.output import schemas

    for name in schemas.NAMES:
        jsonschema.validate(json.loads((out / f"{name}.json").read_text(encoding="utf-8")), schemas.load(name))


INCUBATOR_SMALL = experiment_text(name="incubator-small", runs=2, seed=7, duration_s=60.0, approaches=["PT"])


def test_report_and_compare_of_a_tank_folder_speak_its_unit(tmp_path, capsys, small_folder):
    """A tank folder's report and compare tables are in metres of the measured state, not °C of the
    box; a tank folder and an incubator folder are not compared."""
    import shutil

    out = tmp_path / "r"
    shutil.copytree(small_folder, out)
    assert cli.main(["report", str(out)]) == 0
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "**mean |switch error| (m)** (`mean_abs_switch_error_c`)" in text
    assert "## Errors at controller switches" in text and "| σ end (m) |" in text
    assert "true measured state of three-tank" in text
    for word in ("°C", "temperature", "heater"):
        assert word not in text, word
    capsys.readouterr()
    assert cli.main(["compare", str(out), "--format", "latex"]) == 0
    tex = capsys.readouterr().out
    assert "mean $|$switch error$|$ (m)" in tex and "degreeCelsius" not in tex
    inc = tmp_path / "i"
    assert cli.main(["run", str(write(tmp_path, INCUBATOR_SMALL, "inc.toml")), "--out", str(inc), "--quiet"]) == 0
    capsys.readouterr()
    assert cli.main(["compare", str(inc), "--format", "markdown"]) == 0
    assert "**mean |switch error| (°C)**" in capsys.readouterr().out
    assert cli.main(["compare", str(out), str(inc)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "three-tank (m)" in err[0] and "incubator (°C)" in err[0], err


THREE_TANK = '[plant]\nmodel = "three-tank"\n'
"""The start of a model file on the three-tank model: the cases below add what is wrong."""

BAD = [
    ('[plant]\nmodel = "moon-base"\n', "plant.model", "moon-base"),
    ('[plant]\nmodel = "paper"\n[plant.truth]\ng_box = 1.0\n', "plant.truth.g_box", "g_box_w_per_k"),
    ('[plant]\npreset = "three-tank"\n', "plant.preset", "model = 'three-tank'"),
    (THREE_TANK + 'preset = "paper"\n', "plant.preset", "not both"),
    (THREE_TANK + "t_room_c = 20.0\n", "plant.t_room_c", "unknown key"),
    (THREE_TANK + "[plant.truth]\ng_box_w_per_k = 1.0\n", "plant.truth.g_box_w_per_k", "a12"),
    (THREE_TANK + '[plant.twin]\na12 = "big"\n', "plant.twin.a12", "'big'"),
    (THREE_TANK + "[plant.twin_sigma]\na12 = -1.0\n", "plant", "twin_sigma"),
    (THREE_TANK + "[plant.truth_initial]\nh4 = 0.1\n", "plant.truth_initial.h4", "h1, h2, h3"),
    (THREE_TANK + "[controller]\nlower_c = 0.6\n", "controller", "lower_c=0.6"),
    (THREE_TANK + "[mdts]\nreliability_limit_c = 0.0\n", "mdts.reliability_limit_c", "0.0"),
    (THREE_TANK + '[[faults]]\nkind = "insulation_loss"\nstart_s = 5.0\n', "faults[0].kind", "leak"),
    (THREE_TANK + '[[faults]]\nkind = "leak"\nfactor = 2.0\n', "faults[0].factor", "unknown"),
    (THREE_TANK + '[[faults]]\nkind = "leak"\nstart_s = 90.0\n', "faults[0].start_s", "90 is not inside"),
    (
        THREE_TANK + '[[faults]]\nkind = "leak"\nstart_s = 10.0\n[[faults]]\nkind = "pump-loss"\n',
        "faults[1].kind",
        "one of its faults",
    ),
    (THREE_TANK + "[triggers]\nikf_delta_c = 0.1\n", "triggers", "three-tank"),
    ("duration_s = -1.0\n" + THREE_TANK, "duration_s", "-1.0"),
]


@pytest.mark.parametrize("body, key, value", BAD, ids=[b[1] + "-" + str(i) for i, b in enumerate(BAD)])
def test_bad_model_file_is_one_line_naming_file_key_value(tmp_path, body, key, value):
    head = 'name = "t"\napproaches = ["MDTS"]\n' + ("" if "duration_s" in body else "duration_s = 60.0\n")
    path = write(tmp_path, head + body)
    with pytest.raises(TwinbenchError) as info:
        experiments.load(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg and key in msg and value in msg, msg


def test_an_incubator_only_approach_says_so_in_one_line(tmp_path, capsys):
    path = write(tmp_path, 'name = "t"\napproaches = ["PT", "KF"]\n[plant]\nmodel = "water-tank"\n')
    assert cli.main(["run", str(path), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "approaches[1]" in err[0]
    assert "KF does not apply to plant water-tank" in err[0] and not (tmp_path / "r").exists()


def test_a_plug_in_plant_by_module_factory(tmp_path, cup_plugin):
    text = experiment_text(
        name="cup", runs=2, seed=3, duration_s=60.0, approaches=["UAPT", "MDTS-L"], detectors=["cusum"]
    ) + experiment_text(
        plant={"model": "mycup:cup", "truth": {"heat_k_per_s": 1.2}}, faults=[{"kind": "draught", "start_s": 30.0}]
    )
    (e,) = experiments.load(write(tmp_path, text))
    sc = e.scenario.build()  # type: ignore[union-attr]
    assert sc.model.name == "cup" and sc.model.truth_params()[1] == 1.2 and sc.fault == "draught"
    outcomes = runner.run_experiments([e])
    assert _labels(outcomes) == [
        ("UAPT", "none"),
        ("MDTS-L", "none"),
        ("MDTS-L", "cusum"),
    ]
    for o in outcomes:
        ref = _reference(sc, o, 2, 3)
        assert _same(o.trace.perceived_t, ref.perceived_t) and _same(o.trace.alarm_tick, ref.alarm_tick)
    bad = write(tmp_path, text.replace('kind = "draught"', 'kind = "leak"'), "bad.toml")
    with pytest.raises(TwinbenchError, match=r"faults\[0\]\.kind.*no fault 'leak'.*draught"):
        experiments.load(bad)


def test_mdts_l_on_a_plant_model_takes_the_files_reliability_limit(tmp_path):
    """``[mdts] reliability_limit_c`` reaches MDTS-L on a plant model (its one home is the run's
    limit; the estimator built from the model reads the same): a tiny limit resets at every tick,
    a huge one never, the model's own limit somewhere between."""
    syncs = {}
    for limit in (1e-4, 0.012, 1.0):
        text = (
            f'name = "t"\nruns = 2\nseed = 3\nduration_s = 20.0\napproaches = ["MDTS-L"]\n'
            f'[plant]\nmodel = "water-tank"\n[mdts]\nreliability_limit_c = {limit!r}\n'
        )
        (e,) = experiments.load(write(tmp_path, text, f"l{limit}.toml"))
        assert isinstance(e.scenario, experiments.ModelSetup)
        sc = e.scenario.build()
        assert e.scenario.model().reliability_limit == sc.reliability_limit == sc.model.reliability_limit == limit
        est = approach("MDTS-L").make_model_estimator(sc.model)
        assert est.reliability_limit == limit  # type: ignore[attr-defined]
        tr = model_loop.run(sc, approach("MDTS-L"), 2, 3)
        syncs[limit] = int(np.asarray(tr.syncs).sum())
    ticks = 2 * (model_loop.ModelScenario(sc.model, 20.0, 1.0).n_ticks - 1)
    assert syncs[1e-4] >= ticks - 2 and syncs[1.0] == 0
    assert 0 < syncs[0.012] < syncs[1e-4]


def test_a_scenario_s_limit_is_its_models_limit():
    """``dataclasses.replace`` of a scenario's limit (the plants study's trade-off front does it)
    carries the model's limit along."""
    import dataclasses

    from twinbench.system import plants

    sc = model_loop.default_scenario(plants.plant_model("three-tank"))
    half = dataclasses.replace(sc, reliability_limit=sc.reliability_limit / 2)
    assert half.model.reliability_limit == half.reliability_limit == sc.reliability_limit / 2
    assert sc.model.reliability_limit == sc.reliability_limit
