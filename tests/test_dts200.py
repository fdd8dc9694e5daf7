"""Several outputs and actuators: the DTS200 three-tank, the command code, per-output fusion,
resets and detection, and the Kalman filters' vector update against filterpy."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from twinbench import cli
from twinbench.baselines.model_filters import BatchEKF, BatchUKF, FilterState, make_vkf
from twinbench.core.errors import TwinbenchError
from twinbench.engines import model_loop
from twinbench.engines.model_scenario import ModelScenario, default_scenario
from twinbench.estimators import approaches
from twinbench.estimators.base import PlantInputs
from twinbench.estimators.model_linear import ModelLinearTwin
from twinbench.system import model_kernels as mk
from twinbench.system import tanks
from twinbench.system.expr import define
from twinbench.system.model import Actuator, Output, PlantModel

EXPERIMENT = Path(__file__).resolve().parents[1] / "benchmarks" / "experiments" / "dts200_nominal.toml"


@pytest.fixture(scope="module")
def dts() -> PlantModel:
    return tanks.dts200()


def short(m: PlantModel, duration_s: float = 240.0, fault: str | None = None) -> ModelScenario:
    sc = default_scenario(m, fault)
    return dataclasses.replace(sc, duration_s=duration_s, fault_start_s=min(sc.fault_start_s, duration_s / 2))


def test_the_dts200_has_three_outputs_and_two_actuators(dts: PlantModel) -> None:
    assert [o.name for o in dts.output_list] == ["h1", "h2", "h3"]
    assert dts.output_states == (0, 1, 2)
    assert [(a.name, a.output, a.lower, a.upper) for a in dts.actuator_list] == [
        ("pump1", "h1", 0.40, 0.50),
        ("pump2", "h3", 0.20, 0.30),
    ]
    assert [dts.actuator_output(k) for k in range(2)] == [0, 2]
    assert not dts.single_channel and tanks.three_tank().single_channel


def test_the_command_code_carries_each_pump_as_a_bit(dts: PlantModel) -> None:
    raising = np.array([[False, False], [True, False], [False, True], [True, True]])
    assert dts.command_code(raising).tolist() == [0.0, 1.0, 2.0, 3.0]
    valve = tanks.water_tank()  # one actuator that lowers its output: the code is command()
    r = np.array([[True], [False]])
    assert np.array_equal(valve.command_code(r), valve.command(r[:, 0]))


def test_each_pump_adds_its_own_flow_to_its_own_tank(dts: PlantModel) -> None:
    """(D1): switching pump k on changes only its tank's derivative, by Q_k / A (closed form)."""
    th = dts.truth_params()
    x = np.array([[0.45, 0.35, 0.25]] * 4)
    d = mk.rhs_batch(dts, x, np.array([0.0, 1.0, 2.0, 3.0]), np.tile(th, (4, 1)))
    area, q1, q2 = th[0], th[5], th[6]
    assert d[1] - d[0] == pytest.approx([q1 / area, 0.0, 0.0], rel=1e-12, abs=1e-15)
    assert d[2] - d[0] == pytest.approx([0.0, 0.0, q2 / area], rel=1e-12, abs=1e-15)
    assert d[3] - d[0] == pytest.approx([q1 / area, 0.0, q2 / area], rel=1e-12, abs=1e-15)


def test_analytic_jacobians_of_a_two_actuator_rhs_match_differences(dts: PlantModel) -> None:
    rhs = dts.rhs
    x = np.array([[0.45, 0.35, 0.25], [0.41, 0.30, 0.22]])
    th = np.tile(dts.twin_params(), (2, 1))
    for code in (0.0, 1.0, 2.0, 3.0):
        c = np.full(2, code)
        f, jx, _ = rhs.jacobians(x, c, th)
        assert np.allclose(f, mk.rhs_batch(dts, x, c, th), rtol=1e-13, atol=0.0)
        for j in range(3):
            e = np.zeros(3)
            e[j] = 1e-7
            num = (mk.rhs_batch(dts, x + e, c, th) - mk.rhs_batch(dts, x - e, c, th)) / 2e-7
            assert np.allclose(jx[:, :, j], num, rtol=1e-5, atol=1e-9)


def test_stuck_command_replaces_only_the_stuck_bits() -> None:
    sc = mk.stuck_command.py_func
    assert sc(3.0, 0.0, 2) == 1.0  # pump 2 stuck off, pump 1 as commanded
    assert sc(1.0, 2.0, 2) == 3.0  # pump 2 stuck on
    assert sc(0.0, 1.0, 1) == 1.0 and sc(1.0, 0.0, 1) == 0.0  # one actuator: the stuck command


