"""Figures (matplotlib, Agg): kept out of the numerical core, imported only by the commands that plot.

Each function writes PNG and SVG next to each other and returns the PNG path.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from twinbench.harness import Trace  # noqa: E402


def _save(fig: plt.Figure, out: Path, stem: str) -> Path:
    png = Path(out) / f"{stem}.png"
    fig.savefig(png, dpi=120, bbox_inches="tight")
    fig.savefig(Path(out) / f"{stem}.svg", bbox_inches="tight")
    plt.close(fig)
    return png


def failure_figure(traces: dict[str, Trace], run: int, fault_time_s: float, out: Path, stem: str = "failure") -> Path:
    """True box temperature and heater command of one run for each labelled trace (paper Fig. 15)."""
    fig, (ax_t, ax_h) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, height_ratios=(3, 1))
    for i, (name, tr) in enumerate(traces.items()):
        ax_t.plot(tr.time_s, tr.true_t[run], label=f"{name}: true T", lw=1.2)
        ax_h.step(tr.time_s, tr.command[run] + 1.1 * i, where="post", label=name, lw=1.0)
        if tr.alarm_tick[run] >= 0:
            t_a = tr.time_s[tr.alarm_tick[run]]
            ax_t.axvline(t_a, ls=":", color=f"C{i}", lw=1)
            ax_t.annotate(f"{name} alarm {t_a - fault_time_s:.0f} s after fault", (t_a, ax_t.get_ylim()[1]),
                          fontsize=8, color=f"C{i}", va="top", ha="left", rotation=90)
    for ax in (ax_t, ax_h):
        ax.axvline(fault_time_s, color="k", ls="--", lw=1)
    ax_t.set_ylabel("box temperature (°C)")
    ax_h.set_ylabel("heater (stacked)")
    ax_h.set_xlabel("time (s)")
    ax_t.legend(fontsize=8, loc="lower right")
    ax_h.legend(fontsize=8, loc="upper right", ncol=3)
    ax_t.set_title(f"Failure at {fault_time_s:g} s (run {run}): dashed line; dotted: alarms")
    return _save(fig, out, stem)


def tradeoff_figure(rows: list[dict[str, object]], out: Path, stem: str = "detector_tradeoff") -> Path:
    """Median detection latency against false alarms per hour, one curve per approach/detector."""
    fig, ax = plt.subplots(figsize=(7, 5))
    keys = sorted({(str(r["approach"]), str(r["detector"])) for r in rows})
    for app, det in keys:
        pts = [r for r in rows if r["approach"] == app and r["detector"] == det and r["latency_median_s"] is not None]
        if not pts:
            continue
        fa = np.array([float(r["false_alarms_per_hour"] or 0.0) for r in pts])
        lat = np.array([float(r["latency_median_s"]) for r in pts])
        order = np.argsort(fa)
        ax.plot(fa[order], lat[order], marker="o", label=f"{app} / {det}")
    ax.set_xscale("symlog", linthresh=0.01)
    ax.set_xlabel("false alarms per hour (fault-free runs)")
    ax.set_ylabel("median detection latency (s), small fault")
    ax.set_title("Detector trade-off: G_box × 1.5 at 600 s")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out, stem)


def switch_error_violins(errors: dict[str, np.ndarray], out: Path, stem: str = "switch_errors") -> Path:
    """Violin plot of perceived − true temperature at heater switches per approach (paper Fig. 12)."""
    fig, ax = plt.subplots(figsize=(max(5, 1.3 * len(errors) + 2), 4.5))
    names = [k for k, v in errors.items() if len(v)]
    ax.violinplot([errors[k] for k in names], showmedians=True, showextrema=True)
    ax.set_xticks(range(1, len(names) + 1), names, rotation=20)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("perceived − true T at switch (°C)")
    ax.set_title("Error at heater switches")
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, out, stem)


def uncertainty_violins(sigmas: dict[str, np.ndarray], out: Path, stem: str = "uncertainties") -> Path:
    """Violin plot of U′ (reading σ), U (twin σ) and μ (fused σ) over all ticks (paper Fig. 13)."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    names = [k for k, v in sigmas.items() if len(v)]
    ax.violinplot([sigmas[k] for k in names], showmedians=True, showextrema=True)
    ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_ylabel("standard uncertainty (°C)")
    ax.set_title("Uncertainties at every control tick")
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, out, stem)


def flow_pipe(
    time_s: np.ndarray, true_t: np.ndarray, perceived: np.ndarray, sigma: np.ndarray, command: np.ndarray,
    label: str, out: Path, stem: str = "flow_pipe",
) -> Path:
    """One run: true T, perceived T ± 2σ (the flow pipe) and the heater command (paper Fig. 7)."""
    fig, (ax, ax_h) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, height_ratios=(3, 1))
    ax.plot(time_s, true_t, color="C3", lw=1.0, label="true T")
    ax.plot(time_s, perceived, color="C0", lw=1.0, label=f"{label}: perceived T")
    ok = np.isfinite(sigma)
    ax.fill_between(time_s, np.where(ok, perceived - 2 * sigma, np.nan), np.where(ok, perceived + 2 * sigma, np.nan),
                    color="C0", alpha=0.25, label="± 2σ")
    ax.set_ylabel("box temperature (°C)")
    ax.legend(fontsize=8)
    ax_h.step(time_s, command, where="post", color="C1")
    ax_h.set_ylabel("heater")
    ax_h.set_xlabel("time (s)")
    ax.set_title(f"Flow pipe of one run: {label}")
    return _save(fig, out, stem)
