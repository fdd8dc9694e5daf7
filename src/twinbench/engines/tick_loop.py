"""The closed loop of the per-tick estimators on a plant model, compiled per plant: all ticks of all runs in one call.

The same loop as :func:`twinbench.engines.model_loop._run` (steps 1-5 of its module docstring) for
the built-in per-tick estimators of a :class:`~twinbench.system.model.PlantModel` —

* ``EKF`` (:class:`twinbench.baselines.model_filters.BatchEKF`), and the event-triggered VKF, IKF,
  PKF on it (:class:`~twinbench.baselines.model_filters.TriggeredEKF`, (T1), (T2), (T4));
* ``UKF`` (:class:`~twinbench.baselines.model_filters.BatchUKF`);
* ``UADT-L``, ``MDTS-L`` (:class:`twinbench.estimators.model_linear.ModelLinearTwin`, (G1)-(G2),
  (R1)-(R2)) —

with the true plant and its faults, the averaged sensor and its faults (:mod:`twinbench.core.arith`,
the same uniforms: :func:`twinbench.engines.harness.tick_uniforms`), the built-in detectors
(:func:`twinbench.detectors.base.detector_tick`) and the bang-bang controller inlined. Runs are
independent: each run's ticks are stepped in turn inside one compiled call, the blocks of runs
shared over numba's thread count (:func:`twinbench.engines.threads.run_split`; a serial ``nogil``
kernel compiles in a fraction of a ``parallel=True`` one's time). The plant's right-hand side is
a direct (inlined) call: :func:`kernel` writes a small module to
``<user cache>/kernels/tick_<key>.py`` naming the plant's cfunc's Python function as a global (the pattern of :func:`twinbench.engines.model_loop.specialised_kernel`), so numba caches
the kernel. Anything else (a plug-in estimator or detector, a plant whose functions are not
importable module globals) keeps the per-tick numpy loop, the reference this one is tested against.

Same operations in the same order as the numpy estimators: matrix products are sequential
fused multiply-adds (what OpenBLAS's small dgemm does: bit-identical up to 4 × 4 on the test
machine), the einsum sums sequential; the Cholesky factor and a few reductions of the UKF, and
the 9 × 9 products of the three-tank's linear twin, may differ from LAPACK/BLAS in the last bits
(tested within 1e-12).
"""

from __future__ import annotations

import sys
import types as pytypes
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from twinbench.core.arith import fuse_weighted, mdtsl_reset, sensor_fault, sensor_read, switch
from twinbench.detectors import base as detectors
from twinbench.detectors.base import AnyDetector, Detector, detector_tick
from twinbench.engines import lockstep
from twinbench.engines.codegen import importable
from twinbench.engines.harness import Trace, tick_uniforms
from twinbench.engines.model_scenario import ModelScenario, schedule, sensor_steps, tick_outputs, trace_of
from twinbench.engines.threads import run_split
from twinbench.system.model import PlantModel
from twinbench.system.model_kernels import euler_chain_step

EKF, UKF, LINEAR = 0, 1, 2
"""Estimator kinds of :class:`EstimatorSpec`."""
ALWAYS, VKF, IKF, PKF = 0, 1, 2, 3
"""Triggers of the EKF's update: every tick, (T1) variance, (T2) innovation, (T4) periodic."""
BLOCK = 8
"""Runs per parallel work item, their true plants stepped together (:func:`_block`)."""


class EstimatorSpec(NamedTuple):
    """One per-tick estimator as the compiled loop takes it (built by :func:`estimator_spec`)."""

    kind: int
    trigger: int
    threshold: float
    """IKF: |y − x⁻_m| threshold; VKF: threshold² (the numpy code's ``threshold**2``)."""
    period: int
    mitigate: bool
    limit: float
    theta: np.ndarray
    """(n_θ,) the twin's parameter estimates θ̂."""
    active: np.ndarray
    """(n_a,) indices of the parameters with σ > 0."""
    var_a: np.ndarray
    """(n_a,) their variances."""
    has_q: bool
    q_model: np.ndarray
    """(n_x,) additive process noise (zeros when ``has_q`` is False)."""
    mean0: np.ndarray
    """(n_z,) initial mean: x0 (EKF/UKF, n_z = n_x) or [x0, θ̂_active] (linear twin)."""
    var0: np.ndarray
    """(n_z,) its diagonal covariance."""
    substeps: int
    """Euler steps of the estimators' model per control period (``model_linear.n_sub``)."""
    hs: float
    """Their step, period / substeps."""
    r: float
    """σ_reading² (the numpy code's ``sigma_reading**2``)."""
    lam: float
    wm: np.ndarray
    wc: np.ndarray


class TickLoop(NamedTuple):
    """Clock, sensor and controller of the loop."""

    n_ticks: int
    steps_per_tick: int
    h: float
    measured: int
    half_width: float
    quant: float
    bias_step: int
    bias_c: float
    stuck_step: int
    sigma_reading: float
    lower: float
    upper: float
    aware: bool
    confidence: float
    command_raises: bool


