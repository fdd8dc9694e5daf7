"""Plug-ins: registries, entry points, "module:factory" strings, the shipped example, bad plug-ins.

The example package (``examples/custom_estimator``) is made visible without network or a build:
its folder goes on ``sys.path`` and a ``.dist-info`` folder with its ``entry_points.txt`` (read
from the example's own ``pyproject.toml``) goes on ``sys.path`` in ``tmp_path``, which is what
``importlib.metadata`` reads for an installed distribution. One test also installs the example
with pip (``--no-deps --no-build-isolation --target``), offline.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib
import re
import subprocess
import sys
import textwrap
import tomllib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.core import registry
from twinbench.core.errors import TwinbenchError
from twinbench.detectors import base as detectors
from twinbench.detectors.base import DetectorSignals
from twinbench.engines import harness
from twinbench.estimators import approaches
from twinbench.studies import replay
from twinbench.system import plants

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "custom_estimator"
LID = ROOT.parent / "shared" / "data" / "incubator" / "20210122_lid_opening_kalman"


def _dist_info(site: Path, name: str, groups: dict[str, dict[str, str]]) -> None:
    """A minimal installed distribution ``name`` 0.1.0 in ``site`` with these entry points."""
    info = site / f"{name.replace('-', '_')}-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1.0\n", encoding="utf-8")
    lines = []
    for group, eps in groups.items():
        lines.append(f"[{group}]")
        lines += [f"{k} = {v}" for k, v in eps.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")


@pytest.fixture
def fresh_registries() -> Iterator[None]:
    """Registries rescanned before and after the test (their entry-point memo, see registry)."""
    registry.refresh_all()
    importlib.invalidate_caches()
    yield
    registry.refresh_all()


@pytest.fixture
def example(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_registries: None) -> Path:
    """The example package importable and its entry points visible; returns the site folder."""
    project = tomllib.loads((EXAMPLE / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    site = tmp_path / "site"
    _dist_info(site, project["name"], project["entry-points"])
    monkeypatch.syspath_prepend(str(EXAMPLE))
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    return site


def _one_line_error(capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and "Traceback" not in err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def _small_experiment(tmp_path: Path, approaches_: list[str], detectors_: list[str], name: str = "small") -> Path:
    """The example's experiment shortened to 660 s (fault at 600 s), 3 runs, these names."""
    text = (EXAMPLE / "experiment.toml").read_text(encoding="utf-8")
    text = text.replace("duration_s = 1200.0", "duration_s = 660.0").replace("runs = 20", "runs = 3")
    text = text.replace('approaches = ["MDTS", "KF", "EWMA"]', f"approaches = {approaches_!r}".replace("'", '"'))
    text = text.replace('detectors = ["nis", "residual"]', f"detectors = {detectors_!r}".replace("'", '"'))
    path = tmp_path / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _paper_argv(approaches_: str, out: Path, *more: str, runs: int = 2) -> list[str]:
    """``twinbench reproduce paper`` of 30 s with these approaches, quiet."""
    size = ["--runs", str(runs), "--duration", "30", "--out", str(out), "--quiet"]
    return ["reproduce", "paper", "--approaches", approaches_, *more, *size]


def _runs_labels(folder: Path) -> set[str]:
    with open(folder / "runs.csv", encoding="utf-8") as f:
        return {r["approach"] + ("" if r["detector"] == "none" else "/" + r["detector"]) for r in csv.DictReader(f)}


# --- the registries -------------------------------------------------------------------------------


def test_builtins_answer_without_plugins(fresh_registries: None) -> None:
    assert approaches.approach("kf") is approaches.APPROACHES["KF"]
    assert approaches.REGISTRY.entry("MDTS").origin == registry.BUILT_IN
    assert detectors.detector("nis") == detectors.nis()
    assert plants.preset("paper") == plants.paper()
    assert set(detectors.DETECTORS) <= set(detectors.REGISTRY.names())


def test_unknown_name_lists_the_known_ones(fresh_registries: None) -> None:
    with pytest.raises(TwinbenchError, match=r"unknown detector 'nope' \(known: consistency, .*module:factory"):
        detectors.detector("nope")


