"""A sensor period in the lock-step loop (the paper's 2 s DS18S20, Sec. 3.1): a tick reads the
latest sample of the true plant, a period equal to the control period changes nothing for the
approaches without resets, and the settings that are not modelled are refused in one line."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness, lockstep
from twinbench.estimators import approaches
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario
from twinbench.system.sensors import AveragedSensor

BASE = dataclasses.replace(paper_scenario(plants.paper()), duration_s=300.0)


def _with_period(period_s: float, half_width_c: float = 0.5) -> object:
    return dataclasses.replace(BASE, sensor=AveragedSensor(half_width_c=half_width_c, period_s=period_s))


def _truth_after(steps: int, command: np.ndarray, spt: int) -> float:
    """The true T after ``steps`` Euler steps of the kernel's loop (iteration k steps with the
    command of the last tick before it: tick n's command acts from iteration n·spt + 1)."""
    p = plants.paper()
    inv_ca, gb, inv_ch, gh, p_on = lockstep._load_truth(p.truth.as_array())
    t, th = p.truth_initial.t_c, p.truth_initial.th_c
    for k in range(steps):
        heat = 0.0 if k == 0 else float(command[(k - 1) // spt])
        t, th = lockstep._truth_step(t, th, heat, inv_ca, gb, inv_ch, gh, p_on, p.t_room_c, p.solver_step_s)
    return t


def test_a_tick_reads_the_latest_two_second_sample_of_the_true_plant() -> None:
    sc = _with_period(2.0, half_width_c=0.0)  # a noise-free sensor: the reading is the sampled truth
    tr = harness.run(sc, approaches.approach("PT"), 1, 0)
    spt, ss = sc.steps_per_tick, sc.sample_steps
    assert ss == 2000 and sc.n_samples == 151
    for n in range(8):  # t = 0, 3, ..., 21 s: samples at 0, 2, 6, 8, 12, 14, 18, 20 s
        i = n * spt // ss
        assert tr.reading[0, n] == pytest.approx(_truth_after(i * ss + 1, tr.command[0], spt), abs=1e-12)
    # the odd ticks read a sample one second old: not the truth of the tick
    assert tr.reading[0, 1] != pytest.approx(tr.true_t[0, 1], abs=1e-6)
    np.testing.assert_allclose(tr.reading[0, ::2], tr.true_t[0, ::2], rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["GT", "PT", "UAPT", "UADT"])
def test_a_period_equal_to_the_control_period_changes_nothing_without_resets(name: str) -> None:
    a = approaches.approach(name)
    base, sampled = harness.run(BASE, a, 3, 7), harness.run(_with_period(3.0), a, 3, 7)
    for f in ("reading", "perceived_t", "perceived_sigma", "command", "true_t"):
        np.testing.assert_array_equal(getattr(base, f), getattr(sampled, f), err_msg=f"{name} {f}")


def test_mdts_with_a_period_resets_only_on_samples_and_stays_within_its_limit() -> None:
    mdts = approaches.approach("MDTS")
    for period in (1.0, 2.0, 3.0):
        tr = harness.run(_with_period(period), mdts, 4, 0)
        assert tr.syncs.sum() > 0
        # a reset waits for the next sample: σ_T may pass the limit by one period's growth, no more
        assert np.nanmax(tr.sigma_model) < BASE.reliability_limit_c + 0.05
    # with a 3 s period the resets fall on ticks only, with 1 ms resolution they do not
    assert not np.array_equal(harness.run(BASE, mdts, 4, 0).syncs, harness.run(_with_period(3.0), mdts, 4, 0).syncs)


def test_unmodelled_sensor_periods_are_refused() -> None:
    with pytest.raises(TwinbenchError, match="period_s"):
        AveragedSensor(period_s=-1.0)
    with pytest.raises(TwinbenchError, match="at most the control period"):
        _with_period(4.0)
    with pytest.raises(TwinbenchError, match="whole number of solver steps"):
        _with_period(2.0005)
    with pytest.raises(TwinbenchError, match="lock-step loop"):
        harness.run(_with_period(2.0), approaches.approach("KF"), 1, 0)


def _file(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "exp.toml"
    p.write_text(body, encoding="utf-8")
    return p


def test_experiment_files_take_sensor_period_and_refuse_it_where_it_is_not_modelled(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from twinbench.experiments import spec

    ok = _file(
        tmp_path, 'name = "p"\napproaches = ["PT", "MDTS"]\nruns = 2\nduration_s = 60.0\n[sensor]\nperiod_s = 2.0\n'
    )
    (e,) = spec.load(ok)
    assert e.scenario.sensor.period_s == 2.0
    bad = [
        ('approaches = ["PT", "KF"]\n[sensor]\nperiod_s = 2.0\n', "not for KF"),
        ('approaches = ["MDTS"]\n[plant]\nmodel = "water-tank"\n[sensor]\nperiod_s = 2.0\n', "plant models"),
    ]
    for i, (body, why) in enumerate(bad):
        path = tmp_path / f"bad{i}.toml"
        path.write_text(f'name = "b"\nruns = 2\n{body}', encoding="utf-8")
        assert cli.main(["run", str(path), "--out", str(tmp_path / f"o{i}")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "period_s" in err and why in err, err
        assert not (tmp_path / f"o{i}").exists()
