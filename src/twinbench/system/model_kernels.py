"""Compiled building blocks on a :class:`~twinbench.system.model.PlantModel`'s right-hand sides.

Every function takes the plant's ``cfunc`` (crisp ``derivative`` or ``derivative_ureal``) as a
first-class function argument, so each is compiled once for all plants and cached (numba types the
argument by its signature, not by the function). Rows are runs (or sigma points, or Monte Carlo
samples): x (m, n_x), c (m,), theta (m, n_θ), all C-contiguous float64.

* forward Euler of the crisp model, x ← x + h f(x, c, θ), the one definition used by the true
  plant, the Kalman baselines, the linear twin and the Monte Carlo check: :func:`euler_rows`,
  and with the fault schedule of the true plant: :func:`advance_truth_rows`;
* one Euler step in UReal arithmetic (the paper's twin), x ± σ ← (x ± σ) + (f ± σ_f)·h, then the
  authors' numerical-error term added to every σ: :func:`ureal_euler`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from twinbench.core.arith import u_add, u_scale


@njit(cache=True, error_model="numpy")
def rhs_rows(f, x: np.ndarray, c: np.ndarray, theta: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """dx/dt for every row: (m, n_x)."""
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        f(x[i], c[i], theta[i], out[i])
    return out


@njit(cache=True, error_model="numpy")
def ureal_rhs_rows(  # type: ignore[no-untyped-def]
    fu, xm: np.ndarray, xs: np.ndarray, c: np.ndarray, tm: np.ndarray, ts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The UReal dx/dt (means, σ's) for every row: two (m, n_x) arrays."""
    om = np.empty_like(xm)
    os = np.empty_like(xm)
    for i in range(xm.shape[0]):
        fu(xm[i], xs[i], c[i], tm[i], ts[i], om[i], os[i])
    return om, os


