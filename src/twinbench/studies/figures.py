"""``twinbench reproduce figures``: every data figure of the paper, regenerated from one seeded run each.

The paper's LaTeX source numbers its figures 1-13 in the order they begin (one counter for
``figure``, ``figure*`` and ``wrapfigure``); 1, 2, 8 and 10 are a photo and diagrams. The others
show data:

* Sec. 3.1: the physical twin's noisy run (Fig. 3) and its early switch (Fig. 4).
* Sec. 3.2: the digital twin's growing uncertainty (Fig. 5).
* Sec. 4.1: GT against PT and UAPT (Fig. 6), and against DT and UADT (Fig. 7).
* Sec. 4.2: GT against PT and MDTS (Fig. 9).
* Sec. 5.1: the violins of the switch errors (Fig. 11). The violins of the uncertainties (Fig. 12).
* Sec. 5.2: the failure run, the heater turned off by the alarm (Fig. 13).

Single-run figures show run 0 of the experiment seed (the same run as ``trace_run0.csv`` of
``reproduce paper`` and ``failure.png`` of ``reproduce failure`` on that seed: a run's numbers
depend only on the seed and its index); the violins use ``--runs`` runs. Each figure is written as
``figNN_<slug>.png`` (and ``.svg``, or the ``--style paper`` formats) with the data it draws in
``figNN_<slug>.csv``; ``captions.md`` says for each what matches the paper and what differs, with
the source of each difference (the paper's section, the authors' code, or twinbench's choice), and
``index.csv`` lists figure number, LaTeX label and files.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from twinbench.analysis import metrics
from twinbench.core.errors import TwinbenchError
from twinbench.detectors import base as detectors
from twinbench.engines import harness
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import approach
from twinbench.output import progress as console
from twinbench.output import results
from twinbench.studies import base
from twinbench.system import controllers, plants
from twinbench.system.controllers import BangBang
from twinbench.system.faults import reference_fault
from twinbench.system.scenario import Scenario, paper_scenario

if TYPE_CHECKING:
    from twinbench.output.figures import PaperLine

ProgressFn = Callable[[str], None]


@dataclass(frozen=True)
class PaperFigure:
    """One data figure of the paper: its number and ``\\label`` in the LaTeX source, the section it
    is in, our file stem's slug and the paper's caption (its first sentence)."""

    number: int
    label: str
    section: str
    slug: str
    caption: str

    @property
    def stem(self) -> str:
        return f"fig{self.number:02d}_{self.slug}"


FIGURES: tuple[PaperFigure, ...] = (
    PaperFigure(
        3,
        "fig:physical_noisy_run",
        "3.1",
        "pt_noisy_run",
        "Evolution of the incubator box temperature and the heater control of the classical control (Physical Twin).",
    ),
    PaperFigure(
        4,
        "fig:zoomError",
        "3.1",
        "pt_early_switch",
        "Error of physical twin with respect to measurand system (ground truth), leading to an early switch "
        "of the heater.",
    ),
    PaperFigure(
        5,
        "fig:model_uncertain_run",
        "3.2",
        "uadt_flow_pipe",
        "Evolution of the incubator temperature and the heater control of the uncertainty-aware model based "
        "control (Uncertainty-Aware Digital Twin).",
    ),
    PaperFigure(
        6,
        "fig:uncertaintyAwareControl",
        "4.1",
        "gt_pt_uapt",
        "Comparison of the evolution of the incubator temperature and the heater control between the measurand "
        "system (Ground Truth), the classical control system (Physical Twin) and the uncertainty-aware control "
        "(Uncertainty-Aware Physical Twin). Confidence = 95%.",
    ),
    PaperFigure(
        7,
        "fig:uncertaintyAwareModels",
        "4.1",
        "gt_dt_uadt",
        "Comparison of the evolution of the incubator temperature and the heater control between the measurand "
        "system (Ground Truth), the model-based control system (Digital Twin) and the uncertainty-aware "
        "model-based control (Uncertainty-Aware Digital Twin). Confidence = 95%.",
    ),
    PaperFigure(
        9,
        "fig:mitigatedComparison",
        "4.2",
        "gt_pt_mdts",
        "Comparison of the evolution of the incubator temperature and the heater control between the measurand "
        "system (ground truth), the classical control system (Physical twin) and the mitigated control system "
        "(mitigated digital twin system). Confidence = 95%.",
    ),
    PaperFigure(
        11,
        "fig:box-plot_error_to_measurand",
        "5.1",
        "switch_error_violins",
        "Error with respect to measurand at the heater switch time for different configurations, along 100 runs "
        "of 2500 seconds each.",
    ),
    PaperFigure(
        12,
        "fig:box-plot_uncertainties",
        "5.1",
        "uncertainty_violins",
        "Uncertainty along 100 runs of 2500 seconds each.",
    ),
    PaperFigure(
        13,
        "fig:failureDetection",
        "5.2",
        "failure_detection",
        "Consistency Based Detection of a Failure introduced at time 600 seconds.",
    ),
)
"""The paper's data figures, in its order."""

