"""Figures (matplotlib, Agg): kept out of the numerical core, imported only by the commands that plot.

Each function writes its figure in the formats of a :class:`Style` (``SCREEN``: PNG and SVG at
screen sizes; ``PAPER``: PDF, SVG and PNG sized for one column of a two-column paper) and returns
the PNG path. Styles are passed, never set globally (``matplotlib.rc_context`` per figure).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np
from matplotlib.lines import Line2D

from twinbench.analysis.compare import INCUBATOR, Quantity
from twinbench.engines.harness import Trace


@dataclass(frozen=True)
class Style:
    """How figures are sized and saved."""

    name: str
    width_in: float | None
    """Figure width in inches (None: each figure's screen size)."""
    font_pt: float
    formats: tuple[str, ...]
    dpi: int


SCREEN = Style("screen", None, 10.0, ("png", "svg"), 120)
"""Screen figures: each figure's own size, PNG at 120 dpi and SVG."""
PAPER = Style("paper", 3.5, 8.0, ("pdf", "svg", "png"), 300)
"""One column of a two-column paper: 3.5 in wide (IEEE and ACM two-column templates: 3.5 in /
88.9 mm column width), 8 pt fonts, vector PDF and SVG (PNG at 300 dpi for previews)."""
STYLES = {"screen": SCREEN, "paper": PAPER}

# --- the one style of every figure: colours, line styles, marks, sizes ------------------------------

APPROACH_COLORS: dict[str, str] = {
    "GT": "#d62728",
    "PT": "#2ca02c",
    "DT": "#98df8a",
    "UAPT": "#393b79",
    "UADT": "#17becf",
    "MDTS": "#1f77b4",
    "UADT-L": "#9c9ede",
    "MDTS-L": "#6b6ecf",
    "KF": "#9467bd",
    "BKF": "#9467bd",
    "EKF": "#ff7f0e",
    "UKF": "#8c564b",
    "BUKF": "#8c564b",
    "EnKF": "#e377c2",
    "PF": "#bcbd22",
    "VKF": "#7f7f7f",
    "IKF": "#c49c94",
    "PKF": "#f7b6d2",
}
"""Each approach's colour in every figure (``report``, the studies, ``reproduce figures``): the
paper's families (Sec. 4.1: red the ground truth, green the classical control, blue the proposal),
one shade per approach; the Kalman filters in the other tab10 colours (twinbench's choice)."""
OTHER_COLORS = ("#aec7e8", "#ffbb78", "#c5b0d5", "#dbdb8d", "#9edae5", "#ff9896", "#c7c7c7")
"""Colours of approaches not in :data:`APPROACH_COLORS` (plug-ins), picked by a hash of the name:
the same approach has the same colour in every figure."""
TRUTH_COLOR = APPROACH_COLORS["GT"]
"""The true plant state (the ground truth's red)."""
READING_COLOR = "k"
"""A recorded or simulated sensor reading."""
DETECTOR_LINESTYLES: dict[str, object] = {
    "none": "-",
    "consistency": "-",
    "consistency-authors": (0, (5, 1)),
    "nis": "--",
    "cusum": ":",
}
"""Each detector's line style where lines of one approach differ by detector (other detectors: "-.")."""
FAULT_LINE: dict[str, object] = {"color": "k", "ls": "--", "lw": 1.0}
"""The vertical line at a fault's onset."""
ALARM_MARK: dict[str, object] = {"marker": "v", "ms": 7, "ls": "none", "mec": "k", "mew": 0.6}
"""The marker at an approach's (first) alarm, in the approach's colour."""
SCREEN_SIZES: dict[str, tuple[float, float]] = {
    "failure": (9.0, 6.0),
    "tradeoff": (7.0, 5.0),
    "violins": (6.0, 4.5),
    "flow_pipe": (9.0, 7.0),
    "flow_pipes": (9.0, 7.0),
    "comparison": (9.0, 5.5),
    "plant": (10.0, 3.6),
    "cost": (12.0, 4.5),
}
"""Screen sizes (in) of the figures; the paper style keeps their aspect at its column width (:func:`_size`)."""


def approach_of(label: str) -> str:
    """The approach of a figure's label: ``MDTS/nis``, ``DIR:MDTS``, ``MDTS (consistency)``, ``MDTS@x=1`` → ``MDTS``."""
    name = label.split("@", 1)[0].split("/", 1)[0].split(" (", 1)[0].strip()
    return name.rsplit(":", 1)[-1] if ":" in name and not name.endswith(":") else name


def approach_color(label: str) -> str:
    """The colour of ``label``'s approach (:data:`APPROACH_COLORS`, else :data:`OTHER_COLORS`)."""
    import zlib

    name = approach_of(label)
    for key, c in APPROACH_COLORS.items():
        if key.casefold() == name.casefold():
            return c
    return OTHER_COLORS[zlib.crc32(name.encode()) % len(OTHER_COLORS)]


def detector_linestyle(detector: str) -> object:
    """The line style of a detector (:data:`DETECTOR_LINESTYLES`, else "-.")."""
    return DETECTOR_LINESTYLES.get(detector, "-.")


def mark_fault_and_alarms(
    ax: plt.Axes,
    fault_s: float | None,
    alarms: dict[str, tuple[float, float]],
    fault_label: bool = True,
) -> None:
    """The fault's onset as a vertical line and each approach's first alarm as a marker at (time,
    value) in its colour, labelled for the legend (``alarms``: label → (time s, y))."""
    if fault_s is not None:
        ax.axvline(fault_s, **FAULT_LINE, label=f"fault onset at {fault_s:g} s" if fault_label else None)  # type: ignore[arg-type]
    for name, (t_a, y) in alarms.items():
        after = "" if fault_s is None else f", {t_a - fault_s:+.0f} s from the fault"
        ax.plot([t_a], [y], color=approach_color(name), **ALARM_MARK, label=f"{name}: first alarm at {t_a:g} s{after}")  # type: ignore[arg-type]


@contextmanager
def _rc(style: Style) -> Iterator[None]:
    with plt.rc_context(
        {
            "font.size": style.font_pt,
            "axes.titlesize": style.font_pt + 1,
            "axes.labelsize": style.font_pt,
            "legend.fontsize": style.font_pt - 1,
            "xtick.labelsize": style.font_pt - 1,
            "ytick.labelsize": style.font_pt - 1,
            "pdf.fonttype": 42,
            "svg.fonttype": "none",
        }
    ):
        yield


def _size(style: Style, w: float, h: float, columns: int = 1) -> tuple[float, float]:
    """The screen size (w, h) in inches, or the style's width (``columns`` = 2: a figure across both
    columns, 7.16 in in the IEEE template) with the aspect kept, 15 % taller for the larger fonts."""
    if style.width_in is None:
        return (w, h)
    width = style.width_in if columns == 1 else 7.16
    return (width, min(width * h / w * 1.15, 1.6 * style.width_in))


def _axes_legend_below(ax: plt.Axes, style: Style) -> None:
    """The legend of ``ax`` under the axes, frameless (one column on a paper, else two; cf.
    :func:`_legend_below`, under the figure)."""
    ax.legend(
        loc="upper center",
        bbox_to_anchor=(0.5, -0.14),
        ncol=1 if style.width_in else 2,
        fontsize="small",
        frameon=False,
    )


def _save(fig: plt.Figure, out: Path, stem: str, style: Style = SCREEN) -> Path:
    png = Path(out) / f"{stem}.png"
    for fmt in style.formats:
        path = Path(out) / f"{stem}.{fmt}"
        fig.savefig(path, dpi=style.dpi if fmt == "png" else None, bbox_inches="tight")
    if "png" not in style.formats:
        fig.savefig(png, dpi=style.dpi, bbox_inches="tight")
    plt.close(fig)
    return png


def _colour_violins(parts: dict[str, object], names: list[str]) -> None:
    """Each violin in its approach's colour (labels that are not approaches keep matplotlib's)."""
    for body, name in zip(parts.get("bodies", []), names):  # type: ignore[attr-defined]
        if approach_of(name).casefold() in {k.casefold() for k in APPROACH_COLORS}:
            body.set_facecolor(approach_color(name))
            body.set_edgecolor(approach_color(name))
            body.set_alpha(0.5)


def _heater_lane(ax: plt.Axes, time_s: np.ndarray, command: np.ndarray, lane: int, color: str) -> None:
    """One heater's lane (``lane`` from the bottom) of the strip below a temperature panel: shaded while on."""
    on = np.asarray(command, dtype=float) > 0.5
    ax.fill_between(time_s, lane + 0.1, lane + 0.9, where=on, step="post", color=color, alpha=0.8, lw=0)
    ax.axhline(lane + 0.1, color=color, lw=0.5)


def _heater_axis(ax: plt.Axes, labels: list[str]) -> None:
    """The axis of the heater strip: a lane per label, the first on top, the time below."""
    n = len(labels)
    ax.set_yticks([n - 1 - i + 0.5 for i in range(n)], labels)
    ax.set_ylim(0, n)
    ax.set_ylabel("heater on")
    ax.set_xlabel("time (s)")


def _legend_below(fig: plt.Figure, ax: plt.Axes, style: Style) -> None:
    """The legend of ``ax``'s artists under the figure (one column on a paper, else two)."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=1 if style.width_in else 2,
        frameon=False,
        fontsize="small",
    )


def failure_figure(
    traces: dict[str, Trace], run: int, fault_time_s: float, out: Path, stem: str = "failure", style: Style = SCREEN
) -> Path:
    """True box temperature of one run for each labelled trace and, below, each trace's heater in its
    own lane (shaded: on), the fault and each alarm marked (paper Fig. 13)."""
    with _rc(style):
        n = max(1, len(traces))
        fig, (ax_t, ax_h) = plt.subplots(
            2, 1, figsize=_size(style, *SCREEN_SIZES["failure"]), sharex=True, height_ratios=(3, 0.6 + 0.5 * n)
        )
        ax_h.axvline(fault_time_s, **FAULT_LINE)  # type: ignore[arg-type]
        t_end = 0.0
        alarms: dict[str, tuple[float, float]] = {}
        for i, (name, tr) in enumerate(traces.items()):
            c = approach_color(name)
            t_end = max(t_end, float(tr.time_s[-1]))
            ax_t.plot(tr.time_s, tr.true_t[run], label=f"{name}: true T", lw=1.2, color=c)
            lane = n - 1 - i
            _heater_lane(ax_h, tr.time_s, tr.command[run], lane, c)
            if tr.alarm_tick[run] >= 0:
                k = int(tr.alarm_tick[run])
                ax_t.axvline(float(tr.time_s[k]), ls=":", color=c, lw=1.0)
                alarms[name] = (float(tr.time_s[k]), float(tr.true_t[run, k]))
        mark_fault_and_alarms(ax_t, fault_time_s, alarms)
        _heater_axis(ax_h, list(traces))
        ax_t.set_ylabel("true box T (°C)")
        fig.tight_layout()
        _legend_below(fig, ax_t, style)
        ax_t.set_title(
            f"Box broken at {fault_time_s:g} s (run {run}); an alarm turns the heater off",
            fontsize="medium" if style.width_in else None,
        )
        return _save(fig, out, stem, style)


def tradeoff_figure(
    rows: list[dict[str, object]], out: Path, stem: str = "detector_tradeoff", style: Style = SCREEN
) -> Path:
    """Median detection latency against false alarms per hour, one curve per approach/detector.

    A setting that detected the small fault in no run (every run alarmed before the fault or
    missed it) has no latency: it is drawn as a hollow marker on the "not detected" line above the
    plot, so no approach/detector disappears from the figure."""
    with _rc(style):
        fig, ax = plt.subplots(figsize=_size(style, *SCREEN_SIZES["tradeoff"]))
        keys = sorted({(str(r["approach"]), str(r["detector"])) for r in rows})
        lats = [float(r["latency_median_s"]) for r in rows if r["latency_median_s"] is not None]  # type: ignore[arg-type]
        top = 1.15 * max(lats) if lats else 1.0
        any_missing = False
        for app, det in keys:
            c, ls = approach_color(app), detector_linestyle(det)
            mine = [r for r in rows if r["approach"] == app and r["detector"] == det]
            pts = [r for r in mine if r["latency_median_s"] is not None]
            none = [r for r in mine if r["latency_median_s"] is None]
            label = f"{app} / {det}" + ("" if pts else " (never detected)")
            if pts:
                fa = np.array([float(r["false_alarms_per_hour"] or 0.0) for r in pts])  # type: ignore[arg-type]
                lat = np.array([float(r["latency_median_s"]) for r in pts])  # type: ignore[arg-type]
                order = np.argsort(fa)
                ax.plot(fa[order], lat[order], marker="o", color=c, ls=ls, label=label)
            if none:
                any_missing = True
                fa = np.array([float(r["false_alarms_per_hour"] or 0.0) for r in none])  # type: ignore[arg-type]
                ax.plot(
                    fa, np.full(fa.size, top), ls="none", marker="o", mfc="none", color=c, label=None if pts else label
                )
        if any_missing:
            ax.axhline(top, color="0.5", ls=":", lw=1, label="not detected (hollow: no latency)")
        ax.set_xscale("symlog", linthresh=0.01)
        fas = [float(r["false_alarms_per_hour"] or 0.0) for r in rows]  # type: ignore[arg-type]
        ax.set_xlim(-0.004, 2.0 * max(fas + [1.0]))
        ax.set_ylim(top=1.06 * top if any_missing else None)
        ax.set_xlabel("false alarms per hour (fault-free runs)")
        ax.set_ylabel("median detection latency (s), small fault")
        ax.set_title("Detector trade-off: G_box × 1.5 at 600 s")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize="small", frameon=False)
        ax.grid(alpha=0.3)
        return _save(fig, out, stem, style)


def switch_error_violins(
    errors: dict[str, np.ndarray],
    out: Path,
    stem: str = "switch_errors",
    style: Style = SCREEN,
    quantity: Quantity = INCUBATOR,
) -> Path:
    """Violin plot of |perceived − true| at the switches per approach — the quantity every table
    averages (the paper's Fig. 11 shows the signed error) — with its median and the mean |error|
    of the tables marked on each violin (``quantity``: a plant model's measured state, in its unit).
    ``errors`` holds the signed errors per approach; their magnitudes are drawn."""
    with _rc(style):
        names = [k for k, v in errors.items() if len(v)]
        mags = {k: np.abs(np.asarray(errors[k], dtype=float)) for k in names}
        fig, ax = plt.subplots(figsize=_size(style, max(5, 1.3 * len(errors) + 2), SCREEN_SIZES["violins"][1]))
        parts = ax.violinplot([mags[k] for k in names], showmedians=True, showextrema=True)
        _colour_violins(parts, names)
        pos = np.arange(1, len(names) + 1)
        ax.plot(
            pos,
            [float(np.mean(mags[k])) for k in names],
            ls="none",
            marker="D",
            color="k",
            label="mean |error| (the tables' figure)",
        )
        ax.plot([], [], color=parts["cmedians"].get_color()[0], label="median |error|; bars: extremes")
        ax.set_xticks(pos, names, rotation=20)
        ax.set_ylim(bottom=0.0)
        ax.set_ylabel(f"|perceived − true {quantity.symbol}| at switch ({quantity.unit})")
        ax.set_title(f"|Error| at {quantity.switches}")
        ax.grid(alpha=0.3, axis="y")
        _axes_legend_below(ax, style)
        return _save(fig, out, stem, style)


def paired_forest(
    block: dict[str, object],
    reference: str,
    out: Path,
    stem: str = "paired_differences",
    style: Style = SCREEN,
    quantity: Quantity = INCUBATOR,
) -> Path:
    """Forest plot of ``compare``'s headline: each label's paired difference in mean |switch
    error| against ``reference`` on common seeds, with its 95 % bootstrap CI (``block``: one
    metric of :func:`twinbench.analysis.compare.compare`; rows of identical runs as one)."""
    from twinbench.analysis.compare import shown_rows

    rows = [(label, r) for label, r in shown_rows(block) if isinstance(r, dict) and "diff" in r]
    with _rc(style):
        fig, ax = plt.subplots(figsize=_size(style, 6, 0.9 + 0.45 * max(len(rows), 1)))
        y = np.arange(len(rows))[::-1]
        d = np.array([float(r["diff"]) for _, r in rows])  # type: ignore[arg-type]
        lo = np.array([float(r["diff_ci95"][0]) for _, r in rows])  # type: ignore[index]
        hi = np.array([float(r["diff_ci95"][1]) for _, r in rows])  # type: ignore[index]
        ax.errorbar(d, y, xerr=[d - lo, hi - d], fmt="o", color="C0", ecolor="C0", capsize=3, ms=4)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_yticks(y, [label for label, _ in rows])
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(5))
        ax.set_xlabel(f"Δ mean |switch error| ({quantity.unit}), 95 % CI; < 0: better than {reference}")
        ax.set_title(f"Paired difference against {reference}, common seeds")
        ax.grid(alpha=0.3, axis="x")
        fig.tight_layout()
        return _save(fig, out, stem, style)


def uncertainty_violins(
    sigmas: dict[str, np.ndarray],
    out: Path,
    stem: str = "uncertainties",
    approach: str = "MDTS",
    style: Style = SCREEN,
    quantity: Quantity = INCUBATOR,
) -> Path:
    """Violin plot of U′ (reading σ), U (twin σ) and μ (fused σ) over all control ticks (paper
    Fig. 12); ``approach`` names whose twin U and fused μ are shown (U′ is the reading's);
    ``quantity``: the unit of the σ's."""
    with _rc(style):
        fig, ax = plt.subplots(figsize=_size(style, *SCREEN_SIZES["violins"]))
        names = [k for k, v in sigmas.items() if len(v)]
        ax.violinplot([sigmas[k] for k in names], showmedians=True, showextrema=True)
        ax.set_xticks(range(1, len(names) + 1), names)
        ax.set_ylabel(f"standard uncertainty ({quantity.unit})")
        ax.set_title(f"U′ of the reading; U and μ of {approach}, at every control tick")
        ax.grid(alpha=0.3, axis="y")
        return _save(fig, out, stem, style)


def flow_pipe(
    time_s: np.ndarray,
    true_t: np.ndarray,
    perceived: np.ndarray,
    sigma: np.ndarray,
    command: np.ndarray,
    label: str,
    out: Path,
    stem: str = "flow_pipe",
    style: Style = SCREEN,
    quantity: Quantity = INCUBATOR,
    fault_s: float | None = None,
    alarm_s: float | None = None,
) -> Path:
    """One run: true T, perceived T ± 2σ (the flow pipe) and the heater command (paper Fig. 5), with
    a zoom panel of 60 s around the largest σ, where the ±2σ band is visible (at the full run's
    scale it is thinner than the line); the zoomed window is shaded in the top panel
    (``quantity``: a plant model's measured state and command instead). ``fault_s``: the fault's
    onset (a vertical line); ``alarm_s``: the run's first alarm (a marker on the perceived T)."""
    with _rc(style):
        fig, (ax, ax_z, ax_h) = plt.subplots(
            3, 1, figsize=_size(style, *SCREEN_SIZES["flow_pipe"]), height_ratios=(3, 2, 0.8)
        )
        ax_h.sharex(ax)
        ok = np.isfinite(sigma)
        lo = np.where(ok, perceived - 2 * sigma, np.nan)
        hi = np.where(ok, perceived + 2 * sigma, np.nan)
        for a in (ax, ax_z):
            sym = quantity.symbol
            c = approach_color(label)
            a.plot(time_s, true_t, color=TRUTH_COLOR, lw=1.0, label=f"true {sym}")
            a.plot(time_s, perceived, color=c, lw=1.0, label=f"{label}: perceived {sym}")
            a.fill_between(time_s, lo, hi, color=c, alpha=0.25, lw=0, label="± 2σ")
            a.set_ylabel(f"box T ({quantity.unit})" if quantity == INCUBATOR else f"{sym} ({quantity.unit})")
        k = int(np.argmax(np.where(ok, sigma, -np.inf))) if ok.any() else len(time_s) // 2
        half = min(30.0, 0.5 * float(time_s[-1] - time_s[0])) or 1.0
        t0 = min(max(float(time_s[k]) - half, float(time_s[0])), float(time_s[-1]) - 2 * half)
        sel = (time_s >= t0) & (time_s <= t0 + 2 * half)
        y = np.concatenate([lo[sel], hi[sel], true_t[sel], perceived[sel]])
        y = y[np.isfinite(y)]
        if y.size:
            pad = 0.1 * (float(y.max() - y.min()) or 1.0)
            ax_z.set_ylim(float(y.min()) - pad, float(y.max()) + pad)
        ax_z.set_xlim(t0, t0 + 2 * half)
        ax.axvspan(t0, t0 + 2 * half, color="0.6", alpha=0.4, lw=0, label="zoomed below")
        if fault_s is not None or alarm_s is not None:
            k_a = int(np.searchsorted(time_s, alarm_s)) if alarm_s is not None else 0
            y_a = float(perceived[min(k_a, len(perceived) - 1)])
            mark_fault_and_alarms(ax, fault_s, {} if alarm_s is None else {label: (float(alarm_s), y_a)})
            if fault_s is not None:
                ax_h.axvline(fault_s, **FAULT_LINE)  # type: ignore[arg-type]
        ax_z.set_title(f"zoom: {2 * half:.0f} s around the largest σ", fontsize="small")
        ax_z.set_xlabel("time (s)")
        ax.legend(
            loc="lower center",
            bbox_to_anchor=(0.5, 1.0),
            ncol=2 if style.width_in else 4,
            fontsize="small",
            frameon=False,
        )
        ax_h.step(time_s, command, where="post", color="C1")
        ax_h.set_yticks([0, 1], ["off", "on"])
        ax_h.set_ylabel(quantity.actuator)
        ax_h.set_xlabel("time (s)")
        fig.suptitle(f"Flow pipe of one run: {label}")
        fig.tight_layout()
        return _save(fig, out, stem, style)


REPLAY_EVENT_STYLE = {
    "lid": {"color": "0.80", "label": "lid open"},
    "object": {"color": "#f6d7a7", "label": "object in the box"},
}
"""Shading of the labelled windows in the replay figure."""


ANNOTATION_TEXTS_MAX = 40
"""Most annotations whose text the replay figure writes beside their line; with more, the lines
alone (the texts would overlap into a grey band, and each costs a text layout per file)."""


def _replay_annotations(ax: plt.Axes, shown: list[tuple[float, str]]) -> object:
    """The annotations of a replay panel: a dashed line each, with its text while there are at most
    :data:`ANNOTATION_TEXTS_MAX`; returns the lines' legend handle."""
    ts = np.array([t for t, _ in shown], dtype=float)
    nan = np.full(ts.shape, np.nan)
    line = ax.plot(  # one path for every line: a line and a text per annotation made 50 000 slow
        np.column_stack([ts, ts, nan]).ravel(),
        np.tile([0.0, 1.0, np.nan], ts.size),
        transform=ax.get_xaxis_transform(),
        color="C7",
        ls="--",
        lw=0.9,
        label="annotation",
    )[0]
    for t_n, text in shown if len(shown) <= ANNOTATION_TEXTS_MAX else ():
        ax.text(
            t_n,
            0.03,
            f" {text}",
            transform=ax.get_xaxis_transform(),
            fontsize="x-small",
            color="C7",
            rotation=90,
            va="bottom",
            ha="left",
            clip_on=True,
        )
    return line


class ReplayScoring(NamedTuple):
    """What the replay figure marks as scored: the detector whose runs it draws (None: the alarm-free
    runs) and the margin after each event window within which an alarm counts as a detection."""

    scored: str | None = None
    margin_s: float = 60.0


ZOOMS_MAX = 6
"""Most event windows the replay figure gives a zoom panel of (the first ones in time)."""


def _time_unit(duration_s: float) -> tuple[float, str]:
    """Seconds per unit of the replay figure's time axis and its name: hours for a recording over
    an hour, minutes otherwise."""
    return (3600.0, "h") if duration_s > 3600.0 else (60.0, "min")


def _in_windows(t: np.ndarray, wins: list[tuple[float, float]], margin_s: float) -> np.ndarray:
    """Which times fall in a window [start, end + margin] (replay's scoring windows)."""
    inside = np.zeros(len(t), dtype=bool)
    for w0, w1 in wins:
        inside |= (t >= w0) & (t <= w1 + margin_s)
    return inside


def _alarm_marks(
    ax: plt.Axes, t_s: np.ndarray, y: float, inside: np.ndarray, scale: float, colour: str
) -> list[object]:
    """An alarm strip at height y: detections (inside a window) as filled triangles, false alarms
    (outside every window) as crosses; returns the artists drawn (detections first)."""
    arts = []
    for mask, marker, ms in ((inside, "v", 6), (~inside, "x", 6)):
        if mask.any():
            arts.append(
                ax.plot(t_s[mask] / scale, np.full(int(mask.sum()), y), ls="none", marker=marker, ms=ms, color=colour)[
                    0
                ]
            )
    return arts


def _shade_events(
    ax: plt.Axes, events: list[tuple[tuple[float, float], str]], t0: float, t_end: float, scale: float
) -> dict[str, object]:
    """Each event window (window, label) inside [t0, t_end] shaded in its label's colour, on a time
    axis in units of ``scale`` s; returns one legend handle per label drawn."""
    handles: dict[str, object] = {}
    for (w0, w1), label in events:
        if w0 > t_end or min(w1, t_end) < t0:
            continue
        st = REPLAY_EVENT_STYLE[label]
        handles[st["label"]] = ax.axvspan(
            max(w0, t0) / scale, min(w1, t_end) / scale, color=st["color"], zorder=0, lw=0, label=st["label"]
        )
    return handles


def _replay_zoom(
    ax: plt.Axes,
    win: tuple[float, float],
    label: str,
    time_s: np.ndarray,
    reading_c: np.ndarray,
    models: dict[str, tuple[np.ndarray, np.ndarray]],
    scored_alarms: dict[str, np.ndarray],
    margin_s: float,
) -> None:
    """One event's zoom: from 2 min before it to 2 min after its scoring window, in minutes from
    its start; the reading, each approach's prior and the scored detector's alarms per approach."""
    w0, w1 = win
    lo_t, hi_t = w0 - 120.0, w1 + margin_s + 120.0
    sel = (time_s >= lo_t) & (time_s <= hi_t)
    x = (time_s[sel] - w0) / 60.0
    ax.axvspan(0.0, (w1 - w0) / 60.0, color=REPLAY_EVENT_STYLE[label]["color"], zorder=0, lw=0)
    ax.plot(x, reading_c[sel], color=READING_COLOR, lw=0.8)
    for name, (mean, _) in models.items():
        ax.plot(x, mean[sel], color=approach_color(name), lw=0.9)
    if sel.any():
        lo, hi = float(np.nanmin(reading_c[sel])), float(np.nanmax(reading_c[sel]))
        span = hi - lo if hi > lo else 1.0
        for i, (name, t_a) in enumerate(scored_alarms.items()):
            t_in = t_a[(t_a >= lo_t) & (t_a <= hi_t)]
            ax.plot(
                (t_in - w0) / 60.0,
                np.full(t_in.size, hi + span * (0.1 + 0.12 * i)),
                ls="none",
                marker="v",
                ms=5,
                color=approach_color(name),
            )
        ax.set_ylim(lo - 0.1 * span, hi + span * (0.16 + 0.12 * len(scored_alarms)))
    ax.set_xlim((lo_t - w0) / 60.0, (hi_t - w0) / 60.0)
    ax.set_title(f"{REPLAY_EVENT_STYLE[label]['label']} at {w0 / 60.0:.1f} min", fontsize="small", pad=2)
    ax.set_xlabel("min from its start", fontsize="small")
    ax.tick_params(labelsize="x-small")


def replay_axes(
    time_s: np.ndarray,
    reading_c: np.ndarray,
    models: dict[str, tuple[np.ndarray, np.ndarray]],
    alarms: dict[str, np.ndarray],
    windows_s: tuple[tuple[float, float], ...] | None,
    object_windows_s: tuple[tuple[float, float], ...] = (),
    annotations: tuple[tuple[float, str], ...] = (),
    scoring: ReplayScoring = ReplayScoring(),
) -> plt.Figure:
    """The replay figure (see :func:`replay_figure`), not saved: one panel per approach, a row of
    zoom panels, one per event window (at most :data:`ZOOMS_MAX`), and one legend for the whole
    figure in a strip above the panels (so it never covers the data)."""
    scored, margin_s = scoring
    names = list(models)
    n = len(names)
    events = sorted([(w, "lid") for w in windows_s or ()] + [(w, "object") for w in object_windows_s])
    zooms = events[:ZOOMS_MAX]
    height = 1.0 + 2.3 * n + (2.2 if zooms else 0.0)
    fig = plt.figure(figsize=(10, height))
    top = 1.0 - 0.95 / height  # the legend strip: 0.95 in
    gs = fig.add_gridspec(
        n + (1 if zooms else 0),
        max(1, len(zooms)),
        left=0.08,
        right=0.98,
        bottom=0.55 / height + 0.02,
        top=top,
        hspace=0.42 if zooms else 0.32,
        wspace=0.3,
        height_ratios=[1.0] * n + ([0.9] if zooms else []),
    )
    axes = [fig.add_subplot(gs[0, :])]
    axes += [fig.add_subplot(gs[i, :], sharex=axes[0]) for i in range(1, n)]
    dets = sorted({k.split("/", 1)[1] for k in alarms})
    t0, t_end = float(time_s[0]), float(time_s[-1])
    scale, unit = _time_unit(t_end - t0)
    lo, hi = float(np.nanmin(reading_c)), float(np.nanmax(reading_c))
    span = hi - lo if hi > lo else 1.0
    handles: dict[str, object] = {}
    run = "alarm-free run" if scored is None else f"run scored with {scored}"
    pri, band = "prior T (alarm-free run)" if scored is None else "prior T (scored run)", "prior T ± 2σ"
    wins = [w for w, _ in events]
    x = time_s / scale
    for ax, name in zip(axes, names):
        mean, sigma = models[name]
        c = approach_color(name)
        handles["reading"] = ax.plot(x, reading_c, color=READING_COLOR, lw=0.8, label="reading")[0]
        handles[pri] = ax.plot(x, mean, color=c, lw=1.0, label=pri)[0]
        handles[band] = ax.fill_between(x, mean - 2 * sigma, mean + 2 * sigma, color=c, alpha=0.2, lw=0, label=band)
        for j, det in enumerate(dets):
            t_a = np.asarray(alarms.get(f"{name}/{det}", ()), dtype=float)
            if t_a.size:
                marks = _in_windows(t_a, wins, margin_s)
                arts = _alarm_marks(ax, t_a, hi + span * (0.08 + 0.07 * j), marks, scale, f"C{j + 1}")
                arts[0].set_label(f"alarm: {det}")
                handles[f"alarm: {det}"] = arts[0]
        handles.update(_shade_events(ax, events, t0, t_end, scale))
        shown = [(t_n / scale, text) for t_n, text in annotations if t0 <= t_n <= t_end]
        if shown:
            handles["annotation"] = _replay_annotations(ax, shown)
        ax.set_ylim(lo - 0.12 * span, hi + span * (0.14 + 0.07 * len(dets)))
        ax.set_xlim(t0 / scale, t_end / scale)
        ax.set_ylabel("box T (°C)")
        # y fixed at the top (where matplotlib's automatic placement puts it: no top axis here) spares
        # the per-draw search for overlapping artists, a third of the figure's drawing time
        ax.set_title(f"{name}: prior of the {run}; markers: alarms of each detector's run", pad=3, y=1.0)
        if ax is not axes[-1]:
            ax.tick_params(labelbottom=False)
    axes[-1].set_xlabel(f"time from first sample ({unit})")
    if any(len(v) for v in alarms.values()):
        handles["detection"] = Line2D([], [], ls="none", marker="v", color="0.35", label="alarm in a window")
        handles["false alarm"] = Line2D([], [], ls="none", marker="x", color="0.35", label="false alarm")
    first = dets[0] if dets else None
    key = scored if scored is not None else first
    scored_alarms = {a: np.asarray(alarms[f"{a}/{key}"], dtype=float) for a in names if f"{a}/{key}" in alarms}
    for i, (w, label) in enumerate(zooms):
        zax = fig.add_subplot(gs[n, i])
        _replay_zoom(zax, w, label, time_s, reading_c, models, scored_alarms, margin_s)
        if i == 0:
            zax.set_ylabel(f"box T (°C); ▼ {key}" if key else "box T (°C)", fontsize="small")
    _replay_legend(fig, handles, ["reading", pri, band, *(f"alarm: {d}" for d in dets)], height)
    return fig


def _replay_legend(fig: plt.Figure, handles: dict[str, object], first: list[str], height_in: float) -> None:
    """The replay figure's one legend, in the strip above the panels: the series ``first``, then
    the two alarm marks, the event shadings and the annotations, each that was drawn."""
    order = [
        *first,
        "detection",
        "false alarm",
        *(st["label"] for st in REPLAY_EVENT_STYLE.values()),
        "annotation",
    ]
    labels = [k for k in order if k in handles]
    fig.legend(
        [handles[k] for k in labels],
        [handles[k].get_label() for k in labels],  # type: ignore[attr-defined]
        loc="upper center",
        bbox_to_anchor=(0.5, 1.0 - 0.08 / height_in),
        ncol=min(5, len(labels)),
        fontsize="small",
        frameon=False,
    )


def reset_share_figure(
    shares: dict[str, tuple[np.ndarray, np.ndarray]], out: Path, stem: str = "reset_share", style: Style = SCREEN
) -> Path:
    """The share of samples with a sync per hour of a recording, one step line per approach
    (``shares``: approach → (hour start, h; share)), from 0 (the twin runs free) to 1 (it reads the
    sensor at every sample: no twin)."""
    with _rc(style):
        fig, ax = plt.subplots(figsize=_size(style, 6.0, 3.2))
        for name, (hours, share) in shares.items():
            if hours.size == 0:
                continue
            x = np.r_[hours, hours[-1] + 1.0]
            ax.step(x, np.r_[share, share[-1]], where="post", color=approach_color(name), label=name)
        ax.set_xlabel("time in the recording (h)")
        ax.set_ylabel("share of samples with a sync")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
        ax.set_title("Syncs per hour of the recording (alarm-free runs)")
        return _save(fig, out, stem, style)


def replay_figure(
    time_s: np.ndarray,
    reading_c: np.ndarray,
    models: dict[str, tuple[np.ndarray, np.ndarray]],
    alarms: dict[str, np.ndarray],
    windows_s: tuple[tuple[float, float], ...] | None,
    out: Path,
    stem: str = "replay",
    object_windows_s: tuple[tuple[float, float], ...] = (),
    annotations: tuple[tuple[float, str], ...] = (),
    style: Style = SCREEN,
    formats: tuple[str, ...] | None = None,
    scoring: ReplayScoring = ReplayScoring(),
) -> Path:
    """Replay of a recording: per approach, the reading and the model's prior T ± 2σ of the run
    scored with detector ``scoring.scored`` (None: the alarm-free run), with each detector's alarms
    of that approach as markers — ▼ inside an event window [start, end + ``scoring.margin_s``], × outside every
    window (the false alarms of replay's scoring); lid openings shaded grey, objects in the box
    shaded orange, annotations (set-point changes, unknown codes) as dashed lines with their text;
    time in minutes, or hours for a recording over an hour; below, one zoom panel per event window
    (the first :data:`ZOOMS_MAX`) with the reading, every approach's prior and the ``scored``
    detector's alarms (else the first detector's). σ bands are clipped to the panel.

    ``formats``: the files to write (default: the style's; PNG is always written). The screen
    style's layout is explicit (:func:`replay_axes` places panels and legend inside the frame), so
    its files are saved without a tight bounding box: one drawing per file instead of two."""
    with _rc(style):
        fig = replay_axes(time_s, reading_c, models, alarms, windows_s, object_windows_s, annotations, scoring)
        if style.width_in is not None:  # across both columns of a paper, the aspect kept
            w, h = fig.get_size_inches()
            fig.set_size_inches(*_size(style, float(w), float(h), columns=2))
            return _save(fig, out, stem, style if formats is None else replace(style, formats=formats))
        png = Path(out) / f"{stem}.png"
        for fmt in dict.fromkeys(("png", *(style.formats if formats is None else formats))):
            fig.savefig(Path(out) / f"{stem}.{fmt}", dpi=style.dpi if fmt == "png" else None)
        plt.close(fig)
        return png


def flow_pipes_figure(
    time_s: np.ndarray,
    true_t: np.ndarray,
    pipes: dict[str, tuple[np.ndarray, np.ndarray]],
    out: Path,
    k_sigma: float = 2.0,
    stem: str = "flow_pipes",
    style: Style = SCREEN,
) -> Path:
    """Flow pipes mean ± k σ of T for each propagation rule on one plot, truth on top; σ(t) below."""
    with _rc(style):
        return _flow_pipes(time_s, true_t, pipes, out, k_sigma, stem, style)


def _flow_pipes(
    time_s: np.ndarray,
    true_t: np.ndarray,
    pipes: dict[str, tuple[np.ndarray, np.ndarray]],
    out: Path,
    k_sigma: float,
    stem: str,
    style: Style,
) -> Path:
    fig, (ax_t, ax_s) = plt.subplots(
        2, 1, figsize=_size(style, *SCREEN_SIZES["flow_pipes"]), sharex=True, height_ratios=(3, 2)
    )
    styles = ("-", "--", ":", "-.")
    for i, (name, (mean, sigma)) in enumerate(pipes.items()):
        c, ls = f"C{i}", styles[i % len(styles)]
        lo, hi = mean - k_sigma * sigma, mean + k_sigma * sigma
        ax_t.fill_between(time_s, lo, hi, color=c, alpha=0.15, lw=0)
        ax_t.plot(time_s, lo, color=c, lw=1.0, ls=ls, label=f"{name}: mean ± {k_sigma:g}σ")
        ax_t.plot(time_s, hi, color=c, lw=1.0, ls=ls)
        ax_s.plot(time_s, sigma, color=c, lw=1.4, ls=ls, label=name)
    ax_t.plot(time_s, true_t, color=TRUTH_COLOR, lw=0.8, ls="--", label="true plant")
    ax_t.set_ylabel("box temperature (°C)")
    ax_t.legend(fontsize="small", loc="lower right")
    ax_t.set_title("Open-loop twin under one heater schedule: flow pipes of three propagation rules")
    ax_s.set_yscale("log")
    ax_s.set_ylabel("σ_T (°C)")
    ax_s.set_xlabel("time (s)")
    ax_s.legend(fontsize="small")
    ax_s.grid(alpha=0.3, which="both")
    return _save(fig, out, stem, style)


def tradeoff_front_figure(
    points: list[dict[str, object]], out: Path, stem: str = "tradeoff_front", style: Style = SCREEN
) -> Path:
    """Communication against accuracy: error vs syncs per hour (log), one curve per approach.

    ``points`` are rows of :class:`twinbench.studies.tradeoff.FrontPoint` as dicts. One column of panels per
    semantics; top mean |switch error| (95 % CI bars), bottom RMSE over all ticks. End points
    (parameter "none") are markers; one with no syncs is drawn as a dotted line across the panel
    with its marker at the left edge (log x has no 0).
    """
    with _rc(style):
        sems = list(dict.fromkeys(str(p["semantics"]) for p in points))
        apps = list(dict.fromkeys(str(p["approach"]) for p in points))
        colour = {a: approach_color(a) for a in apps}
        pos = [float(p["syncs_per_hour"]) for p in points if float(p["syncs_per_hour"]) > 0]  # type: ignore[arg-type]
        x_zero = 0.5 * min(pos) if pos else 1.0
        metrics_ = (
            ("mean_abs_switch_error_c", "ci_lo", "ci_hi", "mean |switch error| (°C)"),
            ("rmse_c", "rmse_ci_lo", "rmse_ci_hi", "RMSE over all ticks (°C)"),
        )
        fig, axes = plt.subplots(
            2,
            len(sems),
            figsize=_size(style, 6.5 * len(sems), 8, columns=min(2, len(sems))),
            sharex=True,
            squeeze=False,
        )
        for j, sem in enumerate(sems):
            rows = [p for p in points if p["semantics"] == sem]
            for i, (key, lo_k, hi_k, ylabel) in enumerate(metrics_):
                ax = axes[i, j]
                for app in dict.fromkeys(str(p["approach"]) for p in rows):
                    pts = [p for p in rows if p["approach"] == app]
                    x = np.array([float(p["syncs_per_hour"]) for p in pts])  # type: ignore[arg-type]
                    y = np.array([float(p[key]) for p in pts])  # type: ignore[arg-type]
                    lo = np.array([float(p[lo_k]) for p in pts])  # type: ignore[arg-type]
                    hi = np.array([float(p[hi_k]) for p in pts])  # type: ignore[arg-type]
                    err = np.vstack([np.maximum(y - lo, 0.0), np.maximum(hi - y, 0.0)])
                    if all(p["parameter"] == "none" for p in pts):
                        for xk, yk, ek in zip(x, y, err.T):
                            end = xk > 0  # an end point (star); no sync: a line and a diamond at the left edge
                            if not end:
                                ax.axhline(yk, color=colour[app], ls=":", lw=1.2)
                            ax.errorbar(
                                [xk if end else x_zero],
                                [yk],
                                yerr=ek[:, None],
                                marker="*" if end else "D",
                                ms=12 if end else 7,
                                ls="none",
                                color=colour[app],
                                label=f"{app} (end point)" if end else f"{app} (no sync; drawn at left edge)",
                            )
                        continue
                    ok = x > 0
                    order = np.argsort(x[ok])
                    ax.errorbar(
                        x[ok][order],
                        y[ok][order],
                        yerr=err[:, ok][:, order],
                        marker="o",
                        ms=4,
                        lw=1.2,
                        capsize=2,
                        color=colour[app],
                        label=app,
                    )
                ax.set_xscale("log")
                ax.set_ylabel(ylabel)
                ax.grid(alpha=0.3, which="both")
                if i == 0:
                    ax.set_title(f"{sem} semantics")
                    ax.legend(fontsize="x-small", loc="best")
            axes[1, j].set_xlabel("syncs per hour (log; 1200/h = every 3 s tick)")
        fig.suptitle("Communication against accuracy: MDTS vs triggered Kalman filters (same seeds)")
        return _save(fig, out, stem, style)


def tradeoff_cost_figure(
    rows: list[dict[str, object]], out: Path, stem: str = "tradeoff_cost", style: Style = SCREEN
) -> Path:
    """Cost against accuracy: mean |switch error| (95 % CI) and RMSE against the filter's wall time
    per run and tick (log), one marker per approach (rows of ``twinbench.studies.tradeoff.run_cost``)."""
    with _rc(style):
        return _tradeoff_cost(rows, out, stem, style)


def _tradeoff_cost(rows: list[dict[str, object]], out: Path, stem: str, style: Style) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=_size(style, *SCREEN_SIZES["cost"], columns=2), squeeze=False)
    for i, (key, lo_k, hi_k, ylabel) in enumerate(
        (
            ("mean_abs_switch_error_c", "ci_lo", "ci_hi", "mean |switch error| (°C)"),
            ("rmse_c", None, None, "RMSE over all ticks (°C)"),
        )
    ):
        ax = axes[0, i]
        for r in rows:
            x, y = float(r["filter_us_per_run_step"]), float(r[key])  # type: ignore[arg-type]
            yerr = None
            if lo_k is not None:
                yerr = [[max(y - float(r[lo_k]), 0.0)], [max(float(r[hi_k]) - y, 0.0)]]  # type: ignore[arg-type]
            ax.errorbar(
                [x],
                [y],
                yerr=yerr,
                marker="o",
                ms=6,
                ls="none",
                capsize=3,
                color=approach_color(str(r["approach"])),
                label=str(r["approach"]),
            )
            ax.annotate(str(r["approach"]), (x, y), textcoords="offset points", xytext=(4, 4), fontsize="x-small")
        ax.set_xscale("log")
        ax.set_xlabel("filter wall time per run and tick (µs, this machine)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize="x-small")
    fig.suptitle("cost against accuracy (per-tick filters, closed loop, same seeds)")
    fig.tight_layout()
    return _save(fig, out, stem, style)


def realdata_figure(
    cells: list[tuple[str, str, float | None, float | None]],
    approaches: tuple[str, ...],
    detectors: tuple[str, ...],
    out: Path,
    stem: str = "realdata",
    style: Style = SCREEN,
) -> Path:
    """Two heat maps, approach (rows) × detector (columns), over every replayed recording: the share
    of event windows detected and the false alarms per hour outside them (pooled totals; square-root
    colour scale; grey "–": not run or nothing to score). ``cells``: (approach, detector, detected
    share, false alarms per h)."""
    share = np.full((len(approaches), len(detectors)), np.nan)
    fa = np.full_like(share, np.nan)
    for a, d, s, f in cells:
        i, j = approaches.index(a), detectors.index(d)
        share[i, j] = np.nan if s is None else s
        fa[i, j] = np.nan if f is None else f
    top = max(1.0, float(np.nanmax(fa))) if np.isfinite(fa).any() else 1.0
    panels = (
        (share, "event windows detected (share)", "viridis", matplotlib.colors.Normalize(0.0, 1.0), "{:.2f}"),
        (
            fa,
            "false alarms per hour outside the windows",
            "magma_r",
            matplotlib.colors.PowerNorm(0.5, 0.0, top),
            "{:.1f}",
        ),
    )
    with _rc(style):
        w = 3.0 + 0.75 * len(detectors)
        fig, axes = plt.subplots(1, 2, figsize=_size(style, 2 * w, 1.5 + 0.42 * len(approaches), 2), squeeze=False)
        for ax, (m, title, cmap, norm, fmt) in zip(axes[0], panels):
            cm = plt.get_cmap(cmap).with_extremes(bad="0.85")
            im = ax.imshow(np.ma.masked_invalid(m), cmap=cm, norm=norm, aspect="auto")
            for (i, j), v in np.ndenumerate(m):
                r, g, b, _ = cm(norm(v)) if np.isfinite(v) else (1.0, 1.0, 1.0, 1.0)
                dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5
                text = fmt.format(v) if np.isfinite(v) else "–"
                ax.text(j, i, text, ha="center", va="center", fontsize="x-small", color="w" if dark else "k")
            ax.set_xticks(range(len(detectors)), detectors, rotation=45, ha="right")
            ax.set_yticks(range(len(approaches)), approaches)
            ax.set_title(title)
            fig.colorbar(im, ax=ax, shrink=0.8)
        fig.tight_layout()
        return _save(fig, out, stem, style)


def plant_figure(name: str, traces: dict[str, Trace], unit: str, state: str, out: Path, style: Style = SCREEN) -> Path:
    """One plant of ``reproduce plants`` in the paper's style: |switch error| per approach (violins in
    each approach's colour with the median and the tables' mean |error| marked, as ``report``'s
    :func:`switch_error_violins`), and run 0 of MDTS (else the first approach) over the first tenth
    of the run with its ±2σ band."""
    from twinbench.analysis.metrics import switch_errors

    with _rc(style):
        fig, (ax1, ax2) = plt.subplots(
            1, 2, figsize=_size(style, *SCREEN_SIZES["plant"], columns=2), constrained_layout=True
        )
        mags = {n: np.abs(switch_errors(tr).error) for n, tr in traces.items()}
        names = [n for n in traces if mags[n].size]
        pos = np.arange(1, len(names) + 1)
        if names:
            _colour_violins(ax1.violinplot([mags[n] for n in names], showmedians=True, showextrema=True), names)
            ax1.plot(pos, [float(np.mean(mags[n])) for n in names], ls="none", marker="D", color="k", ms=3)
        ax1.set_xticks(pos, names, rotation=45)
        ax1.set_ylim(bottom=0.0)
        ax1.set_ylabel(f"|perceived − true| at switches ({unit})")
        ax1.set_title(f"{name}: |error| at switches (◆: mean)")
        shown = "MDTS" if "MDTS" in traces else next(iter(traces))
        tr, c = traces[shown], approach_color(shown)
        w = tr.time_s <= tr.time_s[-1] / 10  # the first tenth of the run: the ±2σ band is visible
        t, x, s = tr.time_s[w], tr.perceived_t[0, w], tr.perceived_sigma[0, w]
        ax2.plot(t, tr.true_t[0, w], color=TRUTH_COLOR, lw=1, label="true")
        ax2.plot(t, x, color=c, lw=0.8, label=f"{shown} perceived")
        ax2.fill_between(t, x - 2 * s, x + 2 * s, color=c, alpha=0.25, label="±2σ")
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel(f"{state} ({unit})")
        ax2.set_title(f"run 0, {shown}{' (paper semantics)' if shown == 'MDTS' else ''}, first {t[-1]:g} s")
        ax2.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
        return _save(fig, out, f"plant_{name}", style)


def plant_fault_figure(
    name: str,
    fault: str,
    traces: dict[str, Trace],
    fault_s: float,
    unit: str,
    state: str,
    out: Path,
    style: Style = SCREEN,
) -> Path:
    """One plant's fault in ``reproduce plants``: run 0 of each approach/detector (``traces``), its
    true and perceived measured state, the fault's onset and each one's first alarm marked
    (``fault_<plant>.png``)."""
    with _rc(style):
        fig, ax = plt.subplots(figsize=_size(style, *SCREEN_SIZES["comparison"]))
        alarms: dict[str, tuple[float, float]] = {}
        for label, tr in traces.items():
            c, ls = approach_color(label), detector_linestyle(label.split("/", 1)[-1])
            ax.plot(tr.time_s, tr.perceived_t[0], color=c, ls=ls, lw=1.0, label=f"{label}: perceived")
            if tr.alarm_tick[0] >= 0:
                k = int(tr.alarm_tick[0])
                alarms[label] = (float(tr.time_s[k]), float(tr.perceived_t[0, k]))
        label0, first = next(iter(traces.items()))  # each approach drives its own plant: one truth drawn
        ax.plot(first.time_s, first.true_t[0], color=TRUTH_COLOR, lw=0.8, label=f"true, the plant {label0} drives")
        mark_fault_and_alarms(ax, fault_s, alarms)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{state} ({unit})")
        ax.set_title(f"{name}: fault {fault} at {fault_s:g} s, run 0")
        ax.grid(alpha=0.3)
        _axes_legend_below(ax, style)
        return _save(fig, out, f"fault_{name}", style)


@dataclass(frozen=True)
class PaperLine:
    """One approach in a figure of ``reproduce figures``: the T its controller uses (drawn solid,
    ± 2σ shaded where ``sigma`` is given), the true T of the plant it drives (thin, dashed) and its
    heater command (a lane below)."""

    label: str
    color: str
    perceived: np.ndarray
    true_t: np.ndarray | None
    sigma: np.ndarray | None
    command: np.ndarray
    what: str = "T used by its controller"
    """The legend's name of the solid line."""


def paper_comparison(
    time_s: np.ndarray,
    lines: tuple[PaperLine, ...],
    title: str,
    out: Path,
    stem: str,
    style: Style = SCREEN,
    window: tuple[float, float] | None = None,
    thresholds: tuple[float, ...] = (),
) -> Path:
    """One run of each approach: the temperature its controller uses (± 2σ for the uncertainty-
    aware ones), its plant's true temperature, and each heater in its own lane below (paper Figs.
    3, 4, 6, 7 and 9); ``window``: only that time span (a zoom); ``thresholds``: dotted levels."""
    sel = np.ones(time_s.shape, dtype=bool) if window is None else (time_s >= window[0]) & (time_s <= window[1])
    t = time_s[sel]
    with _rc(style):
        n = len(lines)
        fig, (ax_t, ax_h) = plt.subplots(
            2, 1, figsize=_size(style, *SCREEN_SIZES["comparison"]), sharex=True, height_ratios=(3, 0.6 + 0.45 * n)
        )
        for level in thresholds:
            ax_t.axhline(level, color="0.4", ls=":", lw=0.9)
        for i, ln in enumerate(lines):
            x = ln.perceived[sel]
            if ln.sigma is not None:
                s = ln.sigma[sel]
                ax_t.fill_between(t, x - 2 * s, x + 2 * s, color=ln.color, alpha=0.2, lw=0, label=f"{ln.label}: ± 2σ")
            marker = "." if window is not None else None
            ax_t.plot(t, x, color=ln.color, lw=1.1, marker=marker, ms=3, label=f"{ln.label}: {ln.what}")
            if ln.true_t is not None:
                ax_t.plot(t, ln.true_t[sel], color=ln.color, lw=0.8, ls="--", alpha=0.8, label=f"{ln.label}: true T")
            lane = n - 1 - i
            _heater_lane(ax_h, t, ln.command[sel], lane, ln.color)
        _heater_axis(ax_h, [ln.label for ln in lines])
        ax_t.set_ylabel("box T (°C)")
        ax_t.set_title(title, fontsize="medium" if style.width_in else None)
        ax_t.grid(alpha=0.3)
        fig.tight_layout()
        _legend_below(fig, ax_t, style)
        return _save(fig, out, stem, style)


def paper_violins(
    values: dict[str, np.ndarray], ylabel: str, title: str, out: Path, stem: str, style: Style = SCREEN
) -> Path:
    """Violins of the values of each label as they are (signed), medians and extremes marked, a
    zero line (paper Figs. 11 and 12)."""
    with _rc(style):
        names = [k for k, v in values.items() if len(v)]
        fig, ax = plt.subplots(figsize=_size(style, max(5.0, 1.3 * len(names) + 2), SCREEN_SIZES["violins"][1]))
        if names:
            parts = ax.violinplot(
                [np.asarray(values[k], dtype=float) for k in names], showmedians=True, showextrema=True
            )
            _colour_violins(parts, names)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xticks(range(1, len(names) + 1), names)
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize="medium" if style.width_in else None)
        ax.grid(alpha=0.3, axis="y")
        return _save(fig, out, stem, style)