@njit(cache=True, error_model="numpy")
def sigma_zero_rows(f, fu, x: np.ndarray, c: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """dx/dt for every row by the crisp ``f`` and by the UReal ``fu`` with every σ zero (its means):
    the load-time check of :func:`twinbench.system.model.check_derivatives`, one compiled call."""
    crisp = np.empty_like(x)
    mean = np.empty_like(x)
    sx = np.zeros(x.shape[1])
    st = np.zeros(theta.shape[1])
    so = np.empty(x.shape[1])
    for i in range(x.shape[0]):
        f(x[i], c[i], theta[i], crisp[i])
        fu(x[i], sx, c[i], theta[i], st, mean[i], so)
    return crisp, mean


@njit(cache=True, error_model="numpy")
def euler_rows(f, x: np.ndarray, c: np.ndarray, theta: np.ndarray, n_steps: int, h: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """``n_steps`` forward-Euler steps of every row, command and parameters held: (m, n_x)."""
    m, nx = x.shape
    out = x.copy()
    d = np.empty(nx)
    for i in range(m):
        xi = out[i]
        for _ in range(n_steps):
            f(xi, c[i], theta[i], d)
            for j in range(nx):
                xi[j] = xi[j] + h * d[j]
    return out


@njit(cache=True, inline="always", error_model="numpy")
def euler_chain_step(
    a: np.ndarray,
    b: np.ndarray,
    act: np.ndarray,
    h: float,
    f: np.ndarray,
    g: np.ndarray,
    tf: np.ndarray,
    tg: np.ndarray,
) -> None:
    """One Euler step of the one-tick map's Jacobians, in place: F ← (I + h A) F and
    G ← (I + h A) G + h B[:, act] (A = ∂f/∂x, B = ∂f/∂θ at the step's own state; ``tf``, ``tg`` scratch)."""
    nx = f.shape[0]
    na = act.shape[0]
    for i in range(nx):
        for j in range(nx):
            acc = f[i, j]
            for k in range(nx):
                acc += h * a[i, k] * f[k, j]
            tf[i, j] = acc
        for j in range(na):
            acc = g[i, j] + h * b[i, act[j]]
            for k in range(nx):
                acc += h * a[i, k] * g[k, j]
            tg[i, j] = acc
    for i in range(nx):
        for j in range(nx):
            f[i, j] = tf[i, j]
        for j in range(na):
            g[i, j] = tg[i, j]


@njit(cache=True, error_model="numpy")
def euler_jacobian_rows(  # type: ignore[no-untyped-def]
    fj, x: np.ndarray, c: np.ndarray, theta: np.ndarray, act: np.ndarray, n_steps: int, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Φ, F, G) of ``n_steps`` forward-Euler steps at every row by the chain rule on the analytic
    Jacobians ``fj`` (:data:`twinbench.system.model.JACOBIAN_SIG`): Φ (m, n_x) the same bits as
    :func:`euler_rows`, F = ∂Φ/∂x (m, n_x, n_x), G = ∂Φ/∂θ[act] (m, n_x, len(act))."""
    m, nx = x.shape
    na = act.shape[0]
    phi = x.copy()
    big_f = np.zeros((m, nx, nx))
    big_g = np.zeros((m, nx, na))
    d = np.empty(nx)
    a = np.empty((nx, nx))
    b = np.empty((nx, theta.shape[1]))
    tf = np.empty((nx, nx))
    tg = np.empty((nx, na))
    for r in range(m):
        xr = phi[r]
        for i in range(nx):
            big_f[r, i, i] = 1.0
        for _ in range(n_steps):
            fj(xr, c[r], theta[r], d, a, b)
            euler_chain_step(a, b, act, h, big_f[r], big_g[r], tf, tg)
            for j in range(nx):
                xr[j] = xr[j] + h * d[j]
    return phi, big_f, big_g


@njit(cache=True, inline="always", error_model="numpy")
def stuck_command(c: float, stuck_cmd: float, stuck_mask: int) -> float:
    """The command code c (Σ_k 2^k u_k) with the actuators of the bits ``stuck_mask`` replaced by
    those of ``stuck_cmd``; for one actuator (mask 1) it is ``stuck_cmd``."""
    return float((int(c) & ~stuck_mask) | (int(stuck_cmd) & stuck_mask))


@njit(cache=True, error_model="numpy")
def advance_truth_rows(  # type: ignore[no-untyped-def]
    f,
    x: np.ndarray,
    c: np.ndarray,
    theta: np.ndarray,
    change_steps: np.ndarray,
    change_params: np.ndarray,
    stuck_step: int,
    stuck_cmd: float,
    stuck_mask: int,
    k0: int,
    n_steps: int,
    h: float,
) -> None:
    """The true plant of every run over solver steps k0 .. k0 + n_steps − 1, in place.

    From step ``change_steps[q]`` on run r's parameters are ``change_params[r, q]`` (else
    ``theta[r]``); from ``stuck_step`` on (−1: never) the actuators of the bits ``stuck_mask`` of
    the command code are those of ``stuck_cmd`` whatever ``c`` (:func:`stuck_command`).
    """
    nx = x.shape[1]
    nq = change_steps.shape[0]
    d = np.empty(nx)
    for r in range(x.shape[0]):
        xr = x[r]
        q = 0
        while q < nq and change_steps[q] <= k0:
            q += 1
        th = theta[r] if q == 0 else change_params[r, q - 1]
        for k in range(k0, k0 + n_steps):
            if q < nq and k >= change_steps[q]:
                th = change_params[r, q]
                q += 1
            cmd = stuck_command(c[r], stuck_cmd, stuck_mask) if (stuck_step >= 0 and k >= stuck_step) else c[r]
            f(xr, cmd, th, d)
            for j in range(nx):
                xr[j] = xr[j] + h * d[j]


@njit(cache=True, inline="always", error_model="numpy")
def ureal_euler(  # type: ignore[no-untyped-def]
    fu,
    xm: np.ndarray,
    xs: np.ndarray,
    c: float,
    tm: np.ndarray,
    ts: np.ndarray,
    h: float,
    numerical_error: float,
    dm: np.ndarray,
    ds: np.ndarray,
) -> None:
    """One Euler step of one twin in UReal arithmetic, in place (``dm``, ``ds``: scratch (n_x,))."""
    fu(xm, xs, c, tm, ts, dm, ds)
    for j in range(xm.shape[0]):
        ax, au = u_scale(dm[j], ds[j], h)
        xm[j], s = u_add(xm[j], xs[j], ax, au)
        xs[j] = s + numerical_error


@njit(cache=True, error_model="numpy")
def ureal_euler_rows(  # type: ignore[no-untyped-def]
    fu,
    xm: np.ndarray,
    xs: np.ndarray,
    c: np.ndarray,
    tm: np.ndarray,
    ts: np.ndarray,
    n_steps: int,
    h: float,
    numerical_error: float,
) -> None:
    """``n_steps`` UReal Euler steps of every row, in place (UADT's open-loop propagation)."""
    nx = xm.shape[1]
    dm = np.empty(nx)
    ds = np.empty(nx)
    for i in range(xm.shape[0]):
        xi, si, ti, ui, ci = xm[i], xs[i], tm[i], ts[i], c[i]
        for _ in range(n_steps):
            ureal_euler(fu, xi, si, ci, ti, ui, h, numerical_error, dm, ds)


def rhs_batch(model: object, x: np.ndarray, c: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """:func:`rhs_rows` of a :class:`~twinbench.system.model.PlantModel` (contiguous float copies)."""
    return rhs_rows(model.derivative, _c2(x), np.ascontiguousarray(c, dtype=float), _c2(theta))  # type: ignore[attr-defined]


def euler_batch(model: object, x: np.ndarray, c: np.ndarray, theta: np.ndarray, n_steps: int, h: float) -> np.ndarray:
    """:func:`euler_rows` of a plant model."""
    return euler_rows(
        model.derivative, _c2(x), np.ascontiguousarray(c, dtype=float), _c2(theta), int(n_steps), float(h)
    )  # type: ignore[attr-defined]


def advance(model: object, x: np.ndarray, command: np.ndarray, theta: np.ndarray, interval_s: float) -> np.ndarray:
    """The public helper for an estimator that steps its plant's model: the states ``x`` (n_runs,
    n_x) after ``interval_s`` of forward Euler at the model's solver step, each run's ``command``
    (n_runs,) and parameters ``theta`` (n_runs, n_θ) held — the true plant's own integrator
    (:func:`euler_rows`). ``interval_s`` must be a whole number of solver steps (≥ 0)."""
    h = float(model.solver_step_s)  # type: ignore[attr-defined]
    steps = float(interval_s) / h
    n = int(round(steps))
    if n < 0 or abs(steps - n) > 1e-9 * max(1.0, steps):
        from twinbench.core.errors import TwinbenchError

        raise TwinbenchError(f"interval_s={interval_s!r} is not a whole number (>= 0) of solver steps of {h:g} s")
    x2 = _c2(x)
    # C-ordered copies (``np.array`` of a broadcast is F-ordered: another type, another compile)
    c = np.broadcast_to(np.asarray(command, dtype=float), (x2.shape[0],)).copy(order="C")
    th = np.broadcast_to(np.asarray(theta, dtype=float), (x2.shape[0], np.shape(theta)[-1])).copy(order="C")
    return euler_batch(model, x2, c, th, n, h)


def _c2(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.atleast_2d(a), dtype=float)
