"""VKF / IKF / PKF: the limits (every tick = BKF, never = open loop) and hand-made triggers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import truncnorm

from twinbench.baselines import batch_kf
from twinbench.baselines import model as mdl
from twinbench.baselines import triggered_kf as tk
from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness
from twinbench.estimators.approaches import APPROACHES
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario

RUNS = 3
SEED = 5


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return paper_scenario(plants.paper(), 150.0)


@pytest.fixture(scope="module")
def bkf_trace(scenario: Scenario) -> harness.Trace:
    return harness.run(scenario, APPROACHES["BKF"], RUNS, SEED)


def closed_loop(scenario: Scenario, est: tk.TriggeredKF) -> harness.Trace:
    return harness.run_tick(scenario, est, np.arange(RUNS), SEED)


@pytest.mark.parametrize(
    "make",
    [
        lambda s: tk.vkf(s, 0.0),
        lambda s: tk.ikf(s, 0.0),
        lambda s: tk.pkf(s, 1),
        lambda s: tk.ikf(s, 0.0, no_news_update=True),
    ],
    ids=["VKF-0", "IKF-0", "PKF-1", "IKF-0-no-news"],
)
def test_threshold_zero_is_the_per_step_kf(scenario: Scenario, bkf_trace: harness.Trace, make) -> None:
    tr = closed_loop(scenario, make(scenario))
    for f in (
        "perceived_t",
        "perceived_sigma",
        "command",
        "model_t",
        "sigma_model",
        "innovation_var",
        "syncs",
        "true_t",
    ):
        assert np.array_equal(getattr(tr, f), getattr(bkf_trace, f)), f
    assert tr.syncs.all()


def open_loop(scenario: Scenario, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The BKF's prediction alone under the held commands: T and σ_T at every tick."""
    kf = batch_kf.make_batch_kf(scenario)
    x, p = kf.init(command.shape[0])
    ts, ss = [], []
    for k in range(command.shape[1]):
        if k > 0:
            x, p = batch_kf.predict(x, p, kf.model.inputs(command[:, k - 1].astype(float)), kf.model)
        ts.append(x[:, 0].copy())
        ss.append(np.sqrt(p[:, 0, 0]))
    return np.stack(ts, axis=1), np.stack(ss, axis=1)


@pytest.mark.parametrize(
    "make",
    [
        lambda s: tk.vkf(s, math.inf),
        lambda s: tk.ikf(s, math.inf),
        lambda s: tk.pkf(s, 10**6),
        lambda s: tk.ikf(s, math.inf, no_news_update=True),
    ],
    ids=["VKF-inf", "IKF-inf", "PKF-long", "IKF-inf-no-news"],
)
def test_infinite_threshold_is_open_loop(scenario: Scenario, make) -> None:
    tr = closed_loop(scenario, make(scenario))
    assert tr.syncs.sum() == 0
    assert np.array_equal(tr.perceived_t, tr.model_t)
    assert np.array_equal(tr.perceived_sigma, tr.sigma_model)
    t, s = open_loop(scenario, tr.command)
    assert np.array_equal(tr.perceived_t, t)
    assert np.array_equal(tr.perceived_sigma, s)


def hand_model(scenario: Scenario, x0: float, p0: float, q: float, r: float) -> batch_kf.BatchKF:
    """A BKF on a hand-made model: F = I, B = 0, no parameter noise, Q = q I, R = r (so P₀₀ evolves as
    predict: P + q, update: P R / (P + R))."""
    z = np.zeros((6, 2, 2))
    m = mdl.LinearModel(
        dt_s=3.0,
        f=np.eye(2),
        b=np.zeros((2, 2)),
        df=z,
        db=z,
        theta_var=np.zeros(6),
        q_model=q * np.eye(2),
        r_c2=r,
        x0=np.array([x0, x0]),
        p0=p0 * np.eye(2),
        t_room_c=20.0,
        param_noise=False,
    )
    return batch_kf.BatchKF(scenario, mdl.KFConfig(), m)


def drive(est: tk.TriggeredKF, readings: list[float], interval_s: float = 3.0) -> list:
    state = est.init(1)
    out = []
    for k, y in enumerate(readings):
        state, e = est.step(state, np.array([y]), np.zeros(1), 0.0 if k == 0 else interval_s)
        out.append(e)
    return out


