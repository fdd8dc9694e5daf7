"""Metrics: pure functions of traces.

* switch errors (paper Sec. 5.1): perceived − true temperature at every control tick where the
  heater command changes, the first switch-on at t = 0 included (the controller starts off);
* a 95 % bootstrap CI of a mean, resampling *runs* (switches of one run are not independent);
* ranges of U′, U, μ and the syncs per run;
* consistency of an approach's stated σ: coverage of k σ intervals, NEES and NIS with the χ²
  band of a per-tick average over runs (Bar-Shalom, Li & Kirubarajan 2001, Sec. 5.4);
* a paired (same seeds) comparison of two approaches' per-run mean |switch error|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinbench.engines.harness import Trace


@dataclass(frozen=True)
class SwitchErrors:
    """One row per switch: run index, switch number within the run, tick time, values."""

    run: np.ndarray
    switch: np.ndarray
    time_s: np.ndarray
    perceived: np.ndarray
    actual: np.ndarray
    actuator: np.ndarray
    """Name of the switching actuator of each row (text; blank for the incubator's engines)."""

    @property
    def error(self) -> np.ndarray:
        return self.perceived - self.actual


def switch_mask(command: np.ndarray) -> np.ndarray:
    """True at ticks where the command differs from the previous one (initially off)."""
    prev = np.concatenate([np.zeros((command.shape[0], 1), command.dtype), command[:, :-1]], axis=1)
    return command != prev


def switch_errors(trace: Trace, run_ids: np.ndarray | None = None) -> SwitchErrors:
    """All switch errors of a trace, in run then time order; with several actuators
    (:attr:`~twinbench.engines.harness.Trace.channels`) each actuator's switches on its controlled
    output, actuator by actuator, each in run then time order."""
    parts = [_switch_errors(t, run_ids) for t in (trace, *trace.channels)]
    if len(parts) == 1:
        return parts[0]
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])
    return SwitchErrors(*(cat(f) for f in ("run", "switch", "time_s", "perceived", "actual", "actuator")))


def _switch_errors(trace: Trace, run_ids: np.ndarray | None) -> SwitchErrors:
    """The switch errors of one actuator's channel."""
    mask = switch_mask(trace.command)
    runs, ticks = np.nonzero(mask)
    ids = np.arange(trace.n_runs) if run_ids is None else np.asarray(run_ids)
    counts = np.cumsum(mask, axis=1)[runs, ticks] - 1
    return SwitchErrors(
        run=ids[runs],
        switch=counts,
        time_s=trace.time_s[ticks],
        perceived=trace.perceived_t[runs, ticks],
        actual=trace.true_t[runs, ticks],
        actuator=np.full(len(runs), trace.actuator, dtype=object),
    )


def bootstrap_mean_ci(
    values: np.ndarray, groups: np.ndarray, rng: np.random.Generator, n_boot: int = 2000, level: float = 0.95
) -> tuple[float, float, float]:
    """(mean, lo, hi): the mean of ``values`` and its percentile bootstrap CI, resampling groups.

    Each bootstrap replicate draws the groups (runs) with replacement and takes the mean over all
    values of the drawn groups, so within-run correlation is respected.
    """
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return float("nan"), float("nan"), float("nan")
    uniq, inv = np.unique(groups, return_inverse=True)
    sums = np.bincount(inv, weights=values, minlength=len(uniq))
    counts = np.bincount(inv, minlength=len(uniq)).astype(float)
    pick = rng.integers(0, len(uniq), size=(n_boot, len(uniq)))
    boot = sums[pick].sum(axis=1) / counts[pick].sum(axis=1)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(boot, [alpha, 1.0 - alpha])
    mean = float(values.mean())
    # replicates of identical groups differ from the mean only by rounding: keep the CI around it
    return mean, min(float(lo), mean), max(float(hi), mean)


def finite_range(a: np.ndarray) -> list[float] | None:
    """[min, max] of the finite entries, or None if there are none."""
    f = a[np.isfinite(a)]
    if f.size == 0:
        return None
    return [float(f.min()), float(f.max())]


def coverage(trace: Trace, k: float = 2.0) -> float:
    """Fraction of ticks (all runs) with |true − perceived| ≤ k σ, over ticks where σ > 0 is finite.

    NaN if there are none (an approach that states no σ, like PT).
    """
    s = trace.perceived_sigma
    ok = np.isfinite(s) & (s > 0) & np.isfinite(trace.perceived_t)
    if not ok.any():
        return float("nan")
    return float(np.mean(np.abs(trace.true_t[ok] - trace.perceived_t[ok]) <= k * s[ok]))


@dataclass(frozen=True)
class Consistency:
    """A normalised squared error ε (NEES or NIS), averaged over runs at every tick.

    If the stated variance is right and the error Gaussian, N ε̄ at a tick is χ²(N) for N runs, so
    ε̄ lies in ``band95`` = [χ²₀.₀₂₅(N)/N, χ²₀.₉₇₅(N)/N] with 95 % probability (per tick). ``mean``
    averages ε̄ over ticks; it is compared with the same band (a loose test: ticks are correlated,
    so no tighter band is claimed). ``frac_in_band95`` is ≈ 0.95 for independent runs; when every
    run shares the same model error (same truth and twin parameters, similar trajectories) the runs
    are correlated and it falls well below, even with ``mean`` inside the band.
    """

    per_tick: np.ndarray
    """ε̄ per tick (n_ticks,); NaN where some run has no valid value."""
    mean: float
    band95: tuple[float, float]
    frac_in_band95: float
    n_runs: int