@intrinsic
def fma(typingctx, a, b, c):  # type: ignore[no-untyped-def]
    """a·b + c rounded once (LLVM's ``llvm.fma.f64``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.fma(*args)

    return sig, codegen


@njit(inline="always", error_model="numpy")
def _rhs(f, x, c, th, d):  # type: ignore[no-untyped-def]
    """d = f(x, c, θ) (a generated module replaces this with a direct call of the plant's function)."""
    f(x, c, th, d)


@njit(inline="always", error_model="numpy")
def _lane_rhs(f, x, c, th, d, inv, j):  # type: ignore[no-untyped-def]
    """d[:, j] = f(x[:, j], c, th[:, j]) for lane j of states stored run-last, (n_x, lanes): the
    block's truth, the Jacobians' rows (a generated module's lane function,
    :func:`twinbench.engines.model_loop.lane_functions`, reads and writes the rows directly, no
    view per lane and step; this fallback passes column views)."""
    _rhs(f, x[:, j], c, th[:, j], d[:, j])


@njit(inline="always", error_model="numpy")
def _lane_pre(f, th, inv, j):  # type: ignore[no-untyped-def]
    """Lane j's parameter-only values of the plant into rows ``inv`` (a generated module's hoisted
    statements; nothing here)."""


@njit(inline="always", error_model="numpy")
def _map_rows(f, xs, c, ths, ds, inv, n_rows, n_sub, hs):  # type: ignore[no-untyped-def]
    """Φ of (G1) for columns 0 .. n_rows − 1 of ``xs`` (n_x, rows), parameters ``ths`` (n_θ, rows),
    in place (``euler_rows``'s operations; the rows interleaved step by step so that their
    independent steps overlap; each row's parameter-only values computed once, :func:`_lane_pre`)."""
    nx = xs.shape[0]
    for s in range(n_rows):
        _lane_pre(f, ths, inv, s)
    for _ in range(n_sub):
        for s in range(n_rows):
            _lane_rhs(f, xs, c, ths, ds, inv, s)
        for j in range(nx):
            for s in range(n_rows):
                xs[j, s] = xs[j, s] + hs * ds[j, s]


HAS_JAC = False
"""True in a generated module whose plant has analytic Jacobians (its right-hand side defined once,
:mod:`twinbench.system.expr`): :func:`_jacobians` then takes the chain rule on them, as
``model_linear.jacobians`` does; here (and for a hand-written plant) central differences."""


@njit(inline="always", error_model="numpy")
def _rhs_jac(f, x, c, th, d, a, b):  # type: ignore[no-untyped-def]
    """d = f(x, c, θ), a = ∂f/∂x, b = ∂f/∂θ (a generated module binds its plant's ``<name>_fj``)."""


@njit(inline="always", error_model="numpy")
def _jacobians(f, x, c, th, act, n_sub, hs, fd, phi, fj, gj):  # type: ignore[no-untyped-def]
    """(Φ, F, G) of ``model_linear.jacobians`` at one run into phi, fj, gj: with analytic Jacobians
    (:data:`HAS_JAC`) the chain rule of :func:`twinbench.system.model_kernels.euler_jacobian_rows`
    (the same operations, so the same bits), else central differences (x: its first n_x entries;
    ``fd`` their scratch (xs, ths, ds, inv, eps): the rows stored run-last in xs, ths, ds,
    :func:`_map_rows`)."""
    nx = fj.shape[0]
    if HAS_JAC:
        na = act.shape[0]
        d = np.empty(nx)
        a = np.empty((nx, nx))
        b = np.empty((nx, th.shape[0]))
        tf = np.empty((nx, nx))
        tg = np.empty((nx, na))
        for i in range(nx):
            phi[i] = x[i]
            for j in range(nx):
                fj[i, j] = 1.0 if i == j else 0.0
            for j in range(na):
                gj[i, j] = 0.0
        for _ in range(n_sub):
            _rhs_jac(f, phi, c, th, d, a, b)
            euler_chain_step(a, b, act, hs, fj, gj, tf, tg)
            for j in range(nx):
                phi[j] = phi[j] + hs * d[j]
        return
    xs, ths, ds, inv, eps = fd
    na = act.shape[0]
    nz = nx + na
    for i in range(nz):
        a = abs(x[i]) if i < nx else abs(th[act[i - nx]])
        eps[i] = 1e-6 * (a if (a >= 1e-6 or a != a) else 1e-6)
    n_rows = 2 * nz + 1
    for s in range(n_rows):
        for j in range(nx):
            xs[j, s] = x[j]
        for j in range(th.shape[0]):
            ths[j, s] = th[j]
    for i in range(nz):
        for s, sign in ((1 + 2 * i, 1.0), (2 + 2 * i, -1.0)):
            if i < nx:
                xs[i, s] = xs[i, s] + sign * eps[i]
            else:
                ths[act[i - nx], s] = ths[act[i - nx], s] + sign * eps[i]
    _map_rows(f, xs, c, ths, ds, inv, n_rows, n_sub, hs)
    for j in range(nx):
        phi[j] = xs[j, 0]
    for i in range(nz):
        two = 2.0 * eps[i]
        for j in range(nx):
            dd = (xs[j, 1 + 2 * i] - xs[j, 2 + 2 * i]) / two
            if i < nx:
                fj[j, i] = dd
            else:
                gj[j, i - nx] = dd


@njit(inline="always", error_model="numpy")
def _mm(a, b, out, bt):  # type: ignore[no-untyped-def]
    """out = a @ b (``bt``: a @ bᵀ), each sum a chain of fused multiply-adds in k order."""
    n, m = out.shape
    kk = a.shape[1]
    for i in range(n):
        for j in range(m):
            s = 0.0
            for k in range(kk):
                s = fma(a[i, k], b[j, k] if bt else b[k, j], s)
            out[i, j] = s


@njit(inline="always", error_model="numpy")
def _add_q(gj, var_a, has_q, q_model, p):  # type: ignore[no-untyped-def]
    """p += (E1): G Σ_θ Gᵀ (einsum's order: Σ_a (G_ia σ_a²) G_ja) + diag(q_model)."""
    nx, na = gj.shape
    for i in range(nx):
        for j in range(nx):
            s = 0.0
            for a in range(na):
                s += gj[i, a] * var_a[a] * gj[j, a]
            if has_q:
                s = s + (q_model[i] if i == j else 0.0)
            p[i, j] = p[i, j] + s


@njit(inline="always", error_model="numpy")
def _wsum(w, pts, j):  # type: ignore[no-untyped-def]
    """Σ_k w_k pts[k, j] in the order of numpy's ``einsum("k,nkj->nj")``: sequential, except for
    three points of one state, where einsum's contiguous two-lane loop sums (t0 + t2) + t1."""
    if pts.shape[1] == 1 and w.shape[0] == 3:
        return (w[0] * pts[0, j] + w[2] * pts[2, j]) + w[1] * pts[1, j]
    acc = 0.0
    for k in range(w.shape[0]):
        acc += w[k] * pts[k, j]
    return acc


@njit(inline="always", error_model="numpy")
def _gemv(v, w, blas):  # type: ignore[no-untyped-def]
    """Σ_k v_k w_k as numpy's ``(n, K) @ (K,)`` for n ≥ 2 runs, OpenBLAS's dgemv_t (``blas`` False:
    sequential, numpy's own loop). dgemv_t: blocks of four in
    four fused multiply-add lanes reduced as (l0 + l2) + (l1 + l3), then the K mod 4 tail, for
    three fma(v2, w2, fma(v0, w0, v1 w1)) (both found bit for bit on the test machine for K = 3
    and 7, the UKF's points of one and three states; the tails of one and two are its C code's)."""
    kk = v.shape[0]
    if not blas:
        acc = 0.0
        for k in range(kk):
            acc += v[k] * w[k]
        return acc
    m1 = kk - kk % 4
    y = 0.0
    if m1 > 0:
        l0, l1, l2, l3 = 0.0, 0.0, 0.0, 0.0
        for k in range(0, m1, 4):
            l0 = fma(v[k], w[k], l0)
            l1 = fma(v[k + 1], w[k + 1], l1)
            l2 = fma(v[k + 2], w[k + 2], l2)
            l3 = fma(v[k + 3], w[k + 3], l3)
        y = y + ((l0 + l2) + (l1 + l3))
    t = kk - m1
    if t == 3:
        y = y + fma(v[m1 + 2], w[m1 + 2], fma(v[m1], w[m1], v[m1 + 1] * w[m1 + 1]))
    elif t == 2:
        y = y + fma(v[m1], w[m1], v[m1 + 1] * w[m1 + 1])
    elif t == 1:
        y = fma(v[m1], w[m1], y)
    return y


@njit(inline="always", error_model="numpy")
def _cholesky(a, scale, out):  # type: ignore[no-untyped-def]
    """out = lower Cholesky factor of scale·a (zero above the diagonal), in the order of OpenBLAS's
    potf2 (numpy's ``linalg.cholesky``): L_jj = √(a_jj − Σ_k L_jk²), the column below scaled by
    1 / L_jj (bit for bit on the test machine for 3 × 3)."""
    n = a.shape[0]
    for j in range(n):
        dot = 0.0
        for k in range(j):
            dot += out[j, k] * out[j, k]
        d = np.sqrt(scale * a[j, j] - dot)
        out[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            t = scale * a[i, j]
            for k in range(j):
                t -= out[i, k] * out[j, k]
            out[i, j] = t * inv
        for i in range(j):
            out[i, j] = 0.0


@njit(inline="always", error_model="numpy")
def _sigma_points(x, p, lam, chol, pts):  # type: ignore[no-untyped-def]
    """Merwe's points of ``model_filters._sigmas``: x, x + L[:, k], x − L[:, k]."""
    nx = x.shape[0]
    _cholesky(p, nx + lam, chol)
    for j in range(nx):
        pts[0, j] = x[j]
    for k in range(nx):
        for j in range(nx):
            pts[1 + k, j] = x[j] + chol[j, k]
            pts[1 + nx + k, j] = x[j] - chol[j, k]


@njit(error_model="numpy")
def _ticks(f, r0, nb, k, blk, est, loop, tick_u, det, out, w):  # type: ignore[no-untyped-def]
    """Steps 2-5 of the block's runs r0 .. r0 + nb − 1 at tick ``k``, one run after the other; ``blk``
    holds the block's state (xt, xb, pb, fl, st): run b's true measured state ``xt[measured, b]``,
    estimator state ``xb[b]``, ``pb[b]``, loop state ``fl[b]`` (command, last reading, CUSUM g⁺,
    g⁻) and ``st[b]`` (raising, alarmed, count, estimator ticks), all updated in place (``w``:
    scratch arrays). One call per block and tick,
    not per run: the ~40 reference-counted arrays that cross a call (the NamedTuples' members,
    ``w``) are paid once for the block's runs; the block's arrays are indexed by run, and each
    run's mean and covariance copied (exactly) into the scratch ``xe``, ``pe`` and back, so no
    per-run view is made."""
    xt, xb, pb, fl, st = blk
    (xp, pp, fj, gj, tmp, tmp2, ikh, kg, xs, ths, ds, jinv, eps, phi, chol, pts, th, dzs, xe, pe) = w
    fd = (xs, ths, ds, jinv, eps)  # the Jacobians' finite-difference scratch
    nx = xp.shape[0]
    nz = est.mean0.shape[0]
    meas = loop.measured
    spt = loop.steps_per_tick
    nth = th.shape[0]
    na = est.active.shape[0]
    n_sub = est.substeps
    hs = est.hs
    # one reference each (no refcount per use)
    theta, active, wm, wc, var_a, q_model = est.theta, est.active, est.wm, est.wc, est.var_a, est.q_model
    o_alarm, o_true, o_perc, o_sigma = out.alarm_tick, out.true_x, out.perceived, out.sigma
    o_read, o_model, o_msig, o_fused = out.reading, out.model, out.model_sigma, out.fused
    o_innov, o_cmd, o_syncs = out.innovation_var, out.command, out.syncs
    for b in range(nb):
        r = r0 + b
        xm = xt[meas, b]
        for i in range(nz):
            xe[i] = xb[b, i]
            for j in range(nz):
                pe[i, j] = pb[b, i, j]
        cmd, last, gp, gn = fl[b, 0], fl[b, 1], fl[b, 2], fl[b, 3]
        raising, alarmed, count, tick_no = st[b, 0] != 0, st[b, 1] != 0, st[b, 2], st[b, 3]
        for j in range(nth):
            th[j] = theta[j]
        # 2. the sensor
        raw, _err = sensor_read(xm, tick_u[r, k], loop.half_width, loop.quant)
        y, last = sensor_fault(raw, k * spt, loop.bias_step, loop.bias_c, loop.stuck_step, last)
        # 3. the estimator
        predict = k > 0
        if est.kind == LINEAR:
            if predict:
                for a in range(na):
                    th[active[a]] = xe[nx + a]
                _jacobians(f, xe, cmd, th, active, n_sub, hs, fd, phi, fj, gj)
                for i in range(nz):  # J = [[F, G], [0, I]]
                    for j in range(nz):
                        if i < nx:
                            tmp2[i, j] = fj[i, j] if j < nx else gj[i, j - nx]
                        else:
                            tmp2[i, j] = 1.0 if i == j else 0.0
                _mm(tmp2, pe, tmp, False)
                _mm(tmp, tmp2, pe, True)
                for j in range(nx):
                    xe[j] = phi[j]
            prior_x = xe[meas]
            var_d = pe[meas, meas]
            prior_s = np.sqrt(var_d)
            innov = var_d + est.r
            if est.mitigate:
                fx, fv, wgt = fuse_weighted(prior_x, var_d, y, est.r)  # (R1)
                synced = prior_s > est.limit
                if synced:  # (R2)
                    mdtsl_reset(xe, pe, meas, fx, wgt, est.r)
                px, ps = fx, np.sqrt(fv)
            else:
                synced = False
                px, ps = prior_x, prior_s
        elif est.kind == EKF:
            for j in range(nx):
                xp[j] = xe[j]
                for i in range(nx):
                    pp[j, i] = pe[j, i]
            if predict:
                _jacobians(f, xe, cmd, th, active, n_sub, hs, fd, xp, fj, gj)
                _mm(fj, pe, tmp, False)
                _mm(tmp, fj, pp, True)
                _add_q(gj, var_a, est.has_q, q_model, pp)
            # the Joseph-form update
            s = pp[meas, meas] + est.r
            for j in range(nx):
                kg[j] = pp[j, meas] / s
            nu = y - xp[meas]
            for j in range(nx):
                for i in range(nx):
                    ikh[j, i] = (1.0 if i == j else 0.0) - (kg[j] if i == meas else 0.0)
            _mm(ikh, pp, tmp, False)
            _mm(tmp, ikh, tmp2, True)
            for j in range(nx):
                for i in range(nx):
                    tmp2[j, i] = tmp2[j, i] + est.r * kg[j] * kg[i]
            prior_x = xp[meas]
            prior_s = np.sqrt(pp[meas, meas])
            innov = s
            if est.trigger == VKF:
                synced = pp[meas, meas] >= est.threshold
            elif est.trigger == IKF:
                synced = abs(y - xp[meas]) >= est.threshold
            elif est.trigger == PKF:
                synced = (tick_no + 1) % est.period == 0
            else:
                synced = True
            tick_no += 1
            if synced:
                for j in range(nx):
                    xe[j] = xp[j] + kg[j] * nu
                    for i in range(nx):
                        pe[j, i] = tmp2[j, i]
            else:
                for j in range(nx):
                    xe[j] = xp[j]
                    for i in range(nx):
                        pe[j, i] = pp[j, i]
            px, ps = xe[meas], np.sqrt(pe[meas, meas])
        else:  # UKF
            npts = 2 * nx + 1
            if predict:
                _sigma_points(xe, pe, est.lam, chol, pts)
                for s in range(npts):  # the points run-last (_map_rows)
                    for j in range(nx):
                        xs[j, s] = pts[s, j]
                    for j in range(nth):
                        ths[j, s] = th[j]
                _map_rows(f, xs, cmd, ths, ds, jinv, npts, n_sub, hs)
                for s in range(npts):
                    for j in range(nx):
                        pts[s, j] = xs[j, s]
                for j in range(nx):
                    xp[j] = _wsum(wm, pts, j)
                for s in range(npts):
                    for j in range(nx):
                        pts[s, j] = pts[s, j] - xp[j]
                for i in range(nx):
                    for j in range(nx):
                        acc = 0.0
                        for s in range(npts):
                            acc += wc[s] * pts[s, i] * pts[s, j]
                        pp[i, j] = acc
                _jacobians(f, xp, cmd, th, active, n_sub, hs, fd, phi, fj, gj)
                _add_q(gj, var_a, est.has_q, q_model, pp)
            else:
                for j in range(nx):
                    xp[j] = xe[j]
                    for i in range(nx):
                        pp[j, i] = pe[j, i]
            _sigma_points(xp, pp, est.lam, chol, pts)  # redrawn from the prior before the update
            for t in range(npts):
                dzs[t] = pts[t, meas]
            zp = _gemv(dzs, wm, True)
            for t in range(npts):
                dzs[t] = (pts[t, meas] - zp) ** 2
            s = _gemv(dzs, wc, True) + est.r
            for j in range(nx):
                acc = 0.0
                for t in range(npts):
                    acc += wc[t] * (pts[t, j] - xp[j]) * (pts[t, meas] - zp)
                kg[j] = acc / s
            nu = y - zp
            for j in range(nx):
                xe[j] = xp[j] + kg[j] * nu
                for i in range(nx):
                    pe[j, i] = pp[j, i] - s * kg[j] * kg[i]
            prior_x, prior_s, innov = zp, np.sqrt(pp[meas, meas]), s
            synced = True
            px, ps = xe[meas], np.sqrt(pe[meas, meas])
        # 4. the detector (latching)
        if not alarmed:
            a_now, count, gp, gn = detector_tick(
                det.kind,
                det.p1,
                det.p2,
                det.n_consecutive,
                prior_x,
                prior_s,
                y,
                loop.sigma_reading,
                innov,
                count,
                gp,
                gn,
            )
            if a_now:
                alarmed = True
                o_alarm[r] = k
        # 5. the controller
        raising = False if alarmed else switch(raising, px, ps, loop.lower, loop.upper, loop.aware, loop.confidence)
        cmd = 1.0 if (raising == loop.command_raises) else 0.0
        o_true[r, k] = xm
        o_perc[r, k] = px
        o_sigma[r, k] = ps
        o_read[r, k] = y
        o_model[r, k] = prior_x
        o_msig[r, k] = prior_s
        o_fused[r, k] = ps if synced else np.nan
        o_innov[r, k] = innov
        o_cmd[r, k] = 1 if raising else 0
        o_syncs[r, k] = 1 if synced else 0
        for i in range(nz):
            xb[b, i] = xe[i]
            for j in range(nz):
                pb[b, i, j] = pe[i, j]
        fl[b, 0], fl[b, 1], fl[b, 2], fl[b, 3] = cmd, last, gp, gn
        st[b, 0], st[b, 1], st[b, 2], st[b, 3] = 1 if raising else 0, 1 if alarmed else 0, count, tick_no


@njit(inline="always", error_model="numpy")
def _dims(nx: int, nth: int) -> tuple[int, int, int]:
    """(n_x, n_θ, rows of :func:`_lane_pre`'s values) of :func:`_block`: the arrays' sizes and none
    (a generated module's are its constants, so the block's rows sit at constant offsets)."""
    return nx, nth, 0


@njit(inline="always", error_model="numpy")
def _block(f, r0, r1, x0, est, loop, truth, tick_u, det, out):  # type: ignore[no-untyped-def]
    """Runs r0 .. r1 − 1, tick by tick: the true plants of the block stepped together as the lanes
    of one (rows, :data:`BLOCK`) array, run-last (each run's operations in the order of
    ``advance_truth_rows``; a part block pads its lanes to whole AVX2 vectors with copies of run r0,
    results discarded, as ``model_loop._paper_block``), then the block's estimators, detectors and
    controllers in one :func:`_ticks`."""
    nb = r1 - r0
    nx, nth_t, ni = _dims(x0.shape[1], truth.theta.shape[1])
    nz = est.mean0.shape[0]
    nth = est.theta.shape[0]
    na = est.active.shape[0]
    n_rows = 2 * (nx + na) + 1
    w = (
        np.empty(nx),
        np.empty((nx, nx)),
        np.empty((nx, nx)),
        np.empty((nx, na)),
        np.empty((nz, nz)),
        np.empty((nz, nz)),
        np.empty((nx, nx)),
        np.empty(nx),
        np.empty((nx, n_rows)),
        np.empty((nth, n_rows)),
        np.empty((nx, n_rows)),
        np.zeros((ni, n_rows)),
        np.empty(nx + na),
        np.empty(nx),
        np.empty((nx, nx)),
        np.empty((2 * nx + 1, nx)),
        np.empty(nth),
        np.empty(2 * nx + 1),
        np.empty(nz),
        np.empty((nz, nz)),
    )
    # one array holds the block's truth (one base pointer; with the generated module's constant
    # n_x, n_θ every row is at a constant offset, so LLVM proves the lanes independent)
    sb = np.empty((2 * nx + nth_t + 1 + ni, BLOCK))
    xt = sb[0:nx]
    dt = sb[nx : 2 * nx]
    tht = sb[2 * nx : 2 * nx + nth_t]
    cmd = sb[2 * nx + nth_t]
    inv = sb[2 * nx + nth_t + 1 : 2 * nx + nth_t + 1 + ni]
    nl = min(BLOCK, (nb + 3) // 4 * 4)  # lanes stepped: the runs, padded to whole AVX2 vectors
    xe = np.empty((nb, nz))
    pe = np.zeros((nb, nz, nz))
    fl = np.empty((nb, 4))
    st = np.zeros((nb, 4), dtype=np.int64)
    for j in range(BLOCK):  # lanes nb .. BLOCK - 1 copy run r0 (their results are discarded)
        r = r0 + j if j < nb else r0
        for i in range(nx):
            xt[i, j] = x0[r, i]
            dt[i, j] = 0.0
        for i in range(nth_t):
            tht[i, j] = truth.theta[r, i]
        cmd[j] = 0.0 if loop.command_raises else 1.0
        for i in range(ni):
            inv[i, j] = 0.0
    for j in range(nb):
        for i in range(nz):
            xe[j, i] = est.mean0[i]
            pe[j, i, i] = est.var0[i]
        fl[j, 0] = cmd[j]
        fl[j, 1] = np.nan
        fl[j, 2] = 0.0
        fl[j, 3] = 0.0
        out.alarm_tick[r0 + j] = -1
    for j in range(nl):
        _lane_pre(f, tht, inv, j)
    blk = (xt, xe, pe, fl, st)  # the block's state, one argument of _ticks
    spt, h = loop.steps_per_tick, loop.h
    nq = truth.change_steps.shape[0]
    q = 0
    for k in range(loop.n_ticks):
        # 1. the true plants
        k0, steps = (0, 1) if k == 0 else ((k - 1) * spt + 1, spt)
        for kk in range(k0, k0 + steps):
            if q < nq and kk >= truth.change_steps[q]:
                for j in range(BLOCK):
                    for i in range(nth_t):
                        tht[i, j] = truth.change_params[r0 + j if j < nb else r0, q, i]
                for j in range(nl):
                    _lane_pre(f, tht, inv, j)
                q += 1
            stuck = truth.stuck_step >= 0 and kk >= truth.stuck_step
            for j in range(nl):
                _lane_rhs(f, xt, truth.stuck_cmd if stuck else cmd[j], tht, dt, inv, j)
            for i in range(nx):
                for j in range(nl):
                    xt[i, j] = xt[i, j] + h * dt[i, j]
        _ticks(f, r0, nb, k, blk, est, loop, tick_u, det, out, w)
        for j in range(nb):
            cmd[j] = fl[j, 0]


_REBOUND = ("_map_rows", "_jacobians", "_ticks", "_block")
"""The functions that reach :func:`_rhs`: rebound in a generated module to call its plant directly."""


def rebind(module: str, rhs: object, more: dict[str, object] | None = None) -> object:
    """:func:`_block` with :func:`_rhs` replaced by ``rhs`` in it and in every function it reaches
    that calls it (:data:`_REBOUND`), as jitted functions of the module ``module``; and any other
    globals named in ``more`` (:func:`_dims`, :func:`_lane_rhs`, :func:`_lane_pre`: the plant's
    constant sizes and lane functions)."""
    ns = dict(globals(), __name__=module, _rhs=rhs)
    ns.update(more or {})
    for name in _REBOUND:
        py = globals()[name].py_func
        fn = pytypes.FunctionType(py.__code__, ns, py.__name__, py.__defaults__, py.__closure__)
        # the plant's function inlined; the loop's pieces called (numba-level inlining of all of
        # them multiplies the compile time)
        ns[name] = njit(inline="always" if name in ("_block", "_map_rows") else "never", error_model="numpy")(fn)
    return ns["_block"]


_GENERATED = '''"""Generated by twinbench.engines.tick_loop.kernel (key {key}); do not edit.

The per-tick estimators' closed loop of :func:`twinbench.engines.tick_loop._block` with the
plant's right-hand side {f_mod}.{f_name} as a module global, so numba inlines it and caches this
kernel.
"""

from numba import njit

from twinbench.engines import model_loop as _ml
from twinbench.engines import tick_loop as _tl
from {f_mod} import {f_name} as _f_cfunc

BLOCK = _tl.BLOCK
_f = njit(inline="always", error_model="numpy")(_f_cfunc._pyfunc)


@njit(inline="always", error_model="numpy")
def _rhs(f, x, c, th, d):
    _f(x, c, th, d)


_f_lanes = _ml.lane_functions(_f_cfunc, 1, (2,))
_NI = 0 if _f_lanes is None else _f_lanes.n_inv
_lane_pre = _tl._lane_pre

if _f_lanes is not None:
    _fl = njit(inline="always", error_model="numpy")(_f_lanes.main)

    @njit(inline="always", error_model="numpy")
    def _lane_rhs(f, x, c, th, d, inv, j):
        _fl(x, c, th, d, inv, j)

    if _f_lanes.pre is not None:
        _flp = njit(inline="always", error_model="numpy")(_f_lanes.pre)

        @njit(inline="always", error_model="numpy")
        def _lane_pre(f, th, inv, j):
            _flp(th, inv, j)

else:

    @njit(inline="always", error_model="numpy")
    def _lane_rhs(f, x, c, th, d, inv, j):
        _f(x[:, j], c, th[:, j], d[:, j])


@njit(inline="always", error_model="numpy")
def _dims(nx, nth):
    return {nx}, {nth}, _NI


{jac_lines}

_block = _tl.rebind(
    __name__,
    _rhs,
    {{"_dims": _dims, "_lane_rhs": _lane_rhs, "_lane_pre": _lane_pre, "_rhs_jac": _rhs_jac, "HAS_JAC": _HAS_JAC}},
)


@njit(cache=True, nogil=True, error_model="numpy")
def kernel(b0, b1, x0, est, loop, truth, tick_u, det, out):
    n = x0.shape[0]
    for b in range(b0, b1):
        r0 = b * BLOCK
        _block(None, r0, min(r0 + BLOCK, n), x0, est, loop, truth, tick_u, det, out)
'''

_JAC_LINES = """from {f_mod} import {f_name}j as _fj_cfunc

_fj = njit(inline="always", error_model="numpy")(_fj_cfunc._pyfunc)


@njit(inline="always", error_model="numpy")
def _rhs_jac(f, x, c, th, d, a, b):
    _fj(x, c, th, d, a, b)


_HAS_JAC = True"""
"""The generated module's binding of its plant's analytic Jacobians (``<name>_fj``, :mod:`twinbench.system.expr`)."""

_KERNELS: dict[int, tuple[object, object | None]] = {}
"""Memo of :func:`kernel`: id(derivative) -> (derivative, kernel or None); holding the function keeps its id."""


def kernel(model: PlantModel) -> object | None:
    """The compiled loop for this plant's right-hand side, or None (its ``derivative`` is not a
    module-level cfunc of an importable module: the per-tick numpy loop runs instead).

    Written to ``<user cache>/kernels/tick_<key>.py`` and imported; the key is a SHA-256 of the
    generated text, the plant module's source file and all twinbench sources
    (:func:`twinbench.core.paths.source_key`). Any failure to write or import it gives None.
    """
    memo = id(model.derivative)
    if memo not in _KERNELS:
        _KERNELS[memo] = (model.derivative, _load(model))
    return _KERNELS[memo][1]


def _load(model: PlantModel) -> object | None:
    from twinbench.engines import codegen

    f = importable(model.derivative)
    if f is None:
        return None
    has_jac = getattr(model.rhs, "jacobian", None) is not None and hasattr(sys.modules.get(f[0]), f[1] + "j")
    jac_lines = _JAC_LINES.format(f_mod=f[0], f_name=f[1]) if has_jac else "_rhs_jac = _tl._rhs_jac\n_HAS_JAC = False"
    text = _GENERATED.format(
        key="{key}", f_mod=f[0], f_name=f[1], nx=model.n_x, nth=len(model.parameters), jac_lines=jac_lines
    )
    module = codegen.load_generated("tick", text, (f[0],))
    return None if module is None else module.kernel


def estimator_spec(model: PlantModel, estimator: object) -> EstimatorSpec | None:
    """The compiled loop's form of a built-in per-tick estimator on ``model``, or None (any other
    estimator: a plug-in, a subclass, one built for another model)."""
    from twinbench.baselines.model_filters import BatchEKF, BatchUKF, TriggeredEKF, _merwe
    from twinbench.estimators.model_linear import SUBSTEPS, ModelLinearTwin, active_params, n_sub

    kind = type(estimator)
    if kind not in (BatchEKF, BatchUKF, TriggeredEKF, ModelLinearTwin):
        return None
    if getattr(estimator, "model", None) is not model:
        return None
    m = model
    act = active_params(m)
    nx = m.n_x
    substeps = n_sub(m, float(m.control_period_s), int(getattr(estimator, "substeps", SUBSTEPS)))
    x0 = np.asarray(m.twin_x0, dtype=float)
    v0 = np.asarray(m.twin_x0_sigma, dtype=float) ** 2
    trigger, threshold, period, mitigate, limit = ALWAYS, 0.0, 1, False, 0.0
    code = EKF
    lam, wm, wc = 0.0, np.zeros(1), np.zeros(1)
    if kind is TriggeredEKF:
        t = estimator.trigger  # type: ignore[attr-defined]
        trigger = {"VKF": VKF, "IKF": IKF}.get(t, PKF)
        threshold = float(estimator.threshold**2 if t == "VKF" else estimator.threshold)  # type: ignore[attr-defined]
        period = int(estimator.period)  # type: ignore[attr-defined]
    elif kind is BatchUKF:
        code = UKF
        lam, wm, wc = _merwe(nx, estimator.alpha, estimator.beta, estimator.kappa)  # type: ignore[attr-defined]
    elif kind is ModelLinearTwin:
        code = LINEAR
        mitigate = bool(estimator.mitigate)  # type: ignore[attr-defined]
        limit = float(estimator.reliability_limit)  # type: ignore[attr-defined]
        x0 = np.concatenate([x0, m.twin_params()[act]])
        v0 = np.concatenate([v0, m.twin_sigmas()[act] ** 2])
    return EstimatorSpec(
        kind=code,
        trigger=trigger,
        threshold=threshold,
        period=period,
        mitigate=mitigate,
        limit=limit,
        theta=np.ascontiguousarray(m.twin_params(), dtype=float),
        active=np.ascontiguousarray(act, dtype=np.int64),
        var_a=np.ascontiguousarray(m.twin_sigmas()[act] ** 2),
        has_q=bool(m.q_model),
        q_model=np.asarray(m.q_model, dtype=float) if m.q_model else np.zeros(nx),
        mean0=np.ascontiguousarray(x0),
        var0=np.ascontiguousarray(v0),
        substeps=substeps,
        hs=float(m.control_period_s) / substeps,
        r=float(m.sigma_reading**2),
        lam=float(lam),
        wm=np.ascontiguousarray(wm, dtype=float),
        wc=np.ascontiguousarray(wc, dtype=float),
    )


def run_compiled(
    sc: ModelScenario,
    name: str,
    estimator: object,
    runs: np.ndarray,
    entropy: int,
    detector: AnyDetector | None,
) -> Trace | None:
    """The runs of a per-tick estimator through the compiled loop, or None where it does not cover
    the case (see the module docstring): the caller then runs the per-tick numpy loop."""

    m = sc.model
    det = detectors.no_detector() if detector is None else detector
    if not isinstance(det, Detector) or not m.single_channel:
        return None
    est = estimator_spec(m, estimator)
    if est is None:
        return None
    kern = kernel(m)
    if kern is None:
        return None
    n, nt = len(runs), sc.n_ticks
    sensor, sr = m.sensor, m.sigma_reading
    bias_step, bias_c, stuck_step = sensor_steps(sc)
    loop = TickLoop(
        n_ticks=nt,
        steps_per_tick=m.steps_per_tick,
        h=float(m.solver_step_s),
        measured=m.measured,
        half_width=float(sensor.half_width_c),
        quant=float(sensor.quantisation_c),
        bias_step=bias_step,
        bias_c=bias_c,
        stuck_step=stuck_step,
        sigma_reading=float(sr),
        lower=float(m.lower),
        upper=float(m.upper),
        aware=bool(estimator.uncertainty_aware),  # type: ignore[attr-defined]
        confidence=float(m.confidence),
        command_raises=bool(m.command_raises),
    )
    out = tick_outputs(n, nt, m.n_x)
    args = (
        np.ascontiguousarray(np.tile(np.asarray(m.truth_x0, dtype=float), (n, 1))),
        est,
        loop,
        schedule(sc, n),
        tick_uniforms(entropy, runs, nt, sensor.n_sensors),
        lockstep.DetectorSpec(int(det.kind), float(det.p1), float(det.p2), int(det.n_consecutive)),
        out,
    )
    # the blocks of runs shared over numba's thread count (runs are independent: the same bits
    # whatever the split); a serial nogil kernel compiles in a fraction of a parfors one's time
    run_split((n + BLOCK - 1) // BLOCK, numba.get_num_threads(), lambda b0, b1: kern(b0, b1, *args))  # type: ignore[operator]
    return trace_of(sc, name, out, det.name, m.actuator, float(sr))
