"""The incubator as a plant model of the one protocol: its presets are parameter sets of one model,
and the generic engines step the same numbers as the incubator's own lock-step kernels."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from twinbench.engines import harness, model_loop
from twinbench.estimators.approaches import approach
from twinbench.experiments import spec
from twinbench.system import plants
from twinbench.system.incubator_model import from_preset as _from_preset
from twinbench.system.model_kernels import rhs_batch
from twinbench.system.scenario import paper_scenario

FIELDS = (
    "true_t",
    "perceived_t",
    "perceived_sigma",
    "command",
    "syncs",
    "reading",
    "model_t",
    "sigma_model",
    "sigma_fused",
    "alarm_tick",
    "final_twin_sigma",
)

pytestmark = pytest.mark.usefixtures("one_numba_thread")


def from_preset(p: plants.PlantPreset) -> object:
    return _from_preset(p, reliability_limit_c=plants.RELIABILITY_LIMIT_C)


def _pair(preset: str, name: str, duration_s: float, runs: int) -> tuple[harness.Trace, harness.Trace]:
    p = plants.preset(preset)
    sc = paper_scenario(p, duration_s)
    msc = model_loop.ModelScenario(from_preset(p), duration_s, sc.reliability_limit_c)
    a = approach(name)
    new = model_loop.run_model(msc, name, a.code, None, np.arange(runs), 5, None, a.uncertainty_aware, stepwise=True)
    return harness.run(sc, a, runs, 5), new


@pytest.mark.parametrize(("preset", "duration_s"), [("paper", 300.0), ("incubator", 900.0), ("incubator-2021", 900.0)])
@pytest.mark.parametrize("name", ["PT", "UAPT", "UADT", "MDTS"])
def test_the_generic_loop_equals_the_lockstep_kernel_bit_for_bit(preset: str, duration_s: float, name: str) -> None:
    """Same seeds, same numbers: truth, readings, twin, fusion, resets and commands, to the bit (the
    paper preset's shared-initial-object quirk included: ``incubator_fu_shared``)."""
    ref, new = _pair(preset, name, duration_s, 3)
    for f in FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(new, f)), np.asarray(getattr(ref, f)), err_msg=f)
    if name == "MDTS":
        assert int(np.asarray(ref.syncs).sum()) > 0  # the reset rule is exercised


def test_without_the_quirk_the_paper_preset_differs_in_sigma_only() -> None:
    """The quirk matters: the plain right-hand side gives the paper preset's σ's ~1e-9 apart."""
    import dataclasses

    from twinbench.system.incubator_model import incubator_fu

    p = plants.paper()
    sc = paper_scenario(p, 300.0)
    m = dataclasses.replace(from_preset(p), derivative_ureal=incubator_fu)
    msc = model_loop.ModelScenario(m, 300.0, sc.reliability_limit_c)
    a = approach("UADT")
    new = model_loop.run_model(msc, "UADT", a.code, None, np.arange(2), 5, None, True, stepwise=True)
    ref = harness.run(sc, a, 2, 5)
    np.testing.assert_array_equal(new.model_t, ref.model_t)
    np.testing.assert_allclose(new.sigma_model, ref.sigma_model, rtol=1e-8)
    assert not np.array_equal(new.sigma_model, ref.sigma_model)


def test_the_models_right_hand_side_is_the_two_state_model() -> None:
    """(I1)-(I2) against a hand evaluation at a point, heater on and off."""
    p = plants.incubator()
    m = from_preset(p)
    t = p.truth
    x = np.array([30.0, 45.0])
    for c in (0.0, 1.0):
        want_t = (t.g_heater_w_per_k * (45.0 - 30.0) - t.g_box_w_per_k * (30.0 - p.t_room_c)) / t.c_air_j_per_k
        want_th = (c * t.v_heater_v * t.i_heater_a - t.g_heater_w_per_k * (45.0 - 30.0)) / t.c_heater_j_per_k
        got = rhs_batch(m, x[None, :], np.array([c]), m.truth_params()[None, :])[0]
        np.testing.assert_allclose(got, [want_t, want_th], rtol=1e-14)


def test_a_preset_is_a_plant_model_in_an_experiment_file(tmp_path: Path) -> None:
    """``[plant] model = PRESET`` runs the incubator through the plant-model path, overrides by name."""
    path = tmp_path / "e.toml"
    path.write_text(
        textwrap.dedent("""\
        name = "inc"
        approaches = ["MDTS", "MDTS-L", "EKF"]
        duration_s = 600.0
        [plant]
        model = "incubator-2021"
        [plant.twin_sigma]
        g_box_w_per_k = 0.02
        [mdts]
        reliability_limit_c = 0.25
        """),
        encoding="utf-8",
    )
    (e,) = spec.load(path)
    assert isinstance(e.scenario, spec.ModelSetup)
    sc = e.scenario.build()
    assert sc.model.state_names == ("T", "Th") and sc.model.unit == "°C"
    assert sc.model.twin_sigmas()[1] == 0.02 and sc.reliability_limit == sc.model.reliability_limit == 0.25
    assert sc.model.param_names[-1] == "t_room_c" and sc.model.truth_params()[-1] == plants.incubator_2021().t_room_c
    assert plants.plant_model("paper").solver_step_s == 0.001