def test_vkf_hand_made_variance_sequence(scenario: Scenario) -> None:
    # P0 = 1, q = 1, R = 1, threshold 1.7: priors 1, 2 (update -> 2/3), 1.667, 2.667 (-> 0.727),
    # 1.727 (-> 0.633), 1.633, 2.633 (-> 0.725), 1.725 (-> 0.633), 1.633
    est = tk.TriggeredKF(hand_model(scenario, 0.0, 1.0, 1.0, 1.0), tk.VKFConfig(1.7), "VKF")
    es = drive(est, [0.3] * 9)
    assert [bool(e.synced[0]) for e in es] == [False, True, False, True, True, False, True, True, False]
    np.testing.assert_allclose(
        [e.prior_sigma[0] ** 2 for e in es][:5], [1.0, 2.0, 5 / 3, 8 / 3, 1 + 8 / 11], rtol=1e-12
    )
    for e in es:
        np.testing.assert_allclose(e.innovation_var, e.prior_sigma**2 + 1.0, rtol=1e-12)
        if not e.synced[0]:
            assert e.x[0] == e.prior_x[0] and e.sigma[0] == e.prior_sigma[0]


def test_ikf_hand_made_readings(scenario: Scenario) -> None:
    # F = I, x0 = 0, P0 = 1, q = 1, R = 1, δ = 0.5. Tick 2: prior P 3, K = 3/4, x -> 0.525.
    est = tk.TriggeredKF(hand_model(scenario, 0.0, 1.0, 1.0, 1.0), tk.IKFConfig(0.5), "IKF")
    es = drive(est, [0.2, -0.3, 0.7, 0.9, -0.1, 0.3])
    assert [bool(e.synced[0]) for e in es] == [False, False, True, False, True, False]
    assert es[2].x[0] == pytest.approx(0.525, abs=1e-12)
    assert es[3].prior_x[0] == pytest.approx(0.525, abs=1e-12)


def test_pkf_hand_made_ticks(scenario: Scenario) -> None:
    est = tk.TriggeredKF(hand_model(scenario, 0.0, 1.0, 1.0, 1.0), tk.PKFConfig(3), "PKF")
    es = drive(est, [0.0] * 10)
    assert [k for k, e in enumerate(es) if e.synced[0]] == [2, 5, 8]


