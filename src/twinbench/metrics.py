"""Metrics: pure functions of traces.

* switch errors (paper Sec. 5.1): perceived − true temperature at every control tick where the
  heater command changes, the first switch-on at t = 0 included (the controller starts off);
* a 95 % bootstrap CI of a mean, resampling *runs* (switches of one run are not independent);
* ranges of U′, U, μ and the syncs per run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinbench.harness import Trace


@dataclass(frozen=True)
class SwitchErrors:
    """One row per switch: run index, switch number within the run, tick time, values."""

    run: np.ndarray
    switch: np.ndarray
    time_s: np.ndarray
    perceived: np.ndarray
    actual: np.ndarray

    @property
    def error(self) -> np.ndarray:
        return self.perceived - self.actual


def switch_mask(command: np.ndarray) -> np.ndarray:
    """True at ticks where the command differs from the previous one (initially off)."""
    prev = np.concatenate([np.zeros((command.shape[0], 1), command.dtype), command[:, :-1]], axis=1)
    return command != prev


def switch_errors(trace: Trace, run_ids: np.ndarray | None = None) -> SwitchErrors:
    """All switch errors of a trace, in run then time order."""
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
    return float(values.mean()), float(lo), float(hi)


def finite_range(a: np.ndarray) -> list[float] | None:
    """[min, max] of the finite entries, or None if there are none."""
    f = a[np.isfinite(a)]
    if f.size == 0:
        return None
    return [float(f.min()), float(f.max())]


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
        fused_below = bool(
            np.all(trace.sigma_fused[ok] < np.minimum(trace.sigma_model[ok], trace.sigma_reading[ok]))
        )
    final = trace.final_twin_sigma[:, 0]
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
    }
