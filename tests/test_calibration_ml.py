"""The well-posed calibration (issue 15): maximum likelihood of the model's Kalman filter within
physical bounds, the shipped incubator-2020-calibrated preset, and the calibrated noise in the
Kalman baselines."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.baselines import model as mdl
from twinbench.baselines import ukf as ukf_mod
from twinbench.core.errors import TwinbenchError
from twinbench.data import recordings as data
from twinbench.studies import calibration as C
from twinbench.system import plants
from twinbench.system.scenario import Scenario
from twinbench.system.sensors import AveragedSensor

sys.path.insert(0, str(Path(__file__).parent))
from test_calibration import TH0, TRUTH, _template

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "incubator"
NOISE_C = 0.05
REC = C.simulate_recording(_template(500, 21), TRUTH, TH0, NOISE_C, 21, "synthetic")


def test_likelihood_kernel_equals_the_kalman_pass() -> None:
    theta = C.model_vector(TRUTH)
    for r, qt, qth in ((0.01, 1e-4, 1e-3), (3e-4, 1e-9, 0.05)):
        ll, _, _ = C._pass(REC, TRUTH, float(REC.box_c[0]), r, qt, qth)
        nll = C.kalman_nll(
            theta,
            np.ascontiguousarray(REC.intervals_s),
            float(REC.box_c[0]),
            float(REC.box_c[0]),
            C.OBSERVER_TH_SIGMA0_C**2,
            REC.heater.astype(np.float64),
            np.ascontiguousarray(REC.room_c),
            np.ascontiguousarray(REC.box_c),
            r,
            qt,
            qth,
            C.PROCESS_NOISE_PERIOD_S,
        )
        assert nll == pytest.approx(-ll, rel=1e-12)


def test_ml_fit_recovers_a_known_model_and_its_noise() -> None:
    cal, noise = C.calibrate_ml((REC,), plants.incubator().twin)
    assert cal.converged and C.at_bounds(cal) == ()
    for k in C.FITTED:
        got, sd = float(getattr(cal.params, k)), float(getattr(cal.sigma, k))
        assert abs(got - float(getattr(TRUTH, k))) < 4 * sd, k
    assert noise.r_c2 == pytest.approx(NOISE_C**2, rel=0.2)  # the simulated readings' N(0, 0.05²)
    assert noise.q_t_c2 < 0.1 * NOISE_C**2 and noise.q_th_c2 < 0.1  # no process noise was simulated
    r = cal.correlation
    assert np.allclose(r, r.T, atol=1e-9) and np.allclose(np.diag(r), 1.0)


def test_bounds_come_from_the_two_upstream_calibrations() -> None:
    lo, hi = C.physical_bounds()
    for i, k in enumerate(C.FITTED):
        a, b = getattr(plants.incubator_2021().twin, k), getattr(plants.incubator().twin, k)
        assert lo[i] == pytest.approx(min(a, b) / C.SEARCH_FACTOR) and hi[i] == pytest.approx(max(a, b) * 4)
    assert C.R_BOUNDS_C2[0] < AveragedSensor().sigma_c ** 2 < C.R_BOUNDS_C2[1]


def _have(*names: str) -> bool:
    return all((DATA / n).is_file() for n in names)


@pytest.mark.skipif(not _have(*plants.CALIBRATION_2020_FILES), reason=f"2020 recordings not found under {DATA}")
def test_the_shipped_preset_is_a_fresh_fit_of_the_2020_recordings() -> None:
    """Regenerates ``incubator-2020-calibrated`` (a few seconds) and compares within the optimiser's
    tolerance: the valley of C_air, C_heater, G_heater (|ρ| ≥ 0.98) is flat, so 1e-3 relative."""
    recs = tuple(data.load(DATA / f) for f in plants.CALIBRATION_2020_FILES)
    cal, noise = C.calibrate_ml(recs, plants.incubator_2021().twin)
    shipped = plants.preset("incubator-2020-calibrated")
    assert isinstance(shipped, plants.CalibratedPreset)
    assert cal.converged and C.at_bounds(cal) == ()
    np.testing.assert_allclose(cal.params.as_array(), shipped.twin.as_array(), rtol=1e-3)
    np.testing.assert_allclose(cal.sigma.as_array(), shipped.twin_sigma.as_array(), rtol=1e-2)
    np.testing.assert_allclose(cal.correlation, np.array(shipped.twin_correlation)[:4, :4], atol=1e-3)
    assert noise.q_th_c2 == pytest.approx(shipped.process_noise_th_c2, rel=1e-2)
    assert noise.q_t_c2 == pytest.approx(shipped.process_noise_t_c2, abs=1e-8)
    assert noise.r_c2 == pytest.approx(shipped.reading_noise_c2, rel=1e-2)  # R = (0.017 °C)²
    # physical: every parameter inside its bounds, the heater has mass and touches the air
    lo, hi = C.physical_bounds()
    v = np.array([getattr(shipped.twin, k) for k in C.FITTED])
    assert np.all(v > lo * 1.01) and np.all(v < hi / 1.01)
    for th0, rec in zip(cal.th0_c, recs):
        assert rec.box_c[0] - 1.0 <= th0 <= rec.box_c[0] + 20.0


@pytest.mark.skipif(not _have(plants.CALIBRATION_2020_FILES[0]), reason=f"2020 recordings not found under {DATA}")
def test_cli_kalman_method_on_a_small_2020_file_is_physical(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "p.toml"
    small = str(DATA / plants.CALIBRATION_2020_FILES[0])
    other = str(DATA / plants.CALIBRATION_2020_FILES[-1])
    assert cli.main(["calibrate", small, "--compare", "incubator-2021"]) == 2  # --compare needs --check
    assert "--compare: needs --check" in capsys.readouterr().err
    argv = ["calibrate", "--method", "kalman", small, "--out", str(out)]
    argv += ["--check", other, "--compare", "incubator-2021", "--horizons", "1,10"]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "ML of the Kalman filter" in text and "process noise" in text
    assert "exp2_ht20_hg30 [incubator-2021]: h=1:" in text and "coverage" in text
    p = plants.preset(str(out))
    assert isinstance(p, plants.CalibratedPreset) and "--method kalman" in p.source
    lo, hi = C.physical_bounds()
    v = np.array([getattr(p.twin, k) for k in C.FITTED])
    assert np.all(v >= lo * 0.999) and np.all(v <= hi * 1.001)
    # 305 samples do not pin G_heater inside its bounds: the table says so rather than hide it
    at = [k for i, k in enumerate(C.FITTED) if not lo[i] * 1.001 < v[i] < hi[i] / 1.001]
    assert all(k in text for k in at) and (("at a physical bound" in text) == bool(at))


def _scenario(p: plants.PlantPreset) -> Scenario:
    return Scenario(plant=p, sensor=AveragedSensor(), reliability_limit_c=0.3)


def test_kalman_baselines_take_a_calibrated_presets_process_noise() -> None:
    for name in ("paper", "incubator", "incubator-2021"):  # plain presets: exactly today's noise model
        assert mdl.kf_config(plants.preset(name)) == mdl.KFConfig()
        assert ukf_mod.ukf_config(plants.preset(name)) == ukf_mod.UKFConfig()
    cal = plants.preset("incubator-2020-calibrated")
    assert isinstance(cal, plants.CalibratedPreset)
    cfg = mdl.kf_config(cal)
    assert (cfg.q_model_t_c2, cfg.q_model_th_c2, cfg.param_noise) == (
        cal.process_noise_t_c2,
        cal.process_noise_th_c2,
        False,
    )
    m = mdl.build(_scenario(cal), cfg)
    x, u = np.array([[30.0, 40.0]]), np.array([[1.0, 21.0]])
    np.testing.assert_array_equal(m.q(x, u)[0], np.diag([cal.process_noise_t_c2, cal.process_noise_th_c2]))
    from twinbench.baselines import batch_kf, batch_ukf, kf

    for est in (kf.make_kf(_scenario(cal)), kf.make_stacked_kf(_scenario(cal)), batch_kf.make_batch_kf(_scenario(cal))):
        assert est.config == cfg
    assert batch_ukf.make_batch_ukf(_scenario(cal)).config.kf == cfg
    assert ukf_mod.make_ukf(_scenario(cal)).config.kf == cfg


def test_paper_twins_sigmas_are_the_covariance_diagonal() -> None:
    """The paper-semantics twins (UADT, MDTS) have no correlations: they take σ_i = √Σ_θ[i, i], the
    preset's twin_sigma, and run as with uncorrelated parameters of those σ's (the same calibrated
    reading noise R: a plain preset has none, and replays with the sensor's σ_y)."""
    import dataclasses

    from twinbench.detectors.base import DETECTORS
    from twinbench.studies import replay

    cal = plants.preset("incubator-2020-calibrated")
    assert isinstance(cal, plants.CalibratedPreset)
    np.testing.assert_allclose(np.sqrt(np.diag(cal.twin_cov)), cal.twin_sigma.as_array(), rtol=1e-15)
    n = len(plants.PARAM_NAMES)
    plain = dataclasses.replace(cal, twin_correlation=tuple(tuple(float(i == j) for j in range(n)) for i in range(n)))
    rec = C.simulate_recording(_template(120, 5), cal.truth, 30.0, 0.1, 5, "short")
    lanes = [(a, DETECTORS["nis"]()) for a in ("UADT", "MDTS")]
    for got, ref in zip(
        replay.run_twins(rec, cal, lanes, replay.ReplayConfig()),
        replay.run_twins(rec, plain, lanes, replay.ReplayConfig()),
    ):
        np.testing.assert_array_equal(got.prior_sigma, ref.prior_sigma)
        np.testing.assert_array_equal(got.perceived_x, ref.perceived_x)


LID = DATA / "20210122_lid_opening_kalman"


@pytest.mark.skipif(not (LID / "events.csv").is_file(), reason=f"January 2021 lid run not found under {LID}")
def test_january_replay_with_the_calibrated_preset_resyncs_the_linear_twin() -> None:
    """The README's replay finding: with the measured covariance and process noise MDTS-L resets
    (tens per hour) and detects both lid openings; with the chosen 1 % σ's and no process noise it
    never reaches the limit (it is UADT-L)."""
    from twinbench.studies import replay

    rec = data.load(LID / "lid_opening_experiment_jan_2021.csv")
    events = data.load_events(LID / "events.csv", rec)
    resets = {}
    for name in ("incubator-2021", "incubator-2020-calibrated"):
        preset = plants.preset(name)
        settings = replay.default_settings(("MDTS-L", "KF"), ("nis",))
        sigs = replay.replay(rec, preset, settings, replay.ReplayConfig())
        by = {s.approach: s for s in sigs}
        resets[name] = int(by["MDTS-L"].resets.sum())
        for s in sigs:
            lids = [w for w in replay.window_metrics(s, events).windows if w.label == "lid"]
            assert len(lids) == 2 and all(w.latency_s is not None for w in lids), (name, s.approach)
    assert resets["incubator-2021"] == 0 and 5 <= resets["incubator-2020-calibrated"] <= 30


def test_replay_reads_with_the_calibrated_reading_noise(tmp_path: Path) -> None:
    """A calibrated preset stores R (``[reading_noise] r_c2``, read back from its file) and replay's
    twins, filters and detectors read with σ_y = √R; a preset without R with the sensor's 0.204 °C."""
    import dataclasses

    from twinbench.studies import replay

    cal = plants.preset("incubator-2020-calibrated")
    assert isinstance(cal, plants.CalibratedPreset) and cal.reading_noise_c2 is not None
    path = tmp_path / "cal.toml"
    path.write_text(plants.dump_preset_file(cal), encoding="utf-8")
    assert plants.load_preset_file(path).reading_noise_c2 == cal.reading_noise_c2  # type: ignore[attr-defined]
    config = replay.ReplayConfig()
    assert replay.sigma_y(cal, config) == pytest.approx(0.017, abs=5e-4)
    without = dataclasses.replace(cal, reading_noise_c2=None)
    assert replay.sigma_y(without, config) == config.sensor.sigma_c
    rec = C.simulate_recording(_template(60, 5), cal.truth, 30.0, 0.1, 5, "short")
    from twinbench.detectors.base import DETECTORS

    (twin,) = replay.run_twins(rec, cal, [("MDTS", DETECTORS["nis"]())], config)
    assert twin.prior_sigma[0] == pytest.approx(replay.sigma_y(cal, config))  # T(0) is read with σ_y
    kf = replay.run_kf(rec, cal, DETECTORS["nis"](), config)
    kf0 = replay.run_kf(rec, without, DETECTORS["nis"](), config)
    assert kf.innovation_var[1] - kf.prior_sigma[1] ** 2 == pytest.approx(cal.reading_noise_c2)
    assert kf0.innovation_var[1] - kf0.prior_sigma[1] ** 2 == pytest.approx(config.sensor.sigma_c**2)
    bad = path.read_text(encoding="utf-8").replace("[reading_noise]\nr_c2", "[reading_noise]\nr")
    path.write_text(bad, encoding="utf-8")
    with pytest.raises(TwinbenchError, match=r"reading_noise\.r: unknown key"):
        plants.load_preset_file(path)
