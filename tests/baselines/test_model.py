"""twinbench.baselines.model: ZOH matrices, their parameter derivatives, Q_param and P0."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from twinbench.baselines import model as mdl
from twinbench.system import plants
from twinbench.system.plants import IncubatorParams
from twinbench.system.scenario import paper_scenario


def augmented_expm(p: IncubatorParams, dt: float) -> np.ndarray:
    a, b = plants.continuous_matrices(p)
    m = np.zeros((4, 4))
    m[:2, :2] = a
    m[:2, 2:] = b
    return scipy.linalg.expm(m * dt)


@pytest.mark.parametrize("preset", ["paper", "incubator"])
@pytest.mark.parametrize("dt", [0.5, 3.0, 10.0])
def test_f_b_equal_expm_of_augmented_matrix(preset: str, dt: float) -> None:
    pre = plants.preset(preset)
    m = mdl.build(paper_scenario(pre), dt_s=dt)
    e = augmented_expm(pre.twin, dt)
    np.testing.assert_allclose(m.f, e[:2, :2], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(m.b, e[:2, 2:], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("preset", ["paper", "incubator"])
def test_parameter_derivatives_match_central_differences(preset: str) -> None:
    pre = plants.preset(preset)
    dt = pre.control_period_s
    df, db = mdl.discrete_derivatives(pre.twin, dt)
    theta = pre.twin.as_array()
    for i in range(6):
        h = 1e-6 * theta[i]
        up, dn = theta.copy(), theta.copy()
        up[i] += h
        dn[i] -= h
        fu, bu = plants.zoh_matrices(IncubatorParams(*up), dt)
        fd, bd = plants.zoh_matrices(IncubatorParams(*dn), dt)
        scale = max(np.abs(df[i]).max(), np.abs(db[i]).max())
        np.testing.assert_allclose(df[i], (fu - fd) / (2 * h), atol=1e-6 * scale)
        np.testing.assert_allclose(db[i], (bu - bd) / (2 * h), atol=1e-6 * scale)


def test_jacobian_is_linearisation_of_the_step() -> None:
    """J δ ≈ [F(θ+δ) − F(θ)] x + [B(θ+δ) − B(θ)] u for a small δ (M2)."""
    pre = plants.paper()
    m = mdl.build(paper_scenario(pre))
    x = np.array([[44.0, 70.0]])
    u = m.inputs(np.array([1.0]))
    delta = 1e-3 * pre.twin_sigma.as_array()
    f2, b2 = plants.zoh_matrices(IncubatorParams(*(pre.twin.as_array() + delta)), m.dt_s)
    exact = x @ (f2 - m.f).T + u @ (b2 - m.b).T
    np.testing.assert_allclose(m.jacobian(x, u)[0] @ delta, exact[0], rtol=1e-4)


@pytest.mark.parametrize("preset", ["paper", "incubator"])
@pytest.mark.parametrize("scale,q", [(1.0, 0.0), (1.0, 1e-4), (10.0, 0.0), (0.0, 1e-4)])
def test_q_is_symmetric_positive_semidefinite(preset: str, scale: float, q: float) -> None:
    cfg = mdl.KFConfig(q_model_t_c2=q, q_model_th_c2=q, param_sigma_scale=scale)
    m = mdl.build(paper_scenario(plants.preset(preset)), cfg)
    rng = np.random.default_rng(1)
    x = np.column_stack([rng.uniform(0.0, 80.0, 500), rng.uniform(0.0, 150.0, 500)])
    qm = m.q(x, m.inputs(rng.integers(0, 2, 500)))
    size = np.maximum(1.0, np.abs(qm).max(axis=(1, 2)))
    np.testing.assert_allclose(qm, np.swapaxes(qm, 1, 2), rtol=0, atol=1e-15 * size.max())
    assert np.all(np.linalg.eigvalsh(qm).min(axis=1) >= -1e-12 * size)
    assert np.all(qm[:, 0, 0] >= q) and np.all(qm[:, 1, 1] >= q)
    if scale > 0:
        assert np.all(np.linalg.eigvalsh(qm).max(axis=1) > q)


def test_q_without_param_noise_is_q_model() -> None:
    cfg = mdl.KFConfig(q_model_t_c2=0.02, q_model_th_c2=0.03, param_noise=False)
    m = mdl.build(paper_scenario(plants.paper()), cfg)
    qm = m.q(np.array([[40.0, 60.0], [30.0, 30.0]]), m.inputs(np.array([1.0, 0.0])))
    np.testing.assert_array_equal(qm, np.broadcast_to(np.diag([0.02, 0.03]), (2, 2, 2)))


def test_initial_state_and_floor() -> None:
    pre = plants.paper()
    m = mdl.build(paper_scenario(pre))
    np.testing.assert_array_equal(m.x0, [20.01, 20.01])
    np.testing.assert_allclose(np.diag(m.p0), [0.006**2, 0.006**2])
    exact = dataclasses.replace(pre, twin_initial=plants.InitialState(21.0, 21.0))
    m0 = mdl.build(paper_scenario(exact), mdl.KFConfig(p0_floor_c2=1e-6))
    np.testing.assert_array_equal(np.diag(m0.p0), [1e-6, 1e-6])
    assert m.r_c2 == pytest.approx((0.5 / np.sqrt(3.0)) ** 2 / 2)