def test_a_stuck_pump2_keeps_tank3_draining(dts: PlantModel) -> None:
    sc = dataclasses.replace(default_scenario(dts, "stuck-pump2"), duration_s=400.0, fault_start_s=100.0)
    tr = model_loop.run(sc, approaches.approach("GT"), 2, 0)
    pump2 = tr.channels[0]
    after = sc.tick_times_s >= 101.0
    h3 = pump2.true_t[:, after]
    assert np.all(np.diff(h3, axis=1) < 0.0)  # pump 2 never delivers, whatever its controller says
    assert pump2.command[:, after].any()  # ... and it does command it on
    assert not np.all(np.diff(tr.true_t[:, after], axis=1) < 0.0)  # pump 1 still cycles tank 1


@pytest.mark.parametrize("name", ["GT", "PT", "UAPT", "UADT", "MDTS", "MDTS-L", "EKF", "UKF"])
def test_every_approach_runs_both_controllers(dts: PlantModel, name: str) -> None:
    sc = short(dts)
    tr = model_loop.run(sc, approaches.approach(name), 2, 3)
    assert tr.actuator == "pump1" and [c.actuator for c in tr.channels] == ["pump2"]
    for ch, (lo, hi) in zip((tr, *tr.channels), ((0.40, 0.50), (0.20, 0.30)), strict=True):
        # each pump switches on; not UADT's: its twin's σ grows by dt² per 1 ms step (the paper's
        # numerical-error term, 1 mm/s here), so P(h ≤ lower) does not reach 0.95 in these 240 s
        assert ch.command.any() == (name != "UADT")
        px = ch.perceived_t
        on = (ch.command[:, 1:] == 1) & (ch.command[:, :-1] == 0)
        off = (ch.command[:, 1:] == 0) & (ch.command[:, :-1] == 1)
        if name in ("GT", "PT"):  # classical bang-bang on the perceived level of its own tank
            assert np.all(px[:, 1:][on] <= lo) and np.all(px[:, 1:][off] >= hi)
    if name in ("UADT", "MDTS"):
        assert np.all(np.isfinite(tr.final_twin_sigma))


def test_mdts_resets_each_output_on_its_own(dts: PlantModel) -> None:
    """With the limit above h1's and h3's σ but below h2's, only h2 resets: its σ stays bounded."""
    sc = short(dts, 120.0)
    tr = model_loop.run(sc, approaches.approach("UADT"), 1, 0)
    assert tr.syncs.sum() == 0
    sig = tr.final_twin_sigma[0]
    limit = float(np.sqrt(sig[0] * sig[1]))  # between h1's final σ (0.002 start) and h2's (0.005 start)
    assert sig[0] < limit < sig[1]
    sc2 = dataclasses.replace(sc, reliability_limit=limit)
    md = model_loop.run(sc2, approaches.approach("MDTS"), 1, 0)
    assert md.syncs.sum() > 0
    assert md.final_twin_sigma[0, 1] <= limit + 1e-9
    never = dataclasses.replace(sc, reliability_limit=1.0)
    assert model_loop.run(never, approaches.approach("MDTS"), 1, 0).syncs.sum() == 0


def test_the_stepwise_loop_is_the_only_one_for_several_outputs(dts: PlantModel) -> None:
    sc = short(dts, 60.0)
    a = model_loop.run_model(sc, "MDTS", approaches.approach("MDTS").code, None, np.arange(2), 5)
    b = model_loop.run_model(sc, "MDTS", approaches.approach("MDTS").code, None, np.arange(2), 5, stepwise=True)
    assert np.array_equal(a.perceived_t, b.perceived_t) and np.array_equal(a.syncs, b.syncs)


def _prior(n_x: int, rng: np.random.Generator) -> FilterState:
    a = rng.normal(size=(n_x, n_x)) * 1e-3
    p = a @ a.T + np.eye(n_x) * 1e-6
    return FilterState(np.array([[0.45, 0.35, 0.25]]), p[None, :, :])