def test_builtin_detector_step_is_the_compiled_rule() -> None:
    det = detectors.nis(gate=1.0, n_consecutive=2)
    state = det.init(2)
    seen = []
    for k, y in enumerate([1.5, 1.5, 0.0]):
        sig = DetectorSignals(k, 3.0 * k, np.array([y, 0.0]), 0.2, np.zeros(2), np.full(2, 0.1), np.ones(2))
        state, alarm = det.step(state, sig)
        seen.append(alarm.tolist())
    assert seen == [[False, False], [True, False], [False, False]]


def test_a_new_builtin_detector_needs_no_other_list(monkeypatch: pytest.MonkeyPatch) -> None:
    """Adding to DETECTORS (and its description) is enough: replay's defaults and settings follow."""
    monkeypatch.setitem(detectors.DETECTORS, "nis-5", lambda: detectors.nis(n_consecutive=5, name="nis-5"))
    monkeypatch.setitem(detectors.DETECTOR_DESCRIPTIONS, "nis-5", "NIS above the 0.99 gate for 5 ticks")
    settings = replay.default_settings(("MDTS", "KF"))
    assert settings[("KF", "nis-5")].threshold_name == "gate"
    assert settings[("MDTS", "nis-5")].detector.n_consecutive == 5
    assert "nis-5" in detectors.REGISTRY.names()


# --- the example through entry points ---------------------------------------------------------------