def test_a_plugin_written_for_plant_models_runs_on_the_incubators_own_engines() -> None:
    """An approach with only a ``model_factory`` (the plant-model protocol) runs on an incubator
    scenario too: its factory is given the scenario's incubator model (sensor, band, limit)."""
    import dataclasses

    from twinbench.core import registry
    from twinbench.estimators import approaches
    from twinbench.system.incubator_model import from_scenario

    rec = dataclasses.replace(approaches.APPROACHES["EKF"], factory=None)  # EKF written once, for plant models
    assert rec.model_factory == "twinbench.baselines.model_filters:make_ekf"
    a = approaches._plugin(rec, "MYEKF", "entry point MYEKF = m:rec (d 1)")
    sc = dataclasses.replace(paper_scenario(plants.incubator(), 120.0), reliability_limit_c=0.2)
    m = from_scenario(sc)
    assert (m.lower, m.upper, m.sensor, m.reliability_limit) == (35.0, 40.0, sc.sensor, 0.2)
    tr = harness.run_indices(sc, a, np.arange(2), 3)
    assert tr.approach == "MYEKF" and np.isfinite(tr.perceived_t).all()
    assert a.origin != registry.BUILT_IN
    # the same estimator on the plant-model engines reads the same plant: equal readings and truth
    ref = model_loop.run(model_loop.ModelScenario(m, 120.0, 0.2), a, 2, 3)
    np.testing.assert_array_equal(ref.reading, tr.reading)
    np.testing.assert_array_equal(ref.true_t, tr.true_t)


def test_the_public_step_helper_is_the_true_plants_integrator() -> None:
    """``model_kernels.advance`` steps a model as the engines step the truth (one tick: equal to
    the generic loop's GT truth after the first tick), and refuses a fractional step count."""
    from twinbench.core.errors import TwinbenchError
    from twinbench.system.model_kernels import advance

    m = from_preset(plants.incubator())
    x0 = np.array([[21.0, 21.0], [30.0, 50.0]])
    one = advance(m, x0, np.array([1.0, 0.0]), m.truth_params(), m.solver_step_s)
    f = rhs_batch(m, x0, np.array([1.0, 0.0]), np.tile(m.truth_params(), (2, 1)))
    np.testing.assert_array_equal(one, x0 + m.solver_step_s * f)
    tick = advance(m, x0[:1], 0.0, m.truth_params(), m.control_period_s)
    manual = x0[:1].copy()
    for _ in range(m.steps_per_tick):
        manual = manual + m.solver_step_s * rhs_batch(m, manual, np.array([0.0]), m.truth_params()[None, :])
    np.testing.assert_array_equal(tick, manual)
    with pytest.raises(TwinbenchError, match="not a whole number"):
        advance(m, x0, 1.0, m.truth_params(), 0.0155)


def test_a_random_room_temperature_adds_its_variance_to_t_minus_t_room() -> None:
    """The paper's Sec. 4.1 room temperature, T_room ± 0.289 °C in the twin
    (``[plant.twin_sigma] t_room_c``): P_ob = G_box (T − T_room) carries √(σ_T² + σ_room²), the
    closed form of UReal's product and difference; σ_room = 0 gives the crisp rule's bits."""
    from twinbench.system.incubator_model import incubator_fu

    p = plants.incubator()
    m = from_preset(p)
    tm, ts = np.array(m.twin_params()), np.array(m.twin_sigmas())
    xm, xs = np.array([30.0, 40.0]), np.array([0.1, 0.2])
    om, os_, om0, os0 = np.empty(2), np.empty(2), np.empty(2), np.empty(2)
    assert ts[6] == 0.0
    incubator_fu._pyfunc(xm, xs, 1.0, tm, ts, om0, os0)
    sr = 0.289
    ts[6] = sr
    incubator_fu._pyfunc(xm, xs, 1.0, tm, ts, om, os_)
    ca, gb, gh, ca_s, gb_s, gh_s = tm[0], tm[1], tm[3], ts[0], ts[1], ts[3]
    d, d_s = xm[1] - xm[0], np.hypot(xs[1], xs[0])
    pth, pth_s = gh * d, np.sqrt(d**2 * gh_s**2 + gh**2 * d_s**2)
    dr = xm[0] - tm[6]
    pob, pob_s = gb * dr, np.sqrt(dr**2 * gb_s**2 + gb**2 * (xs[0] ** 2 + sr**2))
    inv, inv_s = 1.0 / ca, ca_s / ca**2  # UReal's (1, 0).divideBy(C_air): σ = σ_C / C²
    tpb, tpb_s = pth - pob, np.hypot(pth_s, pob_s)
    assert om[0] == om0[0]  # the means do not see σ
    np.testing.assert_allclose(om[0], inv * tpb, rtol=1e-14)
    np.testing.assert_allclose(os_[0], np.sqrt(tpb**2 * inv_s**2 + inv**2 * tpb_s**2), rtol=1e-12)
    assert os_[0] > os0[0] and os_[1] == os0[1]  # dTh/dt does not read T_room


def test_the_twin_with_a_random_room_temperature_is_less_certain(tmp_path: Path) -> None:
    text = textwrap.dedent(
        """
        name = "room"
        runs = 2
        duration_s = 300.0
        approaches = ["UADT"]
        [plant]
        model = "paper"
        [plant.twin_sigma]
        t_room_c = 0.289
        """
    )
    (tmp_path / "room.toml").write_text(text, encoding="utf-8")
    (e,) = spec.load(tmp_path / "room.toml")
    msc = e.scenario.build()  # type: ignore[union-attr]
    assert msc.model.twin_sigmas()[6] == 0.289
    crisp = model_loop.ModelScenario(from_preset(plants.paper()), 300.0, msc.reliability_limit)
    a = approach("UADT")
    room, base = (
        model_loop.run_model(s, "UADT", a.code, None, np.arange(2), 5, None, True, stepwise=True) for s in (msc, crisp)
    )
    np.testing.assert_array_equal(room.model_t, base.model_t)
    assert (room.sigma_model[:, 1:] > base.sigma_model[:, 1:]).all()