def test_the_ekf_vector_update_is_filterpys(dts: PlantModel) -> None:
    rng = np.random.default_rng(4)
    prior = _prior(3, rng)
    y = np.array([[0.452, 0.347, 0.251]])
    post, est = BatchEKF(dts).update(prior, y)
    ref = ExtendedKalmanFilter(dim_x=3, dim_z=3)
    ref.x, ref.P, ref.R = prior.x[0][:, None].copy(), prior.p[0].copy(), np.eye(3) * dts.sigma_reading**2
    ref.update(y[0][:, None], HJacobian=lambda _x: np.eye(3), Hx=lambda x: x)
    assert np.allclose(post.x[0], ref.x[:, 0], rtol=1e-12, atol=0.0)
    assert np.allclose(post.p[0], ref.P, rtol=1e-9, atol=1e-20)
    assert est.x.shape == (1, 3) and np.allclose(est.innovation_var[0], np.diag(ref.S), rtol=1e-12)


def test_the_ukf_vector_update_is_filterpys(dts: PlantModel) -> None:
    rng = np.random.default_rng(5)
    prior = _prior(3, rng)
    y = np.array([[0.452, 0.347, 0.251]])
    _, est = BatchUKF(dts).step(prior, y, PlantInputs(command=np.zeros(1)), 0.0)
    pts = MerweScaledSigmaPoints(3, alpha=0.5, beta=2.0, kappa=0.0)
    ref = UnscentedKalmanFilter(dim_x=3, dim_z=3, dt=1.0, fx=lambda x, dt: x, hx=lambda x: x, points=pts)
    ref.x, ref.P, ref.R = prior.x[0].copy(), prior.p[0].copy(), np.eye(3) * dts.sigma_reading**2
    ref.sigmas_f = pts.sigma_points(ref.x, ref.P)
    ref.update(y[0])
    assert np.allclose(est.x[0], ref.x, rtol=1e-12, atol=0.0)
    assert np.allclose(est.sigma[0] ** 2, np.diag(ref.P), rtol=1e-9)


def test_the_linear_twin_resets_only_outputs_past_the_limit(dts: PlantModel) -> None:
    twin = ModelLinearTwin(dts, True, reliability_limit=0.003)
    state = twin.init(1)
    state.cov[0, 1, 1] = 0.01**2  # h2 unreliable, h1 and h3 not
    y = np.array([[0.43, 0.34, 0.23]])
    new, est = twin.step(state, y, PlantInputs(command=np.zeros(1)), 0.0)
    assert est.synced.tolist() == [True]
    assert new.mean[0, 0] == state.mean[0, 0] and new.mean[0, 2] == state.mean[0, 2]
    assert new.mean[0, 1] != state.mean[0, 1] and new.cov[0, 1, 1] < 0.01**2
    assert est.x.shape == (1, 3)


def test_a_one_output_trigger_is_refused_on_three(dts: PlantModel) -> None:
    with pytest.raises(TwinbenchError, match="VKF triggers on one output; plant dts200 has 3"):
        make_vkf(dts)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"actuators": (Actuator("pump1", "h1", 0.40, 0.50), Actuator("pump2", "h9", 0.2, 0.3))},
            "unknown output 'h9'",
        ),
        ({"outputs": (Output("h1", 0), Output("h1", 1))}, "repeat a name"),
        ({"outputs": (Output("h3", 2), Output("h1", 0))}, "first output must read measured=0"),
        (
            {"actuators": (Actuator("pump1", "h1", 0.41, 0.50), Actuator("pump2", "h3", 0.2, 0.3))},
            "first actuator must be pump1",
        ),
    ],
)
def test_bad_outputs_and_actuators_are_one_line(dts: PlantModel, change: dict[str, object], message: str) -> None:
    with pytest.raises(TwinbenchError, match=message):
        dataclasses.replace(dts, **change)


def test_n_u_must_be_a_whole_number() -> None:
    with pytest.raises(TwinbenchError, match="n_u must be a whole number"):
        define("bad_nu", lambda x, c, th: [x[0]], n_x=1, n_theta=1, n_u=0)


def test_the_experiment_file_writes_each_pumps_switches(tmp_path: Path) -> None:
    text = EXPERIMENT.read_text(encoding="utf-8").replace("runs = 20", "runs = 2").replace("1200.0", "200.0")
    path = tmp_path / "dts.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "r"
    assert cli.main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    with (out / "switch_errors.csv").open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["actuator"] for r in rows} == {"pump1", "pump2"}
    assert {r["approach"] for r in rows} == {"PT", "UAPT", "MDTS", "MDTS-L", "EKF", "UKF"}  # UADT: no switch
    with (out / "runs.csv").open(encoding="utf-8") as fh:
        runs = list(csv.DictReader(fh))
    # the runs' switch counts are both pumps' switches
    for r in runs:
        n = sum(1 for s in rows if s["approach"] == r["approach"] and s["run"] == r["run"])
        assert float(r["switches"]) == n