def _consistency(err: np.ndarray, var: np.ndarray) -> Consistency | None:
    ok = np.isfinite(err) & np.isfinite(var) & (var > 0)
    full = ok.all(axis=0)
    if not full.any():
        return None
    n = err.shape[0]
    per = np.full(err.shape[1], np.nan)
    per[full] = np.mean(err[:, full] ** 2 / var[:, full], axis=0)
    from scipy.special import gammaincinv  # on use; lighter than scipy.stats

    # the χ²(n) quantiles as scipy.stats.chi2.ppf computes them (its _ppf: 2·gammaincinv(n/2, q))
    lo, hi = (float(v) for v in 2.0 * gammaincinv(n / 2.0, np.array([0.025, 0.975])) / n)
    inside = (per[full] >= lo) & (per[full] <= hi)
    return Consistency(per, float(np.mean(per[full])), (lo, hi), float(np.mean(inside)), n)


def nees(trace: Trace) -> Consistency | None:
    """NEES of the scalar T: (true − perceived)² / σ², σ the perceived σ; None if no σ is stated."""
    return _consistency(trace.true_t - trace.perceived_t, trace.perceived_sigma**2)


def nis(trace: Trace) -> Consistency | None:
    """NIS: (reading − model_t)² / innovation_var; None for an approach without a model."""
    return _consistency(trace.reading - trace.model_t, trace.innovation_var)


def syncs_per_run(trace: Trace) -> float:
    """Mean over runs of the number of syncs (information taken from the physical side)."""
    return float(trace.syncs.sum(axis=1).mean())


def per_run_mean_abs_switch_error(trace: Trace) -> np.ndarray:
    """Mean |switch error| of every run, (n_runs,); NaN for a run without switches."""
    se = switch_errors(trace)
    sums = np.bincount(se.run, weights=np.abs(se.error), minlength=trace.n_runs)
    counts = np.bincount(se.run, minlength=trace.n_runs)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def paired_difference(
    trace_a: Trace, trace_b: Trace, rng: np.random.Generator, n_boot: int = 2000, level: float = 0.95
) -> tuple[float, float, float]:
    """(mean, lo, hi) of d_r = m_a,r − m_b,r, m the per-run mean |switch error|, over runs r.

    The traces must come from the same seeds (run r of both shares its sensor errors); the CI is
    the percentile bootstrap of the mean of d over runs. Runs without switches in either are left
    out.
    """
    if trace_a.n_runs != trace_b.n_runs:
        raise ValueError(f"paired traces need the same runs: {trace_a.n_runs} vs {trace_b.n_runs}")
    d = per_run_mean_abs_switch_error(trace_a) - per_run_mean_abs_switch_error(trace_b)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return float("nan"), float("nan"), float("nan")
    boot = d[rng.integers(0, d.size, size=(n_boot, d.size))].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(boot, [alpha, 1.0 - alpha])
    return float(d.mean()), float(lo), float(hi)


def _finite_or_none(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def approach_summary(trace: Trace, rng: np.random.Generator) -> dict[str, object]:
    """The per-approach figures of ``summary.json`` (see README, results)."""
    se = switch_errors(trace)
    abs_err = np.abs(se.error)
    mean, lo, hi = bootstrap_mean_ci(abs_err, se.run, rng)
    q = np.quantile(abs_err, [0.25, 0.5, 0.75]) if abs_err.size else [np.nan] * 3
    syncs = trace.syncs.sum(axis=1)
    fused_below = None
    if np.isfinite(trace.sigma_fused).any():
        ok = np.isfinite(trace.sigma_fused)
        fused_below = bool(np.all(trace.sigma_fused[ok] < np.minimum(trace.sigma_model[ok], trace.sigma_reading[ok])))
    final = trace.final_twin_sigma[:, trace.measured_state]
    ne, ni = nees(trace), nis(trace)
    return {
        "mean_abs_switch_error_c": {"value": mean, "ci95": [lo, hi]},
        "median_abs_switch_error_c": float(q[1]),
        "quartiles_abs_switch_error_c": [float(q[0]), float(q[2])],
        "switches_per_run": float(len(se.run) / trace.n_runs),
        "sigma_reading_range_c": finite_range(trace.sigma_reading),
        "sigma_model_range_c": finite_range(trace.sigma_model),
        "sigma_fused_range_c": finite_range(trace.sigma_fused),
        "fused_sigma_below_both": fused_below,
        "syncs_per_run": float(syncs.mean()),
        "final_twin_sigma_t_c": float(np.mean(final)) if np.isfinite(final).any() else None,
        "coverage_2sigma": _finite_or_none(coverage(trace, 2.0)),
        "nees_mean": None if ne is None else ne.mean,
        "nees_band95": None if ne is None else list(ne.band95),
        "nees_frac_ticks_in_band95": None if ne is None else ne.frac_in_band95,
        "nis_mean": None if ni is None else ni.mean,
        "nis_band95": None if ni is None else list(ni.band95),
        "nis_frac_ticks_in_band95": None if ni is None else ni.frac_in_band95,
    }
