"""Joint calibration, process noise by maximum likelihood, prediction coverage, calibrated preset files."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.studies import calibration as C
from twinbench.system import plants

sys.path.insert(0, str(Path(__file__).parent))
from test_calibration import TH0, TRUTH, _template, _write_2023_csv

NOISE_C = 0.05
REC_A = C.simulate_recording(_template(500, 11), TRUTH, TH0, NOISE_C, 11, "a")
REC_B = C.simulate_recording(_template(500, 12), TRUTH, TH0, NOISE_C, 12, "b")
HELD_OUT = C.simulate_recording(_template(400, 13), TRUTH, TH0, NOISE_C, 13, "held-out")


def test_joint_fit_of_one_recording_is_the_single_fit_and_two_recover_the_truth() -> None:
    one = C.calibrate(REC_A)
    joint1 = C.calibrate_joint((REC_A,))
    np.testing.assert_allclose(joint1.params.as_array(), one.params.as_array(), rtol=1e-8)
    np.testing.assert_allclose(joint1.correlation, one.correlation[:4, :4], atol=1e-6)
    both = C.calibrate_joint((REC_A, REC_B))
    assert len(both.th0_c) == 2 and both.n_samples == 1000
    for k in C.FITTED:
        got, sd = float(getattr(both.params, k)), float(getattr(both.sigma, k))
        assert abs(got - float(getattr(TRUTH, k))) < 4 * sd, k
        assert sd < float(getattr(one.sigma, k))  # twice the data: tighter
    assert np.allclose(np.diag(both.correlation), 1.0) and np.allclose(both.correlation, both.correlation.T)


def test_process_noise_and_reading_noise_by_maximum_likelihood() -> None:
    cal = C.calibrate_joint((REC_A, REC_B))
    noise = C.process_noise((REC_A, REC_B), cal.params, cal.th0_c)
    assert noise.r_c2 == pytest.approx(NOISE_C**2, rel=0.2)  # the simulated readings' N(0, 0.05²)
    assert noise.q_t_c2 < 0.1 * NOISE_C**2  # no process noise was simulated
    cov = C.coverage(HELD_OUT, cal.params, C.param_cov4(cal), noise, (1, 10, 100))
    assert cov.horizon_steps == (1, 10, 100) and all(n > 200 for n in cov.n)
    assert all(0.9 <= v <= 1.0 for v in cov.kf), cov  # ±2σ: ~0.95 when the model is right
    assert all(tw >= kf for tw, kf in zip(cov.twin, cov.kf))  # Σ_θ only widens the band


def test_calibrated_preset_file_round_trip_and_errors(tmp_path: Path) -> None:
    cal = C.calibrate_joint((REC_A, REC_B))
    noise = C.process_noise((REC_A, REC_B), cal.params, cal.th0_c)
    p = C.joint_preset(cal, noise, "test")
    assert isinstance(p, plants.CalibratedPreset) and p.name == "calibrated-a+b"
    np.testing.assert_allclose(np.diag(p.twin_cov), p.twin_sigma.as_array() ** 2)
    f = tmp_path / "p.toml"
    f.write_text(plants.dump_preset_file(p))
    back = plants.load_preset_file(f)
    assert back == p and type(back) is plants.CalibratedPreset
    plain = tmp_path / "plain.toml"
    plain.write_text(plants.dump_preset_file(plants.incubator()))
    assert type(plants.load_preset_file(plain)) is plants.PlantPreset  # older files: as before
    bad = f.read_text().replace("g_box_w_per_k = [", "g_box_w_per_k = [2.0, ", 1)
    f2 = tmp_path / "bad.toml"
    f2.write_text(bad)
    with pytest.raises(plants.TwinbenchError, match=r"bad.toml: twin_correlation.g_box_w_per_k: expected a list of 6"):
        plants.load_preset_file(f2)
    f3 = tmp_path / "bad3.toml"
    f3.write_text(f.read_text().replace("[process_noise]\nt_c2 =", "[process_noise]\nt_c2 = -1.0\nx ="))
    with pytest.raises(plants.TwinbenchError, match="process_noise.x: unknown key"):
        plants.load_preset_file(f3)


def test_cli_calibrate_two_recordings_writes_the_covariance(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    _write_2023_csv(a, REC_A)
    _write_2023_csv(b, REC_B)
    out = tmp_path / "cal.toml"
    assert (
        cli.main(
            [
                "calibrate",
                str(a),
                str(b),
                "--layout",
                "cal2023",
                "--out",
                str(out),
                "--check",
                str(b),
                "--horizons",
                "1,10",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "joint fit on" in text and "process noise" in text and "coverage" in text
    p = plants.load_preset_file(out)
    assert isinstance(p, plants.CalibratedPreset) and p.process_noise_t_c2 >= 0
    assert "[twin_correlation]" in out.read_text()
