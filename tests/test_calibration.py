"""Calibration of the two-state model: exact ZOH, recovery of known parameters, σ's, real data, CLI."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.data import recordings as data
from twinbench.studies import calibration as C
from twinbench.system import plants

DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "incubator"
TRUTH = plants.incubator().twin
TH0 = 30.0


def heater_blocks(rng: np.random.Generator, n: int, shortest: int, longest: int) -> np.ndarray:
    """``n`` heater commands (int8) in blocks of ``shortest`` to ``longest - 1`` samples, on first."""
    h = np.zeros(n, dtype=np.int8)
    k, on = 0, 1
    while k < n:
        length = int(rng.integers(shortest, longest))
        h[k : k + length] = on
        on, k = 1 - on, k + length
    return h


def _template(n: int, seed: int) -> data.Recording:
    """Sample times 3 s ± 0.1 s (on a 10 ms grid: few distinct intervals to discretise), heater blocks of 30–180 s, room a ±3 °C square wave (period 1200 s).

    The room swings make all four parameters identifiable: with a steady room the split of the fast
    mode between air and heater is only weakly determined (see the calibration module docstring).
    """
    rng = np.random.default_rng(seed)
    t = np.r_[0.0, np.cumsum(3.0 + 0.01 * rng.integers(-10, 11, n - 1))]
    h = heater_blocks(rng, n, 10, 60)
    room = 21.0 + 3.0 * np.sign(np.sin(2 * np.pi * t / 1200.0 + 0.3))
    return data.Recording("template", t, np.full(n, 22.0), room, h, Path("synthetic"), 0, data.LAYOUTS["cal2023"])


def test_closed_form_zoh_matches_control_c2d() -> None:
    dts = np.array([3.0, 0.5, 7.45, 1e-3])
    ad, bd = C.discretise(C.model_vector(TRUTH), dts)
    for i, d in enumerate(dts):
        a_ref, b_ref = plants.zoh_matrices(TRUTH, float(d))
        np.testing.assert_allclose(ad[i], a_ref, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(bd[i], b_ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 2])
def test_recovers_known_parameters_within_3_sigma_and_sigmas_shrink(seed: int) -> None:
    short = C.calibrate(C.simulate_recording(_template(500, seed), TRUTH, TH0, 0.05, seed))
    long = C.calibrate(C.simulate_recording(_template(2000, seed), TRUTH, TH0, 0.05, seed))
    for cal in (short, long):
        assert cal.converged
        for k in C.FITTED:
            assert abs(cal.fitted_value(k) - getattr(TRUTH, k)) <= 3 * cal.fitted_sigma(k), (k, cal)
        assert abs(cal.th0_c - TH0) <= 3 * cal.th0_sigma_c
        assert cal.residual_rms_c == pytest.approx(0.05, rel=0.15)
        np.testing.assert_allclose(np.diag(cal.correlation), 1.0)
        assert cal.params.v_heater_v == TRUTH.v_heater_v and cal.params.i_heater_a == TRUTH.i_heater_a
    for k in C.FITTED:
        assert long.fitted_sigma(k) < short.fitted_sigma(k)
    assert long.th0_sigma_c < short.th0_sigma_c


def test_prediction_errors_of_the_true_model_are_at_the_noise_level() -> None:
    rec = C.simulate_recording(_template(400, 1), TRUTH, TH0, 0.05, 1)
    pe = C.prediction_errors(rec, TRUTH, (1, 20))
    assert pe.n_predictions == (400 - 20 - 1, 400 - 20 - 20)
    assert pe.rmse_c[0] < 0.1 and pe.rmse_c[1] < 0.1
    wrong = dataclasses.replace(TRUTH, g_box_w_per_k=2 * TRUTH.g_box_w_per_k)
    assert C.prediction_errors(rec, wrong, 20).rmse_c[0] > 3 * pe.rmse_c[1]
    # excluding a window drops the predictions that touch it (and restarts the observer after it)
    cut = C.prediction_errors(rec, TRUTH, 1, exclude_s=((300.0, 330.0),), margin_s=60.0)
    assert cut.n_predictions[0] < pe.n_predictions[0] - 30


def _write_2023_csv(path: Path, rec: data.Recording) -> None:
    lines = ["time,t1,time_t1,t2,time_t2,t3,time_t3,average_temperature,heater_on,fan_on,execution_interval,elapsed"]
    t0 = 1_682_912_554_273_107_499
    for k in range(rec.n_samples):
        t = t0 + int(round(rec.time_s[k] * 1e9))
        y, r = rec.box_c[k], rec.room_c[k]
        lines.append(f"{t},{y:.6f},{t},{y:.6f},{t},{r:.6f},{t},{y:.6f},{bool(rec.heater[k])},False,3.0,1.0")
    path.write_text("\n".join(lines) + "\n")


def test_cli_calibrate_writes_a_loadable_preset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = C.simulate_recording(_template(600, 3), TRUTH, TH0, 0.05, 3)
    csv = tmp_path / "run.csv"
    _write_2023_csv(csv, rec)
    out = tmp_path / "cal.toml"
    assert (
        cli.main(
            ["calibrate", str(csv), "--layout", "cal2023", "--out", str(out), "--check", str(csv), "--horizons", "1,10"]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "g_box_w_per_k" in text and "correlations" in text and "h=10:" in text
    p = plants.load_preset_file(out)
    assert p.twin == p.truth
    assert p.twin_sigma.g_box_w_per_k > 0
    assert (p.lower_c, p.upper_c) == (plants.incubator().lower_c, plants.incubator().upper_c)
    assert abs(p.twin.g_box_w_per_k - TRUTH.g_box_w_per_k) < 3 * p.twin_sigma.g_box_w_per_k
    assert cli.main(["calibrate", str(csv), "--out", str(out)]) == 2  # refuses to overwrite
    assert "already exists" in capsys.readouterr().err


def test_calibration_on_the_2023_run() -> None:
    path = DATA_DIR / "20230501_calibration_empty_system" / "20230501_calibration_empty_system.csv"
    if not path.is_file():
        pytest.skip(f"2023 calibration run not found at {path}")
    rec = data.load(path)
    cal = C.calibrate(rec)
    assert cal.converged
    assert cal.residual_rms_c < plants.incubator().twin.c_air_j_per_k  # finite, sane
    assert cal.residual_rms_c < 0.4  # the upstream values give 0.46 °C open loop on this run
    # G_box is pinned by the steady state: close to upstream's 0.5763498 W/K
    assert cal.params.g_box_w_per_k == pytest.approx(0.5763498, rel=0.02)
    for k in C.FITTED:
        assert 0 < cal.fitted_sigma(k) < cal.fitted_value(k)
    pe = C.prediction_errors(rec, cal.params, (1, 100))
    assert pe.rmse_c[0] < 0.2 and pe.rmse_c[1] < 0.6
