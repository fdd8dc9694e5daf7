"""MDTS-R in replay: the soft heater reading against a noise-free linear plant, its σ in closed
form, MDTS-R with an unreachable heater limit equal to MDTS, and a reset share that stays flat where
the paper's MDTS's grows."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from twinbench import cli
from twinbench.detectors import base as detectors
from twinbench.studies import replay, replay_kernels
from twinbench.system import plants

sys.path.insert(0, str(Path(__file__).parent))
from test_calibration import heater_blocks
from test_replay import CONFIG, PRESET, _synthetic, _write_csv


def _noise_free(n: int, interval_s: float) -> tuple[replay_kernels.Samples, np.ndarray]:
    """The twin's own crisp model (mean parameters), exact ZOH under random heater blocks and a
    room stepping between 20 and 23 °C, read without noise: samples and the true Th per sample."""
    th = PRESET.twin.as_array()
    c_air, g_box, c_heater, g_heater, power = th[0], th[1], th[2], th[3], th[4] * th[5]
    a = np.array([[-(g_heater + g_box) / c_air, g_heater / c_air], [g_heater / c_heater, -g_heater / c_heater]])
    b = np.array([[0.0, g_box / c_air], [power / c_heater, 0.0]])
    e = expm(np.block([[a, b], [np.zeros((2, 4))]]) * interval_s)
    ad, bd = e[:2, :2], e[:2, 2:]
    heater = heater_blocks(np.random.default_rng(3), n, 5, 40).astype(float)
    room = np.where((np.arange(n) // 60) % 2 == 0, 20.0, 23.0)
    x = np.empty((n, 2))
    x[0] = (30.0, 32.0)
    for k in range(1, n):
        x[k] = ad @ x[k - 1] + bd @ np.array([heater[k - 1], room[k - 1]])
    t = np.arange(n) * interval_s
    return replay_kernels.Samples(t, x[:, 0].copy(), heater, room, np.zeros(n, dtype=np.int64)), x[:, 1]


def test_the_soft_heater_reading_recovers_the_true_heater_temperature() -> None:
    samples, th_true = _noise_free(400, 3.0)
    drift = th_true - th_true[0]  # the modelled change of a twin that follows the plant exactly
    theta = PRESET.twin.as_array()
    err = [replay.heater_soft_reading(samples, drift, k, 30.0, theta, 0.2)[0] - th_true[k] for k in range(10, 400, 7)]
    # Trapezoid means of T over 3 s samples: a few mK off while Th moves by up to ~0.5 °C/s.
    assert np.max(np.abs(err)) < 0.02
    # The window is what makes it usable: one interval is as exact without noise, ten times noisier.
    one = [replay.heater_soft_reading(samples, drift, k, 1.0, theta, 0.2)[0] - th_true[k] for k in range(10, 400, 7)]
    assert np.max(np.abs(one)) < 0.02


@pytest.mark.parametrize("window_s", [3.0, 30.0])
def test_the_soft_readings_sigma_is_the_closed_form_of_equal_intervals(window_s: float) -> None:
    samples, th_true = _noise_free(40, 3.0)
    theta = PRESET.twin.as_array()
    c_air, g_box, g_heater = theta[0], theta[1], theta[3]
    n = int(round(window_s / 3.0))  # intervals in the window
    g, s = 1.0 + g_box / g_heater, c_air / (g_heater * window_s)
    # Trapezoid weights 1/(2n) at the ends, 1/n inside; the slope ±s on the ends.
    ends = (g / (2 * n) + s) ** 2 + (g / (2 * n) - s) ** 2
    expected = 0.204 * math.sqrt(ends + (n - 1) * (g / n) ** 2)
    _, sigma = replay.heater_soft_reading(samples, th_true - th_true[0], 30, window_s, theta, 0.204)
    assert sigma == pytest.approx(expected, rel=1e-12)


def test_mdts_r_with_an_unreachable_heater_limit_is_mdts() -> None:
    rec = _synthetic(n=300, windows=())
    config = replay.ReplayConfig(th0_c=30.0, heater_reliability_limit_c=1e9)
    mdts = replay.run(rec, PRESET, "MDTS", detectors.detector("nis"), config)
    mdts_r = replay.run(rec, PRESET, "MDTS-R", detectors.detector("nis"), config)
    assert mdts.resets.sum() > 0
    for f in ("prior_x", "prior_sigma", "perceived_x", "alarm", "resets"):
        np.testing.assert_array_equal(getattr(mdts, f), getattr(mdts_r, f), err_msg=f)


def test_mdts_r_keeps_its_reset_share_flat_where_mdts_goes_blind() -> None:
    rec = _synthetic(n=3600, windows=())  # 3 h
    share = {}
    for a in ("MDTS", "MDTS-R"):
        s = replay.run(rec, PRESET, a, detectors.no_detector(), CONFIG)
        share[a] = [k / n for _, n, k in replay.reset_share_by_hour(s)]
    mdts, mdts_r = share["MDTS"], share["MDTS-R"]
    assert mdts[2] > mdts[0] + 0.08  # σ_Th kept at every reset: the twin resets ever more often
    assert abs(mdts_r[2] - mdts_r[0]) < 0.02
    assert plants.HEATER_RELIABILITY_LIMIT_C == CONFIG.heater_reliability_limit_c


def test_mdts_r_is_a_default_replay_approach_and_its_limits_are_checked() -> None:
    assert "MDTS-R" in replay.APPROACHES and "MDTS-R" in replay.all_approaches()
    with pytest.raises(Exception, match="heater_reliability_limit_c"):
        replay.ReplayConfig(heater_reliability_limit_c=0.0)
    with pytest.raises(Exception, match="soft_reading_window_s"):
        replay.ReplayConfig(soft_reading_window_s=-1.0)


def test_cli_replay_runs_mdts_r_by_default_and_refuses_a_bad_heater_limit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.REPLAY_APPROACHES == ",".join(replay.APPROACHES)
    csv = tmp_path / "run.csv"
    _write_csv(csv, _synthetic(n=200, windows=()))
    base = ["replay", str(csv), "--layout", "lid2021", "--th0", "30", "--detectors", "nis", "--quiet"]
    assert cli.main([*base, "--out", str(tmp_path / "a")]) == 0
    rows = (tmp_path / "a" / "reset_share.csv").read_text(encoding="utf-8").splitlines()[1:]
    assert [r.split(",")[0] for r in rows] == list(replay.APPROACHES)
    assert (tmp_path / "a" / "reset_share.png").is_file()
    # --no-figures: the same tables, no figure
    assert cli.main([*base, "--no-figures", "--out", str(tmp_path / "c")]) == 0
    assert not list((tmp_path / "c").glob("*.png")) and not list((tmp_path / "c").glob("*.svg"))
    for name in ("alarms.csv", "metrics.csv", "reset_share.csv"):
        assert (tmp_path / "c" / name).read_bytes() == (tmp_path / "a" / name).read_bytes()
    capsys.readouterr()
    assert cli.main([*base, "--heater-limit", "-1", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "heater_reliability_limit_c" in err
    assert not (tmp_path / "b").exists()