def test_list_shows_the_example_beside_the_builtins(example: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    ewma = [line for line in out.splitlines() if line.strip().startswith("EWMA ")]
    assert len(ewma) == 1 and "[plug-in: entry point EWMA = custom_estimator.ewma:make_ewma" in ewma[0]
    assert "twinbench-custom-estimator 0.1.0" in ewma[0]
    assert "exponential smoothing" in ewma[0]
    residual = [line for line in out.splitlines() if line.strip().startswith("residual ")]
    assert len(residual) == 1 and "[plug-in: entry point residual" in residual[0]
    kf = [line for line in out.splitlines() if line.strip().startswith("KF ")]
    assert len(kf) == 1 and "plug-in" not in kf[0]


def test_example_experiment_runs_and_compares(
    example: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    exp = _small_experiment(tmp_path, ["MDTS", "KF", "EWMA"], ["nis", "residual"])
    out = tmp_path / "out"
    assert cli.main(["run", str(exp), "--out", str(out), "--quiet"]) == 0
    labels = _runs_labels(out)
    assert labels == {"MDTS", "MDTS/nis", "KF", "KF/nis", "KF/residual", "EWMA", "EWMA/nis", "EWMA/residual"}
    with open(out / "detections.csv", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if r["detector"] == "residual"]
    assert {r["approach"] for r in rows} == {"KF", "EWMA"}
    assert all(r["alarm_time_s"] != "" for r in rows if r["approach"] == "KF")  # the reference fault is caught
    capsys.readouterr()
    assert cli.main(["compare", str(out), "--reference", "MDTS"]) == 0
    table = capsys.readouterr().out
    assert "EWMA" in table and "EWMA/residual" in table


def test_example_estimator_sigma_is_its_steady_state_noise(example: Path) -> None:
    """(E2) of the example: Var(x) = σ_y² α / (2 − α) for white readings of a constant T."""
    from custom_estimator.ewma import EWMA  # type: ignore[import-not-found]

    est = EWMA(alpha=0.3, sigma_reading_c=0.2)
    rng = np.random.default_rng(0)
    state = est.init(20_000)
    for k in range(60):
        y = 25.0 + rng.normal(0.0, 0.2, 20_000)
        state, e = est.step(state, y, None, 3.0)  # type: ignore[arg-type]
    assert np.std(e.x - 25.0) == pytest.approx(est.sigma_c, rel=0.03)
    assert est.sigma_c == pytest.approx(0.2 * np.sqrt(0.3 / 1.7))


@pytest.mark.skipif(not LID.is_dir(), reason=f"recorded incubator data not found at {LID}")
def test_example_replays_with_its_detector(example: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "replay"
    argv = [
        "replay",
        str(LID / "lid_opening_experiment_jan_2021.csv"),
        "--events",
        str(LID / "events.csv"),
        "--preset",
        "incubator-2021",
        "--approaches",
        "MDTS,KF,EWMA",
        "--detectors",
        "nis,residual",
        "--out",
        str(out),
        "--quiet",
    ]
    assert cli.main(argv) == 0
    table = capsys.readouterr().out
    pairs = {tuple(line.split()[:2]) for line in table.splitlines()[1:] if line and not line.startswith(("lid", " "))}
    assert {("MDTS", "nis"), ("KF", "nis"), ("KF", "residual"), ("EWMA", "nis"), ("EWMA", "residual")} <= pairs
    assert ("MDTS", "residual") not in pairs
    assert (out / "alarms.csv").read_text(encoding="utf-8").startswith("approach,detector,time_s")


def test_example_installs_with_pip(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_registries: None, capsys: pytest.CaptureFixture[str]
) -> None:
    """The example's pyproject.toml is a real package: pip installs it offline, its entry points load."""
    target = tmp_path / "target"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--target",
            str(target),
            str(EXAMPLE),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    shutil_build = EXAMPLE / "build"
    if shutil_build.exists():  # setuptools' build folder inside the example
        import shutil

        shutil.rmtree(shutil_build)
    for egg in EXAMPLE.glob("*.egg-info"):
        import shutil

        shutil.rmtree(egg)
    monkeypatch.syspath_prepend(str(target))
    importlib.invalidate_caches()
    registry.refresh_all()
    a = approaches.approach("ewma")
    assert a.name == "EWMA" and "twinbench-custom-estimator 0.1.0" in a.origin
    assert cli.main(_paper_argv("KF,EWMA", tmp_path / "paper")) == 0
    assert "EWMA" in capsys.readouterr().out


# --- "module:factory" strings ---------------------------------------------------------------------


def test_module_factory_strings_in_an_experiment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_registries: None
) -> None:
    monkeypatch.syspath_prepend(str(EXAMPLE))  # importable, no entry points
    est, det = "custom_estimator.ewma:make_ewma", "custom_estimator.residual:ResidualDetector"
    exp = _small_experiment(tmp_path, ["KF", est], [det])
    out = tmp_path / "out"
    assert cli.main(["run", str(exp), "--out", str(out), "--quiet"]) == 0
    assert _runs_labels(out) == {"KF", f"KF/{det}", est, f"{est}/{det}"}


def test_module_factory_strings_on_the_command_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_registries: None, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.syspath_prepend(str(EXAMPLE))
    (tmp_path / "hot_preset.py").write_text(
        textwrap.dedent('''
        """A plant-preset plug-in: the paper's incubator in a 30 C room."""
        import dataclasses
        from twinbench.system import plants

        def hot():
            """paper preset, room at 30 C"""
            return dataclasses.replace(plants.paper(), name="hot", t_room_c=30.0)
    '''),
        encoding="utf-8",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert plants.preset("hot_preset:hot").t_room_c == 30.0
    argv = _paper_argv("PT,custom_estimator.ewma:make_ewma", tmp_path / "paper", "--preset", "hot_preset:hot")
    assert cli.main(argv) == 0
    assert "custom_estimator.ewma:make_ewma" in capsys.readouterr().out


def test_plant_preset_entry_point(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_registries: None, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "warm_room.py").write_text(
        textwrap.dedent('''
        import dataclasses
        from twinbench.system import plants

        def warm():
            """the paper's incubator in a 25 C room"""
            return dataclasses.replace(plants.paper(), name="warm", t_room_c=25.0)
    '''),
        encoding="utf-8",
    )
    _dist_info(tmp_path / "site", "warm-room", {"twinbench.plants": {"warm": "warm_room:warm"}})
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    importlib.invalidate_caches()
    assert plants.preset("warm").t_room_c == 25.0
    assert cli.main(["list"]) == 0
    assert (
        "the paper's incubator in a 25 C room  [plug-in: entry point warm = warm_room:warm" in capsys.readouterr().out
    )


def test_plugin_detector_on_the_lockstep_kernel_is_refused(
    monkeypatch: pytest.MonkeyPatch, fresh_registries: None, short_paper_scenario
) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.syspath_prepend(str(EXAMPLE))
    det = detectors.detector("custom_estimator.residual:ResidualDetector")
    with pytest.raises(TwinbenchError, match="plug-in: it runs on per-tick estimators, not on MDTS"):
        harness.run(short_paper_scenario(30.0), approaches.APPROACHES["MDTS"], 1, 0, det)
    tr = harness.run(short_paper_scenario(30.0), approaches.APPROACHES["BKF"], 2, 0, det)
    assert tr.detector == "custom_estimator.residual:ResidualDetector" and tr.alarm_tick.shape == (2,)


def test_plugin_detector_with_only_lockstep_approaches_is_an_experiment_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_registries: None, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.syspath_prepend(str(EXAMPLE))
    exp = _small_experiment(tmp_path, ["PT", "MDTS"], ["custom_estimator.residual:ResidualDetector"])
    assert cli.main(["run", str(exp), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    _one_line_error(capsys, "detectors[0]", "no listed approach can run")


# --- bad plug-ins: one line, exit 2 ---------------------------------------------------------------

BAD = '''
"""Broken plug-ins."""


def raising(scenario):
    """a factory that raises"""
    raise RuntimeError("boom")


class NotAnEstimator:
    name = "nope"


def no_protocol(scenario):
    """returns an object without init/step"""
    return NotAnEstimator()


class NoStep:
    def init(self, n_runs):
        return None


def returns_junk(scenario):
    """an estimator whose step returns junk"""
    class Junk:
        name = "junk"
        uncertainty_aware = True

        def init(self, n_runs):
            return None

        def step(self, state, reading, inputs, interval_s):
            return None, {"x": reading}
    return Junk()
'''


@pytest.fixture
def bad(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_registries: None) -> Path:
    (tmp_path / "badplug.py").write_text(BAD, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def _with_entry_points(site_root: Path, monkeypatch: pytest.MonkeyPatch, groups: dict[str, dict[str, str]]) -> None:
    _dist_info(site_root / "site", "bad-plugins", groups)
    monkeypatch.syspath_prepend(str(site_root / "site"))
    importlib.invalidate_caches()
    registry.refresh_all()


def test_missing_module(bad: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    _with_entry_points(bad, monkeypatch, {"twinbench.estimators": {"GHOST": "no_such_module_xyz:make"}})
    argv = _paper_argv("PT,ghost", bad / "out", runs=1)
    assert cli.main(argv) == 2
    _one_line_error(capsys, "'GHOST'", "entry point GHOST = no_such_module_xyz:make", "cannot import module")
    assert cli.main(["list"]) == 2
    _one_line_error(capsys, "GHOST", "no_such_module_xyz")


def test_missing_module_as_a_string(bad: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    exp = _small_experiment(tmp_path, ["KF", "no_such_module_xyz:make"], ["nis"])
    assert cli.main(["run", str(exp), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    _one_line_error(capsys, "approaches[1]", "no_such_module_xyz", "cannot import module")


def test_factory_raising(bad: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    exp = _small_experiment(tmp_path, ["KF", "badplug:raising"], ["nis"])
    assert cli.main(["run", str(exp), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    _one_line_error(capsys, "approaches[1]", "'badplug:raising'", "factory raised RuntimeError: boom")
    assert not (tmp_path / "out").exists()


def test_object_without_the_protocol(bad: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    exp = _small_experiment(tmp_path, ["KF", "badplug:no_protocol"], ["nis"])
    assert cli.main(["run", str(exp), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    _one_line_error(capsys, "badplug:no_protocol", "is not a TickEstimator", "init", "step", "uncertainty_aware")
    exp = _small_experiment(tmp_path, ["KF"], ["badplug:NoStep"], name="det")
    assert cli.main(["run", str(exp), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    _one_line_error(capsys, "detectors[0]", "badplug:NoStep", "is not a detector (missing step)")


def test_step_returning_junk(bad: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    exp = _small_experiment(tmp_path, ["badplug:returns_junk"], ["nis"])
    assert cli.main(["run", str(exp), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    _one_line_error(capsys, "badplug:returns_junk", "step's estimate has no x")


def test_name_clash_with_a_builtin(
    bad: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _with_entry_points(bad, monkeypatch, {"twinbench.estimators": {"kf": "badplug:raising"}})
    assert cli.main(["list"]) == 2
    _one_line_error(capsys, "approach plug-in 'kf'", "clashes with a built-in approach")
    registry.refresh_all()
    _with_entry_points(bad / "d", monkeypatch, {"twinbench.detectors": {"nis": "badplug:NoStep"}})
    assert cli.main(["replay", "x.csv", "--detectors", "someplugin"]) == 2
    _one_line_error(capsys, "detector plug-in 'nis'", "clashes with a built-in detector")


def test_plugin_approach_record() -> None:
    """An entry point may name a full Approach record; it is registered under the entry's name."""
    rec = approaches.Approach(
        "x",
        "UAPT as a plug-in record",
        "as UAPT",
        None,
        True,
        True,
        False,
        factory="twinbench.estimators.base:ReadingEstimator",
    )
    a = approaches._plugin(rec, "MYUAPT", "entry point MYUAPT = m:rec (d 1)")
    assert dataclasses.replace(a, name="x", origin=registry.BUILT_IN) == rec
    with pytest.raises(TwinbenchError, match="a plug-in Approach needs code=None"):
        approaches._plugin(approaches.APPROACHES["MDTS"], "M2", "entry point M2 = m:x (d 1)")


def test_approach_params_reach_a_plugin_factory_and_sweep(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_registries: None
) -> None:
    """``[approach_params.NAME]`` are the plug-in factory's keyword arguments, checked against its
    signature when the file loads; ``approach_params.NAME.KEY`` sweeps like any key."""
    from twinbench.core.errors import TwinbenchError
    from twinbench.experiments import spec

    monkeypatch.syspath_prepend(str(EXAMPLE))
    est = "custom_estimator.ewma:make_ewma"
    base = _small_experiment(tmp_path, ["KF", est], ["nis"]).read_text(encoding="utf-8")

    def load(extra: str) -> list[spec.Experiment]:
        path = tmp_path / "p.toml"
        path.write_text(base + "\n" + textwrap.dedent(extra), encoding="utf-8")
        return spec.load(path)

    (e,) = load(f'[approach_params."{est}"]\nalpha = 0.6\n')
    assert e.approach(est).params == (("alpha", 0.6),)
    assert e.approach(est).make_estimator(e.scenario).impl.alpha == 0.6  # type: ignore[attr-defined]
    assert e.approach("KF") is approaches.approach("KF")
    points = load(f'[sweep]\n"approach_params.{est}.alpha" = [0.2, 0.9]\n')
    assert [p.approach(est).make_estimator(p.scenario).impl.alpha for p in points] == [0.2, 0.9]  # type: ignore[attr-defined]
    assert [p.point for p in points] == [
        ((f"approach_params.{est}.alpha", 0.2),),
        ((f"approach_params.{est}.alpha", 0.9),),
    ]
    for extra, says in (
        (f'[approach_params."{est}"]\nbeta = 1.0\n', "does not take these parameters"),
        ("[approach_params.KF]\nalpha = 1.0\n", "built in and takes no factory parameters"),
        ("[approach_params.UKF]\nalpha = 1.0\n", "UKF is not listed in approaches"),
        (f'[approach_params."{est}"]\nalpha = 7.0\n', "alpha must be in (0, 1]"),
    ):
        with pytest.raises(TwinbenchError, match=re.escape(says)) as info:
            load(extra)
        msg = str(info.value)
        assert "\n" not in msg and ("approach_params" in msg or "approaches[1]" in msg), msg
