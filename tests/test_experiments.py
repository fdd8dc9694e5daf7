"""twinbench.experiments.spec: experiment files, their sweeps, and one-line errors for bad ones."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from twinbench.core.errors import TwinbenchError
from twinbench.experiments import spec as experiments
from twinbench.system import faults

sys.path.insert(0, str(Path(__file__).parent))
from conftest import experiment_text

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "experiments"
FILES = sorted(BENCH.glob("*.toml"))


def write(tmp_path: Path, text: str, name: str = "exp.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


GOOD = experiment_text(name="t", runs=3, seed=1, duration_s=30.0, approaches=["PT", "MDTS"])


# ---------------------------------------------------------------------------------------------
# the shipped experiment files


def test_there_are_experiment_files():
    assert {p.name for p in FILES} >= {
        "paper_failure.toml",
        "paper_nominal.toml",
        "quantised_sensor.toml",
        "sweep_fault_size.toml",
        "sweep_reliability_limit.toml",
        "sweep_sensor_sigma.toml",
        "water_tank_nominal.toml",
        "three_tank_nominal.toml",
        "water_tank_leak.toml",
        "three_tank_leak.toml",
    }


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_shipped_files_resolve(path):
    exps = experiments.load(path)
    assert exps
    for e in exps:
        assert isinstance(e, experiments.Experiment)
        assert e.runs >= 1 and e.seed >= 0 and e.semantics in ("paper", "linear")
        assert e.approaches and e.name
        assert e.scenario.duration_s > 0


def test_paper_nominal():
    (e,) = experiments.load(BENCH / "paper_nominal.toml")
    assert e.name == "paper-nominal" and e.point == ()
    assert e.approaches == ("PT", "UAPT", "UADT", "MDTS", "KF")
    assert e.detectors == () and e.scenario.faults == ()
    assert e.runs == 100 and e.seed == 0 and e.semantics == "paper"
    assert e.scenario.duration_s == 2500.0 and e.scenario.reliability_limit_c == 0.3
    assert e.scenario.numerical_error is True
    assert e.scenario.plant.name == "paper"
    assert (e.scenario.controller.lower_c, e.scenario.controller.upper_c) == (35.0, 55.0)


@pytest.mark.parametrize("plant", ["water-tank", "three-tank"])
def test_tank_files_are_the_plants_studys_set_up(plant):
    """The shipped tank files run each model as ``reproduce plants`` does: its own duration, limit,
    sensor and band, seed 0; the nominal file 100 runs, the leak file 20 (the study's fault runs)."""
    from twinbench.engines import model_loop
    from twinbench.system import plants

    stem = plant.replace("-", "_")
    (nominal,) = experiments.load(BENCH / f"{stem}_nominal.toml")
    (leak,) = experiments.load(BENCH / f"{stem}_leak.toml")
    study = model_loop.default_scenario(plants.plant_model(plant), "leak")
    for e, runs in ((nominal, 100), (leak, 20)):
        assert isinstance(e.scenario, experiments.ModelSetup) and e.scenario.plant == plant
        assert e.runs == runs and e.seed == 0 and e.semantics == "paper"
        sc = e.scenario.build()
        assert sc.model == study.model and sc.duration_s == study.duration_s
        assert sc.reliability_limit == study.reliability_limit and sc.numerical_error == study.numerical_error
    assert nominal.approaches == ("PT", "UAPT", "UADT", "MDTS", "UADT-L", "MDTS-L", "EKF", "UKF")
    assert nominal.scenario.build().fault is None  # type: ignore[union-attr]
    sc = leak.scenario.build()  # type: ignore[union-attr]
    assert (sc.fault, sc.fault_start_s) == ("leak", study.fault_start_s)
    assert leak.approaches == ("PT", "MDTS", "EKF") and leak.detectors == ("consistency", "nis", "cusum")


def test_paper_failure_is_the_reference_fault():
    (e,) = experiments.load(BENCH / "paper_failure.toml")
    assert e.detectors == ("consistency", "nis")
    assert e.approaches == ("PT", "MDTS", "KF")
    (f,) = e.scenario.faults
    ref = faults.reference_fault()
    assert isinstance(f, faults.InsulationLoss) and f.start_s == 600.0
    assert f.g_box_factor == pytest.approx(ref.g_box_factor, rel=1e-15)
    assert f.c_heater_factor == pytest.approx(ref.c_heater_factor, rel=1e-15)


def test_quantised_sensor():
    (e,) = experiments.load(BENCH / "quantised_sensor.toml")
    s = e.scenario.sensor
    assert (s.half_width_c, s.n_sensors, s.quantisation_c) == (0.5, 2, 0.0625)


@pytest.mark.parametrize(
    "stem, key, grid, get",
    [
        (
            "sweep_fault_size",
            "faults.0.g_box_factor",
            [1.1, 1.25, 1.5, 2.0, 4.0],
            lambda e: e.scenario.faults[0].g_box_factor,
        ),
        (
            "sweep_reliability_limit",
            "mdts.reliability_limit_c",
            [0.1, 0.2, 0.3, 0.5, 1.0],
            lambda e: e.scenario.reliability_limit_c,
        ),
        ("sweep_sensor_sigma", "sensor.half_width_c", [0.25, 0.5, 1.0, 2.0], lambda e: e.scenario.sensor.half_width_c),
    ],
)
def test_sweeps_expand_to_their_grid(stem, key, grid, get):
    exps = experiments.load(BENCH / f"{stem}.toml")
    assert len(exps) == len(grid)
    assert [e.point for e in exps] == [((key, v),) for v in grid]
    assert [get(e) for e in exps] == grid
    # everything else is the same at every point
    assert len({(e.name, e.approaches, e.detectors, e.runs, e.seed) for e in exps}) == 1


def test_two_key_sweep_is_a_product(tmp_path):
    path = write(
        tmp_path,
        GOOD
        + """
[sweep]
"mdts.reliability_limit_c" = [0.2, 0.4]
"sensor.n_sensors" = [1, 2, 4]
""",
    )
    exps = experiments.load(path)
    assert len(exps) == 6
    got = [(e.scenario.reliability_limit_c, e.scenario.sensor.n_sensors) for e in exps]
    assert got == [(0.2, 1), (0.2, 2), (0.2, 4), (0.4, 1), (0.4, 2), (0.4, 4)]
    assert all(isinstance(e.scenario.sensor.n_sensors, int) for e in exps)
    assert exps[0].point == (("mdts.reliability_limit_c", 0.2), ("sensor.n_sensors", 1.0))


def test_defaults_and_overrides(tmp_path):
    (e,) = experiments.load(write(tmp_path, 'name = "d"\napproaches = ["pt"]\n'))
    assert e.approaches == ("PT",)  # case-insensitive
    assert (e.runs, e.seed, e.semantics, e.description) == (100, 0, "paper", "")
    assert e.scenario.duration_s == 2500.0  # the preset's
    (o,) = experiments.with_overrides([e], 2, 9)
    assert (o.runs, o.seed) == (2, 9)
    (same,) = experiments.with_overrides([e], None, None)
    assert same == e


def test_linear_semantics_maps_the_twins(tmp_path):
    (e,) = experiments.load(
        write(tmp_path, GOOD.replace('["PT", "MDTS"]', '["PT", "UADT", "MDTS"]') + 'semantics = "linear"\n')
    )
    assert e.approaches == ("PT", "UADT-L", "MDTS-L")
    assert e.scenario.numerical_error is False


def test_plant_overrides(tmp_path):
    (e,) = experiments.load(
        write(
            tmp_path,
            GOOD
            + """
[plant]
preset = "paper"
t_room_c = 19.5
[plant.truth]
g_box_w_per_k = 0.8
""",
        )
    )
    assert e.scenario.plant.truth.g_box_w_per_k == 0.8
    assert e.scenario.plant.truth.c_air_j_per_k == 20.0  # the rest from the preset
    assert e.scenario.plant.t_room_c == 19.5


# ---------------------------------------------------------------------------------------------
# bad experiment files: one line naming the file and the key path

BAD: dict[str, tuple[str, tuple[str, ...]]] = {
    "unknown-top-key": (GOOD + "bogus = 1\n", ("bogus", "unknown key")),
    "unknown-sensor-key": (GOOD + "[sensor]\ncolour = 1\n", ("sensor.colour", "unknown key")),
    "runs-wrong-type": (GOOD.replace("runs = 3", 'runs = "ten"'), ("runs", "whole number")),
    "runs-float": (GOOD.replace("runs = 3", "runs = 1.5"), ("runs",)),
    "runs-zero": (GOOD.replace("runs = 3", "runs = 0"), ("runs", ">= 1")),
    "runs-bool": (GOOD.replace("runs = 3", "runs = true"), ("runs",)),
    "seed-negative": (GOOD.replace("seed = 1", "seed = -1"), ("seed", ">= 0")),
    "duration-string": (GOOD.replace("duration_s = 30.0", 'duration_s = "long"'), ("duration_s",)),
    "duration-zero": (GOOD.replace("duration_s = 30.0", "duration_s = 0.0"), ("duration_s",)),
    "missing-name": (GOOD.replace('name = "t"\n', ""), ("name", "missing")),
    "missing-approaches": (GOOD.replace('approaches = ["PT", "MDTS"]\n', ""), ("approaches", "missing")),
    "unknown-approach": (GOOD.replace('["PT", "MDTS"]', '["PT", "XYZ"]'), ("approaches[1]", "XYZ")),
    "approach-twice": (GOOD.replace('["PT", "MDTS"]', '["PT", "pt"]'), ("approaches[1]", "twice")),
    "approaches-empty": (GOOD.replace('["PT", "MDTS"]', "[]"), ("approaches",)),
    "unknown-detector": (GOOD + 'detectors = ["nope"]\n', ("detectors[0]", "nope")),
    "detectors-only-pt": (
        GOOD.replace('["PT", "MDTS"]', '["PT"]') + 'detectors = ["consistency"]\n',
        ("detectors", "model"),
    ),
    "unknown-fault-kind": (GOOD + '[[faults]]\nkind = "meteor"\nstart_s = 1.0\n', ("faults[0].kind", "meteor")),
    "fault-no-kind": (GOOD + "[[faults]]\nstart_s = 1.0\n", ("faults[0].kind",)),
    "fault-missing-key": (
        GOOD + '[[faults]]\nkind = "insulation_loss"\nstart_s = 600.0\n',
        ("faults[0].g_box_factor", "missing"),
    ),
    "fault-unknown-key": (
        GOOD + '[[faults]]\nkind = "sensor_bias"\nstart_s = 6.0\nbias_c = 1.0\ncolour = 2\n',
        ("faults[0].colour", "unknown key"),
    ),
    "fault-bad-value": (
        GOOD + '[[faults]]\nkind = "lid_open"\nstart_s = 6.0\nend_s = 3.0\ng_box_factor = 2.0\n',
        ("faults[0]", "end_s"),
    ),
    "fault-wrong-type": (GOOD + '[[faults]]\nkind = "stuck_sensor"\nstart_s = "soon"\n', ("faults[0].start_s",)),
    "confidence-out-of-range": (GOOD + "[controller]\nconfidence = 1.5\n", ("controller", "confidence")),
    "half-width-negative": (GOOD + "[sensor]\nhalf_width_c = -1.0\n", ("sensor", "half_width_c")),
    "n-sensors-float": (GOOD + "[sensor]\nn_sensors = 2.5\n", ("sensor.n_sensors",)),
    "mdts-unknown-key": (GOOD + "[mdts]\nlimit = 0.3\n", ("mdts.limit", "unknown key")),
    "mdts-limit-zero": (GOOD + "[mdts]\nreliability_limit_c = 0.0\n", ("reliability_limit_c",)),
    "unknown-preset": (GOOD + '[plant]\npreset = "mars"\n', ("plant.preset", "mars")),
    "unknown-plant-key": (GOOD + '[plant]\ncolour = "red"\n', ("plant.colour", "unknown key")),
    "plant-truth-negative": (GOOD + "[plant.truth]\ng_box_w_per_k = -0.74\n", ("plant.truth", "g_box_w_per_k")),
    "semantics-quantum": (GOOD + 'semantics = "quantum"\n', ("semantics", "quantum")),
    "sweep-not-sweepable": (GOOD + '[sweep]\n"runs" = [1, 2]\n', ("sweep.runs", "not sweepable")),
    "sweep-empty": (
        GOOD + '[sweep]\n"mdts.reliability_limit_c" = []\n',
        ("sweep.mdts.reliability_limit_c", "non-empty"),
    ),
    "sweep-not-a-list": (GOOD + '[sweep]\n"duration_s" = 30.0\n', ("sweep.duration_s",)),
    "sweep-string-value": (GOOD + '[sweep]\n"duration_s" = [30.0, "x"]\n', ("sweep.duration_s[1]",)),
    "sweep-fault-without-faults": (
        GOOD + '[sweep]\n"faults.0.start_s" = [1.0]\n',
        ("sweep.faults.0.start_s", "faults"),
    ),
    "sweep-bad-point": (GOOD + '[sweep]\n"mdts.reliability_limit_c" = [0.3, -1.0]\n', ("reliability_limit_c",)),
    "invalid-toml": ('name = "t"\napproaches = ["PT"\n', ("not valid TOML",)),
    "not-utf8": (None, ("not valid TOML",)),  # written as bytes below
}


def bad_file(tmp_path: Path, case: str) -> Path:
    text, _ = BAD[case]
    path = tmp_path / f"{case}.toml"
    if text is None:
        path.write_bytes(b'name = "\xff\xfe"\n')
    else:
        path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_file_one_line_naming_file_and_key(tmp_path, case):
    path = bad_file(tmp_path, case)
    with pytest.raises(TwinbenchError) as info:
        experiments.load(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(path) in msg, msg
    for needle in BAD[case][1]:
        assert needle in msg, (needle, msg)


def test_missing_file(tmp_path):
    path = tmp_path / "absent.toml"
    with pytest.raises(TwinbenchError) as info:
        experiments.load(path)
    msg = str(info.value)
    assert str(path) in msg and "no such experiment file" in msg and "\n" not in msg


def test_sweep_n_sensors_must_be_whole(tmp_path):
    path = write(tmp_path, GOOD + '[sweep]\n"sensor.n_sensors" = [2.5]\n')
    with pytest.raises(TwinbenchError):
        experiments.load(path)


# ---------------------------------------------------------------------------------------------
# through the command line: exit 2, one line, no traceback, nothing written


CLI_CASES = ("fault-missing-key", "invalid-toml", "missing")


@pytest.fixture(scope="module")
def cli_runs(tmp_path_factory):  # type: ignore[no-untyped-def]
    """case -> (folder, path, CompletedProcess) of ``twinbench run FILE`` for every CLI_CASES
    case, started at once (interpreter start-up dominates, as test_cli's bad_runs), then collected."""
    procs = {}
    for case in CLI_CASES:
        tmp_path = tmp_path_factory.mktemp(case)
        path = tmp_path / "absent.toml" if case == "missing" else bad_file(tmp_path, case)
        args = [sys.executable, "-m", "twinbench", "run", str(path), "--out", str(tmp_path / "out"), "--quiet"]
        p = subprocess.Popen(
            args, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True
        )
        procs[case] = (tmp_path, path, p, args)
    done = {}
    for case, (tmp_path, path, p, args) in procs.items():
        out, err = p.communicate(timeout=120)
        done[case] = (tmp_path, path, subprocess.CompletedProcess(args, p.returncode, out, err))
    return done


@pytest.mark.parametrize("case", CLI_CASES)
def test_bad_file_via_cli(cli_runs, case):  # type: ignore[no-untyped-def]
    tmp_path, path, proc = cli_runs[case]
    out = tmp_path / "out"
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(path) in lines[0], proc.stderr
    assert proc.stdout == ""
    assert not out.exists()
    assert not (tmp_path / "results").exists()


def test_two_sensor_bias_faults_rejected_at_load(tmp_path):
    path = write(
        tmp_path,
        GOOD + '[[faults]]\nkind = "sensor_bias"\nstart_s = 3.0\nbias_c = 1.0\n'
        '[[faults]]\nkind = "sensor_bias"\nstart_s = 6.0\nbias_c = 1.0\n',
    )
    with pytest.raises(TwinbenchError) as info:
        experiments.load(path)
    assert str(path) in str(info.value) and "faults" in str(info.value)