NOT_DATA: dict[int, str] = {
    1: "fig:incubatorPhoto",
    2: "fig:incubatorDtSetup",
    8: "fig:mitigated_uncertainty_by_dt",
    10: "fig:architectureForErrorMeasurement",
}
"""The paper's other figures: a photo and three diagrams, nothing to compute."""

SINGLE = ("GT", "PT", "DT")
"""Approaches run once (run 0) for the single-run figures."""
VIOLINS = ("UAPT", "UADT", "MDTS")
"""Approaches run ``--runs`` times: the violins' three (Sec. 5.1); their run 0 serves the single-run figures."""
FAILURE = (("PT", "none"), ("MDTS", "consistency"))
"""Approach and detector of the failure run (as ``reproduce failure``'s figure)."""
APPROACHES = (*SINGLE, *VIOLINS)
"""Every approach the figures draw (``--approaches`` selects among them); each is drawn in its colour
of :data:`twinbench.output.figures.APPROACH_COLORS` (the paper's: red the ground truth, green the
classical control, blue the proposal, Sec. 4.1)."""
ZOOM_HALF_S = 30.0
"""Half-width of Fig. 4's window around the first switch-off, s (twinbench's choice)."""


@dataclass(frozen=True)
class FiguresProtocol:
    """What ``reproduce figures`` runs (written to ``manifest.json``)."""

    scenario: Scenario
    runs: int
    seed: int
    run: int = 0
    single: tuple[str, ...] = SINGLE
    violins: tuple[str, ...] = VIOLINS
    failure: tuple[tuple[str, str], ...] = FAILURE
    failure_fault: str = "reference_fault: G_box 0.74 -> 6, C_heater 243.46 -> 153.46 at 600 s"


@dataclass(frozen=True)
class Runs:
    """The traces the figures draw: run 0 of every approach, the violins' runs, the failure run."""

    one: dict[str, Trace]
    many: dict[str, Trace]
    failure: dict[str, Trace]
    shown: tuple[str, ...] = APPROACHES
    """The approaches drawn and written to the figures' CSVs (``--approaches``); a figure with none
    of its approaches is left out."""


@dataclass(frozen=True)
class Made:
    """One figure, ready to write: its data (CSV text), how to draw it, and its caption's lists."""

    figure: PaperFigure
    csv: str
    draw: Callable[[Path, str], Path]
    """``draw(folder, style)``: writes the figure's files, returns the PNG."""
    matches: tuple[str, ...]
    differs: tuple[str, ...]


def run_all(protocol: FiguresProtocol, progress: ProgressFn | None = None) -> Runs:
    """Every trace of the figures, on the protocol's seed (common random numbers across approaches)."""
    sc, seed = protocol.scenario, protocol.seed
    idx = np.array([protocol.run])
    many: dict[str, Trace] = {}
    for name in protocol.violins:
        if progress is not None:
            progress(f"{name}: {protocol.runs} runs x {sc.duration_s:g} s")
        many[name] = harness.run(sc, approach(name), protocol.runs, seed)
    one: dict[str, Trace] = {}
    for name in protocol.single:
        if progress is not None:
            progress(f"{name}: run {protocol.run}")
        one[name] = harness.run_indices(sc, approach(name), idx, seed)
    for name, tr in many.items():
        one[name] = harness.split(tr, [name] * tr.n_runs)[protocol.run]
    faulty = dataclasses.replace(sc, faults=(reference_fault(),))
    failure: dict[str, Trace] = {}
    for name, det in protocol.failure:
        if progress is not None:
            progress(f"failure run: {name} with {det}")
        d = None if det == "none" else detectors.detector(det)
        failure[f"{name}/{det}"] = harness.run_indices(faulty, approach(name), idx, seed, d)
    return Runs(one, many, failure)


# --- the data of each figure -----------------------------------------------------------------------


def wide_csv(columns: dict[str, np.ndarray]) -> str:
    """A CSV of equal-length columns: floats in their shortest exact form (NaN empty), integers as such."""
    names = list(columns)
    cells = [
        np.asarray(v).astype(np.int64).astype(str) if np.asarray(v).dtype.kind in "iub" else results.format_numbers(v)
        for v in columns.values()
    ]
    n = len(cells[0]) if cells else 0
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    for i in range(n):
        buf.write(",".join(str(c[i]) for c in cells) + "\n")
    return buf.getvalue()