def test_sync_counts_in_closed_loop(scenario: Scenario) -> None:
    tr = harness.run(scenario, APPROACHES["PKF"], 2, SEED)
    n = scenario.n_ticks
    assert tr.syncs.sum(axis=1).tolist() == [n // 10] * 2
    assert tr.syncs[:, 9].all() and not tr.syncs[:, :9].any()
    tr = harness.run(scenario, APPROACHES["IKF"], 2, SEED)
    innov = np.abs(tr.reading - tr.model_t)
    assert np.array_equal(tr.syncs.astype(bool), innov >= tk.IKFConfig().delta_c)
    tr = harness.run(scenario, APPROACHES["VKF"], 2, SEED)
    assert np.array_equal(tr.syncs.astype(bool), tr.sigma_model**2 >= tk.VKFConfig().threshold_c2)


@pytest.mark.parametrize("d", [0.05, 0.3, 1.0, 2.0, 4.0])
def test_no_news_beta_is_truncated_normal_variance(d: float) -> None:
    assert tk.no_news_beta(np.array([d]))[0] == pytest.approx(1.0 - truncnorm(-d, d).var(), rel=1e-9)


def test_no_news_beta_limits() -> None:
    b = tk.no_news_beta(np.array([0.0, 1e-8, 40.0, math.inf]))
    assert b[0] == 1.0 and b[1] == pytest.approx(1.0) and b[2] == 0.0 and b[3] == 0.0
    grid = np.linspace(0.0, 10.0, 201)
    assert np.all(np.diff(tk.no_news_beta(grid)) <= 0)


def test_no_news_update_shrinks_variance_only(scenario: Scenario) -> None:
    plain = tk.TriggeredKF(hand_model(scenario, 0.0, 1.0, 1.0, 1.0), tk.IKFConfig(0.5), "IKF")
    news = tk.TriggeredKF(hand_model(scenario, 0.0, 1.0, 1.0, 1.0), tk.IKFConfig(0.5, True), "IKF")
    readings = [0.2, -0.3]
    ep, en = drive(plain, readings), drive(news, readings)
    # tick 0: prior P 1, S 2, δ_n = 0.5/√2; P = 1 − β(δ_n) · 1/2; x unchanged, not a sync
    beta = tk.no_news_beta(np.array([0.5 / math.sqrt(2.0)]))[0]
    assert not en[0].synced[0] and en[0].x[0] == 0.0
    assert en[0].sigma[0] ** 2 == pytest.approx(1.0 - beta / 2.0, rel=1e-12)
    assert ep[0].sigma[0] ** 2 == 1.0
    assert en[1].prior_sigma[0] ** 2 == pytest.approx(2.0 - beta / 2.0, rel=1e-12)
    assert en[1].sigma[0] < ep[1].sigma[0]


def test_factories_and_registration(scenario: Scenario) -> None:
    for name, cfg in (("VKF", tk.VKFConfig()), ("IKF", tk.IKFConfig()), ("PKF", tk.PKFConfig())):
        est = APPROACHES[name].make_estimator(scenario)
        assert isinstance(est, tk.TriggeredKF) and est.name == name and est.trigger == cfg
        assert tk.build(name, scenario, tk.TriggerSettings()).trigger == cfg
    s = tk.TriggerSettings(vkf_threshold_c2=0.05, ikf_delta_c=0.7, pkf_period_ticks=4)
    assert tk.build("VKF", scenario, s).trigger.threshold_c2 == 0.05
    assert tk.build("IKF", scenario, s).trigger.delta_c == 0.7
    assert tk.build("PKF", scenario, s).trigger.period_ticks == 4
    with pytest.raises(TwinbenchError):
        tk.build("BKF", scenario, s)


@pytest.mark.parametrize(
    "bad",
    [
        lambda: tk.VKFConfig(-1.0),
        lambda: tk.VKFConfig(float("nan")),
        lambda: tk.IKFConfig(-0.1),
        lambda: tk.PKFConfig(0),
        lambda: tk.PKFConfig(2.5),
        lambda: tk.PKFConfig(True),
        lambda: tk.TriggerSettings(pkf_period_ticks=0),
    ],
)
def test_bad_configs_are_one_line_errors(bad) -> None:
    with pytest.raises(TwinbenchError):
        bad()


def test_vkf_fused_output_is_the_update_state_only_at_syncs() -> None:
    """VKF-F: output = the update with the current reading every tick; state as the VKF's."""
    import dataclasses as _dc

    import numpy as _np

    from twinbench.baselines import batch_kf as _bkf
    from twinbench.baselines import triggered_kf as _tk
    from twinbench.engines import harness as _h
    from twinbench.system import plants as _p

    sc = _h.paper_scenario(_p.paper(), 300.0)
    plain = _tk.vkf(sc, 0.03)
    fused = _dc.replace(plain, fuse_output=True, name="VKF-F")
    rng = _np.random.default_rng(4)
    s_plain, s_fused = plain.init(3), fused.init(3)
    heater = _np.ones(3)
    for k in range(40):
        reading = 20.0 + 0.5 * k + rng.normal(0.0, 0.2, 3)
        interval = 0.0 if k == 0 else 3.0
        prior_x, prior_p = s_fused.x, s_fused.p
        if interval > 0:
            m = fused.kf.model_for(interval)
            prior_x, prior_p = _bkf.predict(prior_x, prior_p, m.inputs(heater), m)
        x_up, p_up, _ = _bkf.update(prior_x, prior_p, reading, fused.kf.model.r_c2)
        s_plain, e_plain = plain.step(s_plain, reading, heater, interval)
        s_fused, e_fused = fused.step(s_fused, reading, heater, interval)
        assert _np.array_equal(s_plain.x, s_fused.x) and _np.array_equal(s_plain.p, s_fused.p)
        assert _np.array_equal(e_plain.synced, e_fused.synced)
        assert _np.array_equal(e_fused.x, x_up[:, 0])
        assert _np.array_equal(e_fused.sigma, _np.sqrt(p_up[:, 0, 0]))


def test_vkf_fused_with_threshold_zero_is_the_bkf() -> None:
    import numpy as _np

    from twinbench.baselines import triggered_kf as _tk
    from twinbench.engines import harness as _h
    from twinbench.estimators.approaches import approach as _approach
    from twinbench.system import plants as _p

    sc = _h.paper_scenario(_p.paper(), 600.0)
    a = _h.run_tick(sc, _tk.vkf_fused(sc, 0.0), _np.arange(3), 2)
    b = _h.run(sc, _approach("BKF"), 3, 2)
    for f in ("perceived_t", "perceived_sigma", "command", "syncs"):
        assert _np.array_equal(getattr(a, f), getattr(b, f)), f