def _cols(name: str, tr: Trace, sigma: bool = False, true: bool = True) -> dict[str, np.ndarray]:
    """The columns of one approach's run 0: perceived T (and σ), the true T of its plant, its command."""
    p = name.lower()
    if name == "GT":  # the ground truth perceives the true T
        return {"gt_true_t": tr.true_t[0], "gt_command": tr.command[0]}
    out = {f"{p}_perceived_t": tr.perceived_t[0]}
    if sigma:
        out[f"{p}_perceived_sigma"] = tr.perceived_sigma[0]
    if true:
        out[f"{p}_true_t"] = tr.true_t[0]
    out[f"{p}_command"] = tr.command[0]
    return out


def _line(name: str, tr: Trace, sigma: bool = False, true: bool = True) -> PaperLine:
    from twinbench.output.figures import PaperLine, approach_color

    return PaperLine(
        name,
        approach_color(name),
        tr.perceived_t[0],
        tr.true_t[0] if true else None,
        tr.perceived_sigma[0] if sigma else None,
        tr.command[0],
        "true T, used by its controller" if name == "GT" else "T used by its controller",
    )


def _and(names: list[str] | tuple[str, ...]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _comparison(
    spec: PaperFigure, runs: Runs, lines: tuple[tuple[str, bool, bool], ...], title: str
) -> tuple[str, Callable[[Path, str], Path]]:
    """CSV text and drawing of a single-run comparison; ``lines``: (approach, with σ, with true T),
    only those of ``runs.shown`` (``title``: ``{names}`` is replaced by theirs)."""
    lines = tuple(ln for ln in lines if ln[0] in runs.shown)
    title = title.replace("{names}", _and([n for n, _, _ in lines]))
    first = runs.one[lines[0][0]]
    cols: dict[str, np.ndarray] = {"time_s": first.time_s}
    for name, sig, true in lines:
        cols.update(_cols(name, runs.one[name], sig, true))

    def draw(out: Path, style: str) -> Path:
        from twinbench.output import figures

        shown = tuple(_line(n, runs.one[n], s, t) for n, s, t in lines)
        return figures.paper_comparison(first.time_s, shown, title, out, spec.stem, figures.STYLES[style])

    return wide_csv(cols), draw


def _switch_stats(tr: Trace) -> str:
    se = metrics.switch_errors(tr)
    if len(se.error) == 0:
        return f"{tr.approach}: no switch"
    return (
        f"{tr.approach}: {len(se.error)} switches, mean |perceived − true| at them {np.mean(np.abs(se.error)):.3f} °C"
    )


def _common(sc: Scenario) -> str:
    return (
        f"Both the paper's and these runs: the controller's band {sc.controller.lower_c:g}–{sc.controller.upper_c:g} °C "
        "(authors' code, `ControllerModel*.java`), a control tick every 3 s, 1 ms Euler steps (Sec. 3.1, 4.1)"
    )


SET_UP_DIFFERS = (
    "the sensors are read at every 3 s tick, not at a 2 s sensor period, and the room is a crisp 21 °C, not a "
    "random variable (docs/deviations.md rows 1 and 2; source: authors' code)"
)


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def _one_run_note(protocol: FiguresProtocol) -> str:
    return (
        f"One run (run {protocol.run} of seed {protocol.seed}, {protocol.scenario.duration_s:g} s), not the paper's "
        "run: its noise draw, hence its switch times, differ, as Sec. 5.1 says of such single runs (source: "
        "twinbench's choice of run)"
    )


def fig03(spec: PaperFigure, runs: Runs, protocol: FiguresProtocol) -> Made:
    """PT's one run: the noisy averaged reading its controller uses and its heater."""
    pt = runs.one["PT"]
    csv, draw = _comparison(spec, runs, (("PT", False, True),), "PT (classical control), one run")
    sd = float(np.std(pt.perceived_t[0] - pt.true_t[0]))
    matches = (
        _common(protocol.scenario) + "; the classical controller on the average of two sensors, each uniform ± 0.5 °C "
        "(source: paper Sec. 3.1).",
        f"The non-smooth curve is the sensor noise: the reading minus the true T has a standard deviation of {sd:.3f} °C "
        "in this run; the averaged pair's σ is 0.204 °C by Sec. 4.1.",
    )
    differs = (
        _one_run_note(protocol) + ".",
        "The true box temperature of the plant is drawn too (dashed), so the noise shows against it (source: "
        "twinbench's choice).",
        _cap(SET_UP_DIFFERS) + ".",
    )
    return Made(spec, csv, draw, matches, differs)


def classical_on_truth(tr: Trace, controller: BangBang) -> np.ndarray:
    """(n_ticks,) the command of the classical bang-bang on run 0's true T (the ground truth's rule),
    tick by tick over the whole run (its hysteresis state carried), as if it controlled that plant."""
    heating = np.zeros(1, dtype=bool)
    out = np.zeros(tr.time_s.size, dtype=np.int8)
    for k in range(tr.time_s.size):
        heating = controllers.step(heating, tr.true_t[0, k : k + 1], np.zeros(1), controller, False)
        out[k] = int(heating[0])
    return out


def early_switch(tr: Trace, controller: BangBang) -> int | None:
    """The first tick at which run 0 switches although its true T has not crossed the threshold
    (off with the reading ≥ upper and the true T below it; on with the reading ≤ lower and the true T
    above it), None if there is none."""
    cmd, x, t = tr.command[0], tr.perceived_t[0], tr.true_t[0]
    for k in np.flatnonzero(metrics.switch_mask(tr.command)[0]):
        off = cmd[k] == 0
        if (off and x[k] >= controller.upper_c > t[k]) or (not off and x[k] <= controller.lower_c < t[k]):
            return int(k)
    return None


def fig04(spec: PaperFigure, runs: Runs, protocol: FiguresProtocol) -> Made:
    """PT's reading and the true T of its plant (the measurand) around PT's first early switch."""
    pt, ctl = runs.one["PT"], protocol.scenario.controller
    t = pt.time_s
    rule = classical_on_truth(pt, ctl)
    k = early_switch(pt, ctl)
    centre = float(t[k]) if k is not None else float(t[len(t) // 2])
    lo = max(float(t[0]), centre - ZOOM_HALF_S)
    hi = min(float(t[-1]), lo + 2 * ZOOM_HALF_S)
    sel = (t >= lo) & (t <= hi)
    cols = {
        "time_s": t[sel],
        "pt_perceived_t": pt.perceived_t[0, sel],
        "pt_true_t": pt.true_t[0, sel],
        "pt_command": pt.command[0, sel],
        "truth_rule_command": rule[sel],
    }

    def draw(out: Path, style: str) -> Path:
        from twinbench.output import figures

        shown = (
            figures.PaperLine("PT", figures.approach_color("PT"), pt.perceived_t[0], None, None, pt.command[0]),
            figures.PaperLine("measurand", figures.TRUTH_COLOR, pt.true_t[0], None, None, rule, "true T of PT's plant"),
        )
        title = f"PT against the true T of its plant ({lo:g}–{hi:g} s)"
        levels = (ctl.upper_c if k is None or pt.command[0, k] == 0 else ctl.lower_c,)
        return figures.paper_comparison(t, shown, title, out, spec.stem, figures.STYLES[style], (lo, hi), levels)

    if k is not None:
        off = pt.command[0, k] == 0
        level = ctl.upper_c if off else ctl.lower_c
        fact = (
            f"In this run PT's first early switch is at {t[k]:g} s (heater {'off' if off else 'on'}): its reading is "
            f"{pt.perceived_t[0, k]:.3f} °C while the true T is {pt.true_t[0, k]:.3f} °C, on the other side of the "
            f"{level:g} °C threshold; the ground truth's rule would not switch at this tick."
        )
    else:
        fact = "In this run PT never switches early (the run is too short or the noise never fools it): the window is the run's middle."
    matches = (
        "The physical twin's noisy reading against the measurand (the true T of the plant it drives, the ground truth): "
        "the reading crosses a threshold before the true T, the heater switches early (source: paper Sec. 3.1).",
        fact,
    )
    differs = (
        _one_run_note(protocol) + f"; the window is {2 * ZOOM_HALF_S:g} s around PT's first early switch (source: "
        "twinbench's choice, the paper does not give its window).",
        "Lanes: PT's heater, and the classical rule applied to the true T of PT's plant, i.e. what the ground truth's "
        "controller would decide there; dotted: the threshold; dots: the control ticks (source: twinbench's choice).",
    )
    return Made(spec, wide_csv(cols), draw, matches, differs)


def fig05(spec: PaperFigure, runs: Runs, protocol: FiguresProtocol) -> Made:
    """UADT's one run: the twin's mean ± 2σ, its heater, σ growing."""
    u = runs.one["UADT"]
    cols = {"time_s": u.time_s, **_cols("UADT", u, sigma=True)}

    def draw(out: Path, style: str) -> Path:
        from twinbench.output import figures

        return figures.flow_pipe(
            u.time_s,
            u.true_t[0],
            u.perceived_t[0],
            u.perceived_sigma[0],
            u.command[0],
            "UADT",
            out,
            spec.stem,
            figures.STYLES[style],
        )

    s = u.perceived_sigma[0]
    grows = bool(np.all(np.diff(s) >= 0))
    final = float(u.final_twin_sigma[0, 0])
    matches = (
        "The twin's T is a random variable propagated through the Euler solver in UReal arithmetic with the "
        "parameters' σ and the solver's h² term; its σ grows along the run (source: paper Sec. 3.2; authors' code for "
        "the h² term, docs/deviations.md row 8).",
        f"σ_T {'never decreases' if grows else 'is not monotone'} in this run: {s[0]:.4f} °C at the first tick, "
        f"{final:.3f} °C after the last step at {protocol.scenario.duration_s:g} s (paper: 2.52 °C at 2500 s, "
        "Sec. 4.1).",
    )
    differs = (
        _one_run_note(protocol) + ".",
        "The band is ± 2σ (K = 2 for c = 0.95, Sec. 4.3); a zoom panel of 60 s around the largest σ and the true T "
        "of the plant UADT drives are added (source: twinbench's choice).",
        "The results report (`twinbench report`) draws this band for MDTS; this figure draws UADT's, as the paper "
        "(docs/deviations.md row 18).",
    )
    return Made(spec, wide_csv(cols), draw, matches, differs)


def fig06(spec: PaperFigure, runs: Runs, protocol: FiguresProtocol) -> Made:
    """GT, PT and UAPT in one run each, same sensor errors."""
    title = "{names} (c = 0.95), one run"
    csv, draw = _comparison(spec, runs, (("GT", False, False), ("PT", False, True), ("UAPT", True, True)), title)
    matches = (
        _common(protocol.scenario) + "; GT red, PT green, UAPT blue; UAPT's controller switches when "
        "P(T ≤ lower) ≥ 0.95 or P(T ≥ upper) ≥ 0.95 (source: paper Sec. 4.1).",
        "In this run: " + "; ".join(_switch_stats(runs.one[n]) for n in ("PT", "UAPT")) + ".",
    )
    differs = (
        _one_run_note(protocol) + "; every approach reads the same sensor errors at the same ticks (common random "
        "numbers).",
        "Solid: the T each controller uses (GT's is the true T), ± 2σ shaded for UAPT; dashed: the true T of the "
        "plant each one drives; the paper does not say which of the two its curves are (source: twinbench's choice).",
        _cap(SET_UP_DIFFERS) + ".",
    )
    return Made(spec, csv, draw, matches, differs)


def fig07(spec: PaperFigure, runs: Runs, protocol: FiguresProtocol) -> Made:
    """GT, DT (the crisp twin, classical controller) and UADT (its mean ± 2σ, aware controller)."""
    title = "{names} (c = 0.95), one run"
    csv, draw = _comparison(spec, runs, (("GT", False, False), ("DT", False, True), ("UADT", True, True)), title)
    dt, u = runs.one["DT"], runs.one["UADT"]
    differ = np.flatnonzero(dt.command[0] != u.command[0])
    upto = int(differ[0]) + 1 if differ.size else dt.time_s.size
    gap = float(np.max(np.abs(dt.perceived_t[0, :upto] - u.perceived_t[0, :upto])))
    until = f"until the first tick at which the controllers decide differently ({dt.time_s[upto - 1]:g} s)"
    matches = (
        "DT is the model-based classical control: the twin stepped with its parameter means, no σ; UADT the same "
        "twin in UReal arithmetic with the uncertainty-aware controller (source: paper Sec. 4.1).",
        f"DT's T equals UADT's mean {until if differ.size else 'over the whole run (same commands)'}: largest "
        f"difference {gap:.2e} °C; from there each drives its plant with its own commands.",
        f"UADT's σ_T after the last step: {float(u.final_twin_sigma[0, 0]):.3f} °C, ± "
        f"{2 * float(u.final_twin_sigma[0, 0]):.2f} °C at 95 % (paper: 2.52 °C, ± 5.04 °C at 2500 s, Sec. 4.1).",
    )
    differs = (
        _one_run_note(protocol) + ".",
        "Solid: the twin's T each controller uses (GT's is the true T), ± 2σ shaded for UADT; dashed: the true T of "
        "the plant each one drives (source: twinbench's choice).",
        "The DT approach is named here (`DT`, estimators/crisp_twin.py); the paper only draws it (docs/deviations.md "
        "row 19).",
    )
    return Made(spec, csv, draw, matches, differs)


def fig09(spec: PaperFigure, runs: Runs, protocol: FiguresProtocol) -> Made:
    """GT, PT and MDTS in one run each."""
    title = "{names} (c = 0.95), one run"
    csv, draw = _comparison(spec, runs, (("GT", False, False), ("PT", False, True), ("MDTS", True, True)), title)
    m = runs.one["MDTS"]
    mu = m.perceived_sigma[0]
    matches = (
        "MDTS: reading and twin fused by inverse variance, the twin reset with the fused value when its σ_T passes "
        f"{protocol.scenario.reliability_limit_c:g} °C, the uncertainty-aware controller on the fused value "
        "(source: paper Sec. 4.2; the limit: Sec. 5.1).",
        f"In this run: {_switch_stats(runs.one['PT'])}; {_switch_stats(m)}; MDTS's μ "
        f"{np.nanmin(mu):.3f}–{np.nanmax(mu):.3f} °C, {int(np.sum(m.syncs[0]))} resets.",
    )
    differs = (
        _one_run_note(protocol) + ".",
        "Solid: the T each controller uses (± 2μ shaded for MDTS); dashed: the true T of the plant each drives "
        "(source: twinbench's choice).",
        "MDTS fuses at every tick before any consistency check (docs/deviations.md row 6; source: authors' code); "
        + SET_UP_DIFFERS
        + ".",
    )
    return Made(spec, csv, draw, matches, differs)


def _runs_note(protocol: FiguresProtocol) -> str:
    sc = protocol.scenario
    return (
        f"{protocol.runs} runs of {sc.duration_s:g} s (seed {protocol.seed}) where the paper has 100 of 2500 s "
        "(`--runs`; source: twinbench's choice of a small default)"
    )


def fig11(spec: PaperFigure, runs: Runs, protocol: FiguresProtocol) -> Made:
    """Violins of the signed error perceived − true at every switch, per approach."""
    errs = {n: metrics.switch_errors(runs.many[n]).error for n in protocol.violins}
    drawn = [n for n in protocol.violins if n in runs.shown]
    csv = results.switch_errors_csv([runs.many[n] for n in drawn])

    def draw(out: Path, style: str) -> Path:
        from twinbench.output import figures

        return figures.paper_violins(
            {n: errs[n] for n in drawn},
            "perceived − true box T at the switch (°C)",
            f"Error with respect to the true T at the heater switches, {protocol.runs} runs",
            out,
            spec.stem,
            figures.STYLES[style],
        )

    stats = "; ".join(
        f"{n}: {len(e)} switches, mean |error| {np.mean(np.abs(e)):.3f} °C, median error {np.median(e):+.3f} °C"
        if len(e)
        else f"{n}: no switch"
        for n, e in errs.items()
    )
    matches = (
        "UAPT, UADT and MDTS; the true plant driven by each approach's own commands; the error perceived − true T "
        "at every tick the heater switches (source: paper Sec. 5.1 and the architecture of Fig. 10).",
        f"Measured: {stats}.",
    )
    differs = (
        _runs_note(protocol) + ".",
        "One panel of violins with medians and extremes; the paper's figure has two images whose content its text "
        "does not state (source: twinbench's choice).",
        "The results report draws |error| (the tables' quantity); this figure draws the signed error, like the "
        "paper's caption (source: paper Sec. 5.1).",
    )
    return Made(spec, csv, draw, matches, differs)


def fig12(spec: PaperFigure, runs: Runs, protocol: FiguresProtocol) -> Made:
    """Violins of U′ (UAPT's reading σ), U (MDTS's twin σ) and μ (MDTS's fused σ) over every tick."""
    ua, m, u = runs.many["UAPT"], runs.many["MDTS"], runs.many["UADT"]
    vals = {
        "U′ (UAPT's reading)": ua.sigma_reading[np.isfinite(ua.sigma_reading)],
        "U (MDTS's twin)": m.sigma_model[np.isfinite(m.sigma_model)],
        "μ (MDTS, fused)": m.sigma_fused[np.isfinite(m.sigma_fused)],
    }
    whose = {"U′ (UAPT's reading)": "UAPT", "U (MDTS's twin)": "MDTS", "μ (MDTS, fused)": "MDTS"}
    drawn = {k: v for k, v in vals.items() if whose[k] in runs.shown}
    csv = results.uncertainty_csv([tr for tr in (ua, m) if tr.approach in runs.shown])

    def draw(out: Path, style: str) -> Path:
        from twinbench.output import figures

        return figures.paper_violins(
            drawn,
            "standard uncertainty of the box T (°C)",
            f"U′, U and μ at every control tick, {protocol.runs} runs",
            out,
            spec.stem,
            figures.STYLES[style],
        )

    rng = "; ".join(f"{k} {np.min(v):.4f}–{np.max(v):.4f} °C" for k, v in vals.items() if len(v))
    matches = (
        "U′ constant, U between its first-step value and the reliability limit 0.3 °C, μ below both (source: paper "
        "Sec. 5.1).",
        f"Measured: {rng}.",
    )
    differs = (
        _runs_note(protocol) + ".",
        "U is the twin of MDTS: the paper's text says U is UADT's, but the range it gives (up to the reliability "
        "limit 0.3) is that of a twin that is reset; UADT's own σ_T reaches "
        f"{float(np.nanmax(u.sigma_model)):.3f} °C at the ticks of these runs (docs/deviations.md row 20; source: twinbench's reading of Sec. 5.1).",
        "The lowest U is 0.006, not the paper's 0.005 (docs/deviations.md row 3; source: authors' code).",
    )
    return Made(spec, csv, draw, matches, differs)


def fig13(spec: PaperFigure, runs: Runs, protocol: FiguresProtocol) -> Made:
    """The failure run: PT without detector and MDTS with the consistency detector, the box broken at 600 s."""
    fault_s = reference_fault().start_s
    pt, m = runs.failure["PT/none"], runs.failure["MDTS/consistency"]
    t = pt.time_s
    a = int(m.alarm_tick[0])
    alarm = (np.arange(t.size) >= a).astype(np.int64) if a >= 0 else np.zeros(t.size, dtype=np.int64)
    cols: dict[str, np.ndarray] = {"time_s": t}
    if "PT" in runs.shown:
        cols.update({"pt_true_t": pt.true_t[0], "pt_command": pt.command[0]})
    if "MDTS" in runs.shown:
        cols.update({"mdts_true_t": m.true_t[0], "mdts_command": m.command[0], "mdts_alarm": alarm})

    def draw(out: Path, style: str) -> Path:
        from twinbench.output import figures

        both = {"PT": pt, "MDTS (consistency)": m}
        shown = {k: v for k, v in both.items() if k.split(" ", 1)[0] in runs.shown}
        return figures.failure_figure(shown, 0, fault_s, out, spec.stem, figures.STYLES[style])

    after = t >= fault_s
    pt_on = float(np.mean(pt.command[0, after])) if after.any() else float("nan")
    if a >= 0:
        fact = (
            f"MDTS's alarm at {t[a]:g} s, {t[a] - fault_s:g} s after the fault; heater on at "
            f"{int(np.sum(m.command[0, a:]))} ticks after it; PT's heater on at {100 * pt_on:.0f} % of the ticks after the fault."
        )
    else:
        fact = f"MDTS raises no alarm in this run; PT's heater on at {100 * pt_on:.0f} % of the ticks after the fault."
    matches = (
        f"The insulation drops at {fault_s:g} s; MDTS checks the consistency of twin and reading, alarms and turns the "
        "heater off, PT keeps heating (source: paper Sec. 5.2).",
        fact,
    )
    differs = (
        _one_run_note(protocol) + "; the same run as `reproduce failure`'s failure.png on that seed.",
        "The fault is G_box 0.74 → 6 and C_heater 243.46 → 153.46 (docs/deviations.md row 14; source: authors' code); "
        "the detector alarms at degree ≤ 0.05 (K = 2) for 5 ticks in a row (row 4; K and R: the paper, the 5 ticks: "
        "authors' code).",
        "Drawn: the true box T of each run and each heater in a lane (source: twinbench's choice).",
    )
    return Made(spec, wide_csv(cols), draw, matches, differs)


BUILDERS: dict[int, Callable[[PaperFigure, Runs, FiguresProtocol], Made]] = {
    3: fig03,
    4: fig04,
    5: fig05,
    6: fig06,
    7: fig07,
    9: fig09,
    11: fig11,
    12: fig12,
    13: fig13,
}
"""How each figure of :data:`FIGURES` is made, by number."""


NEEDS: dict[int, tuple[str, ...]] = {
    3: ("PT",),
    4: ("PT",),
    5: ("UADT",),
    6: ("GT", "PT", "UAPT"),
    7: ("GT", "DT", "UADT"),
    9: ("GT", "PT", "MDTS"),
    11: VIOLINS,
    12: ("UAPT", "MDTS"),
    13: ("PT", "MDTS"),
}
"""The approaches each figure draws: a figure is made if ``--approaches`` selects one of them."""


def build(runs: Runs, protocol: FiguresProtocol) -> list[Made]:
    """Every figure's data, drawing and caption lists (the figures of ``runs.shown``'s approaches)."""
    return [BUILDERS[f.number](f, runs, protocol) for f in FIGURES if set(NEEDS[f.number]) & set(runs.shown)]


def captions_md(made: list[Made], protocol: FiguresProtocol, formats: tuple[str, ...]) -> str:
    """``captions.md``: for each figure the paper's caption, the files, what matches and what differs."""
    sc = protocol.scenario
    lines = [
        "# The paper's data figures, regenerated",
        "",
        f"`twinbench reproduce figures --seed {protocol.seed} --runs {protocol.runs} --duration {sc.duration_s:g}`. "
        "Figure and section numbers are those of the paper's LaTeX source. Figures "
        + ", ".join(str(k) for k in NOT_DATA)
        + " are a photo and diagrams (no data). Single-run figures show run "
        f"{protocol.run}; every approach reads the same sensor errors.",
        "",
    ]
    for m in made:
        f = m.figure
        files = ", ".join(f"`{f.stem}.{x}`" for x in formats)
        lines += [
            f"## Fig. {f.number}: {f.slug.replace('_', ' ')}",
            "",
            f"Paper (Sec. {f.section}, `{f.label}`): \u201c{f.caption}\u201d",
            "",
            f"Files: {files}; data: `{f.stem}.csv`.",
            "",
            "Matches the paper:",
            "",
            *[f"- {s}" for s in m.matches],
            "",
            "Differs:",
            "",
            *[f"- {s}" for s in m.differs],
            "",
        ]
    return "\n".join(lines)


INDEX_COLUMNS = ("figure", "label", "section", "png", "csv", "caption")


def index_csv(made: list[Made]) -> str:
    """``index.csv``: one row per figure (number, LaTeX label, section, files, the paper's caption)."""
    buf = io.StringIO()
    buf.write(",".join(INDEX_COLUMNS) + "\n")
    for m in made:
        f = m.figure
        caption = '"' + f.caption.replace('"', '""') + '"'
        buf.write(f"{f.number},{f.label},{f.section},{f.stem}.png,{f.stem}.csv,{caption}\n")
    return buf.getvalue()


def write_folder(out: Path, made: list[Made], protocol: FiguresProtocol, style: str, command: list[str]) -> None:
    """Every figure, its CSV, captions.md, index.csv and manifest.json, atomically."""
    from twinbench.output import figures

    formats = figures.STYLES[style].formats
    with results.atomic_dir(out) as tmp:
        for m in made:
            results.write_text(tmp, f"{m.figure.stem}.csv", m.csv)
            m.draw(tmp, style)
        results.write_text(tmp, "captions.md", captions_md(made, protocol, formats))
        results.write_text(tmp, "index.csv", index_csv(made))
        results.write_manifest(tmp, protocol, protocol.seed, command)


# --- the `twinbench reproduce figures` subcommand --------------------------------------------------

DESCRIPTION = (
    "Regenerate every data figure of the paper (Figs. 3, 4, 5, 6, 7, 9, 11, 12, 13) from one seeded run "
    "each: figNN_<slug>.png (and .svg) with the data drawn in figNN_<slug>.csv, captions.md (per figure: "
    "what matches the paper, what differs, and the source of each difference), index.csv and manifest.json "
    "in --out."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``reproduce figures``."""
    base.add_run_options(
        p,
        10,
        "runs of the violins, Figs. 11 and 12 (default 10)",
        base.SEED_ENTROPY_HELP,
    )
    base.add_duration(p, "seconds per run (default 2500, the paper's; over 603: Fig. 13's fault is at 600 s)")
    base.add_style(p)
    base.add_approaches(p, APPROACHES, "drawn (a figure with none of them is left out; every run is still made)")
    base.add_quiet(p)


def protocol_of(args: argparse.Namespace) -> FiguresProtocol:
    """The protocol of the options; a one-line error if the run cannot hold Fig. 13's fault."""
    scenario = paper_scenario(plants.paper(), args.duration)
    fault_s = reference_fault().start_s
    if scenario.duration_s <= fault_s + scenario.plant.control_period_s:
        raise TwinbenchError(
            f"--duration {scenario.duration_s:g}: Fig. 13 breaks the box at {fault_s:g} s, so the runs must be "
            f"longer than {fault_s + scenario.plant.control_period_s:g} s"
        )
    return FiguresProtocol(scenario, args.runs, args.seed)


def run_command(args: argparse.Namespace, argv: list[str]) -> int:
    """``reproduce figures``: the runs, every figure with its CSV and caption, the list printed."""
    from twinbench.core import limits

    protocol = protocol_of(args)
    out = results.output_dir(args.out, "figures")
    limits.check(base.closed_loop_work("reproduce figures", protocol.scenario, args.runs, len(VIOLINS)))  # type: ignore[arg-type]
    display = console.progress(args.quiet)
    t0 = time.perf_counter()
    runs = run_all(protocol, display)
    if args.approaches is not None:
        runs = dataclasses.replace(runs, shown=args.approaches)
    made = build(runs, protocol)
    console.done(display)
    write_folder(out, made, protocol, args.style, ["twinbench", *argv])
    for m in made:
        print(f"Fig. {m.figure.number:>2}  {m.figure.stem}.png  ({m.figure.label}, Sec. {m.figure.section})")
    ran = f"{len(made)} figures; violins on {args.runs} runs x {protocol.scenario.duration_s:g} s, seed {args.seed}"
    print(base.closing_line(ran, t0, out / "captions.md", where="captions"))
    return 0


def study() -> base.Study:
    """Every data figure of the paper, regenerated."""
    return base.builtin("figures", DESCRIPTION, add_arguments, run_command)
