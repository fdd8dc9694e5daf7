"""``twinbench reproduce plants``: does the paper's result generalise? The study on every plant.

For each plant — the incubator (the paper's preset, through its own engines), the INTO-CPS water
tank and the three-tank (:mod:`twinbench.system.tanks`, through :mod:`twinbench.engines.model_loop`)
— on the same seeds (common random numbers within a plant):

1. nominal runs of PT, UAPT, UADT, MDTS (paper semantics), UADT-L, MDTS-L, EKF (on the incubator:
   the KF, BKF) and UKF (on the incubator: BUKF, filterpy's UKF within 1e-9): mean |error at
   switches| with a run-bootstrap 95 % CI, switches and syncs per hour, coverage of ±2σ, NEES/NIS;
2. paired differences MDTS − UAPT and MDTS − EKF (per-run mean |switch error|, bootstrap CI);
3. every fault of the plant from its fault time, watched by the consistency, NIS and CUSUM
   detectors on MDTS and on the EKF: detection rate and latency; false alarms per hour on the
   nominal runs;
4. the communication–accuracy front: MDTS at reliability limits × (0.5, 1, 2, 4), beside MDTS-L,
   UADT (no syncs), the EKF (a sync every tick) and the event-triggered EKFs VKF, IKF, PKF
   (:class:`twinbench.baselines.model_filters.TriggeredEKF`): syncs per hour against mean |switch error|;
5. the twin's σ against Monte Carlo (:func:`coverage_check`): open loop under a recorded command
   sequence, the parameters and initial state drawn from the twin's belief; coverage of the linear
   twin's and the paper twin's ±2σ of the measured state.

Writes ``plants.csv`` (the cross-plant table), ``paired.csv``, ``faults.csv``, ``front.csv``,
``coverage.csv``, ``summary.json``, ``manifest.json``, one figure per plant
(``plant_<name>.png``) and one folder per plant (``<name>/``: the fault-free runs' ``runs.csv``,
read by ``compare``; :func:`write_runs_folder`).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinbench.analysis import metrics
from twinbench.core.errors import TwinbenchError
from twinbench.detectors import base as detectors
from twinbench.engines import harness, model_loop
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import approach
from twinbench.output import progress as console
from twinbench.output import results
from twinbench.studies import base
from twinbench.studies.paper import bootstrap_rng
from twinbench.system import faults, model_kernels, plants
from twinbench.system.model import PlantModel
from twinbench.system.scenario import paper_scenario

APPROACHES = ("PT", "UAPT", "UADT", "MDTS", "UADT-L", "MDTS-L", "EKF", "UKF")
"""The approaches run on every plant (row labels of ``plants.csv``)."""
INCUBATOR_ENGINE = {"EKF": "BKF", "UKF": "BUKF"}
"""On the incubator the EKF is the KF (a linear model): BKF; the UKF runs as BUKF (equal to filterpy's)."""
DETECTORS = ("consistency", "nis", "cusum")
DETECTOR_APPROACHES = ("MDTS", "EKF")
LIMIT_FACTORS = (0.5, 1.0, 2.0, 4.0)
PLANTS = ("incubator", "water-tank", "three-tank")
ProgressFn = Callable[[str], None]


@dataclass(frozen=True)
class PlantsProtocol:
    """What ``reproduce plants`` runs (resolved and written to ``manifest.json``)."""

    plants: tuple[str, ...]
    approaches: tuple[str, ...]
    runs: int
    fault_runs: int
    front_runs: int
    mc_samples: int
    seed: int
    duration_s: float | None = None
    """Seconds per run (None: each plant's own; the faults then start at half of it)."""


class _Plant:
    """One plant behind one interface: the incubator's engines or the model loop."""

    def __init__(self, name: str, duration_s: float | None = None) -> None:
        self.name = name
        if name == "incubator":
            self.scenario = paper_scenario(plants.preset("paper"), duration_s)
            self.model: PlantModel | None = None
            self.period_s = self.scenario.plant.control_period_s
            self.duration_s = self.scenario.duration_s
            self.fault_time_s = 1000.0 if duration_s is None else duration_s / 2
            self.fault_names: tuple[str, ...] = ("insulation-loss",)
        else:
            self.model = plants.plant_model(name)
            self.sc = model_loop.default_scenario(self.model)
            if duration_s is not None:
                self.sc = _replace(self.sc, duration_s=duration_s)  # type: ignore[assignment]
            self.period_s = self.model.control_period_s
            self.duration_s = self.sc.duration_s
            self.fault_time_s = self.model.fault_time_s if duration_s is None else duration_s / 2
            self.fault_names = tuple(f.name for f in self.model.faults)

    def run(
        self,
        name: str,
        runs: int,
        seed: int,
        detector: str | None = None,
        fault: str | None = None,
        limit_factor: float = 1.0,
    ) -> Trace:
        det = None if detector is None else detectors.detector(detector)
        if self.model is None:
            a = approach(INCUBATOR_ENGINE.get(name, name))
            sc = self.scenario
            if fault is not None:
                sc = _replace(sc, faults=(faults.InsulationLoss(start_s=self.fault_time_s, g_box_factor=2.0),))
            if limit_factor != 1.0:
                sc = _replace(sc, reliability_limit_c=sc.reliability_limit_c * limit_factor)
            tr = harness.run(sc, a, runs, seed, det)
            return tr if tr.approach == name else _relabel(tr, name)
        sc = self.sc
        if fault is not None:
            sc = _replace(sc, fault=fault, fault_start_s=self.fault_time_s)
        if limit_factor != 1.0:
            sc = _replace(sc, reliability_limit=sc.reliability_limit * limit_factor)
        return model_loop.run(sc, approach(name), runs, seed, det)


def _replace(obj: object, **changes: object) -> object:
    import dataclasses

    return dataclasses.replace(obj, **changes)  # type: ignore[type-var]


def _relabel(tr: Trace, name: str) -> Trace:
    import dataclasses

    return dataclasses.replace(tr, approach=name)


def _summary(tr: Trace, seed: int) -> tuple[dict[str, object], dict[str, float]]:
    """The approach summary of ``tr`` and its mean |switch error| with the 95 % CI, as row cells."""
    s = metrics.approach_summary(tr, bootstrap_rng(seed))
    m = s["mean_abs_switch_error_c"]
    return s, {
        "mean_abs_switch_error": float(m["value"]),  # type: ignore[index]
        "ci95_lo": float(m["ci95"][0]),  # type: ignore[index]
        "ci95_hi": float(m["ci95"][1]),  # type: ignore[index]
    }


def _hours(p: _Plant) -> float:
    return p.duration_s / 3600.0


def _nonfinite_note(tr: Trace) -> str | None:
    """A loud line when an approach's σ became non-finite (never a silent NaN in a table)."""
    bad = ~np.isfinite(tr.perceived_sigma) & np.isfinite(tr.perceived_t)
    if tr.approach in ("PT",) or not bad.any():
        return None
    runs = int(bad.any(axis=1).sum())
    first = int(np.argmax(bad.any(axis=0)))
    return f"{tr.approach}: sigma non-finite in {runs} runs from t = {tr.time_s[first]:g} s"


def nominal(
    p: _Plant, runs: int, seed: int, progress: ProgressFn | None, approaches: tuple[str, ...] = APPROACHES
) -> tuple[list[Trace], list[dict[str, object]], list[str], dict[str, dict[str, object]]]:
    """Every approach's fault-free runs on ``p``: the traces, the ``plants.csv`` rows, loud notes,
    and each approach's summary (:func:`twinbench.analysis.metrics.approach_summary`)."""
    traces, rows, notes = [], [], []
    summaries: dict[str, dict[str, object]] = {}
    for name in approaches:
        if progress is not None:
            progress(f"{p.name}: {name}, {runs} runs")
        t0 = time.perf_counter()
        tr = p.run(name, runs, seed)
        wall = time.perf_counter() - t0
        s, error = _summary(tr, seed)
        summaries[name] = s
        rows.append(
            {
                "plant": p.name,
                "approach": name,
                **error,
                "switches_per_h": s["switches_per_run"] / _hours(p),
                "syncs_per_h": s["syncs_per_run"] / _hours(p),  # type: ignore[operator]
                "coverage_2sigma": s["coverage_2sigma"],
                "nees_mean": s["nees_mean"],
                "nis_mean": s["nis_mean"],
                "wall_s": wall,
            }
        )
        note = _nonfinite_note(tr)
        if note:
            notes.append(f"{p.name}: {note}")
        traces.append(tr)
    return traces, rows, notes, summaries


def paired(p: _Plant, traces: list[Trace], seed: int) -> list[dict[str, object]]:
    by = {t.approach: t for t in traces}
    out = []
    for a, b in (("MDTS", "UAPT"), ("MDTS", "EKF"), ("MDTS-L", "EKF"), ("UKF", "EKF")):
        if a not in by or b not in by:  # --approaches left one out
            continue
        mean, lo, hi = metrics.paired_difference(by[a], by[b], bootstrap_rng(seed))
        out.append({"plant": p.name, "difference": f"{a} - {b}", "mean": mean, "ci95_lo": lo, "ci95_hi": hi})
    return out


def fault_rows(
    p: _Plant,
    nominal_traces: dict[str, Trace],
    fault_runs: int,
    seed: int,
    progress: ProgressFn | None,
    shown: dict[str, Trace] | None = None,
) -> list[dict[str, object]]:
    """One row per approach × detector × fault; ``shown`` collects the traces of the plant's first
    fault (``approach/detector``) for its fault figure."""
    rows = []
    period = p.period_s
    for a in (a for a in DETECTOR_APPROACHES if a in nominal_traces):
        for d in DETECTORS:
            clean = p.run(a, fault_runs, seed, detector=d)
            fa = int((clean.alarm_tick >= 0).sum())
            for fname in p.fault_names:
                if progress is not None:
                    progress(f"{p.name}: {a} + {d} on {fname}")
                tr = p.run(a, fault_runs, seed, detector=d, fault=fname)
                if shown is not None and fname == p.fault_names[0]:
                    shown[f"{a}/{d}"] = tr
                t_alarm = tr.alarm_tick * period
                detected = (tr.alarm_tick >= 0) & (t_alarm >= p.fault_time_s)
                early = (tr.alarm_tick >= 0) & (t_alarm < p.fault_time_s)
                lat = t_alarm[detected] - p.fault_time_s
                rows.append(
                    {
                        "plant": p.name,
                        "approach": a,
                        "detector": d,
                        "fault": fname,
                        "runs": fault_runs,
                        "detected": int(detected.sum()),
                        "early_alarms": int(early.sum()),
                        "latency_mean_s": float(lat.mean()) if lat.size else None,
                        "latency_max_s": float(lat.max()) if lat.size else None,
                        "false_alarms_per_h": fa / (fault_runs * _hours(p)),
                    }
                )
    return rows


def front(p: _Plant, runs: int, seed: int, progress: ProgressFn | None) -> list[dict[str, object]]:
    rows = []
    for label, name, factor in (
        *(("MDTS", "MDTS", f) for f in LIMIT_FACTORS),
        ("MDTS-L", "MDTS-L", 1.0),
        ("UADT", "UADT", 1.0),
        ("EKF", "EKF", 1.0),
        ("VKF", "VKF", 1.0),
        ("IKF", "IKF", 1.0),
        ("PKF", "PKF", 1.0),
    ):
        if progress is not None:
            progress(f"{p.name}: front {label} x{factor:g}")
        tr = p.run(name, runs, seed, limit_factor=factor)
        s, error = _summary(tr, seed)
        rows.append(
            {
                "plant": p.name,
                "approach": label,
                "limit_factor": factor,
                "syncs_per_h": s["syncs_per_run"] / _hours(p),  # type: ignore[operator]
                **error,
            }
        )
    return rows


def coverage_check(model: PlantModel, commands: np.ndarray, samples: int, seed: int) -> dict[str, object]:
    """Open-loop σ of the measured state: linear twin and paper twin against Monte Carlo.

    The command sequence (n_ticks,) is held per control period; Monte Carlo draws θ ~ N(θ̂, Σθ) and
    x0 ~ N(x̂0, diag σ0²) (``samples`` draws, this function's own stream) and integrates with the
    estimators' model (G1). Returns the coverage of ±2σ (fraction of (sample, tick) pairs inside)
    for the linear twin (G2) and for the paper twin (UReal, no dt² term, at the solver step), and
    the ratio σ_linear / σ_MC at the last tick.
    """
    from twinbench.estimators.base import PlantInputs
    from twinbench.estimators.model_linear import make_uadt_l, tick_map

    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), 0xC0FE])))
    theta = model.twin_params() + rng.standard_normal((samples, len(model.parameters))) * model.twin_sigmas()
    x = np.asarray(model.twin_x0) + rng.standard_normal((samples, model.n_x)) * np.asarray(model.twin_x0_sigma)
    lt = make_uadt_l(model)
    st = lt.init(1)
    um = np.tile(np.asarray(model.twin_x0, dtype=float), (1, 1))
    us = np.tile(np.asarray(model.twin_x0_sigma, dtype=float), (1, 1))
    i = model.measured
    inside_l = inside_p = total = 0
    ratio_last = float("nan")
    for k, c in enumerate(commands):
        x = tick_map(model, x, np.full(samples, float(c)), theta, model.control_period_s)
        st, est = lt.step(st, x[:1, i], PlantInputs(command=np.array([float(c)])), model.control_period_s)
        model_kernels.ureal_euler_rows(
            model.derivative_ureal,
            um,
            us,
            np.array([float(c)]),
            model.twin_params()[None, :],
            model.twin_sigmas()[None, :],
            model.steps_per_tick,
            model.solver_step_s,
            0.0,
        )
        xm = x[:, i]
        inside_l += int((np.abs(xm - est.prior_x[0]) <= 2 * est.prior_sigma[0]).sum())
        inside_p += int((np.abs(xm - um[0, i]) <= 2 * us[0, i]).sum())
        total += samples
        if k == len(commands) - 1:
            ratio_last = float(est.prior_sigma[0] / xm.std(ddof=1)) if xm.std() > 0 else float("nan")
    return {
        "plant": model.name,
        "samples": samples,
        "ticks": len(commands),
        "coverage_linear_2sigma": inside_l / total,
        "coverage_paper_2sigma": inside_p / total,
        "sigma_ratio_linear_to_mc_end": ratio_last,
    }


def _csv(rows: list[dict[str, object]]) -> str:
    if not rows:
        return ""
    cols = list(rows[0])
    lines = [",".join(cols)]
    for r in rows:
        lines.append(
            ",".join("" if r[c] is None else (f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c])) for c in cols)
        )
    return "\n".join(lines) + "\n"


def table(rows: list[dict[str, object]], pairs: list[dict[str, object]]) -> str:
    """The printed cross-plant table."""
    head = f"{'plant':<11} {'approach':<7} {'mean|err|':>10} {'95% CI':>22} {'sw/h':>7} {'syncs/h':>8} {'cov2s':>6} {'NIS':>6}"
    lines = [head, "-" * len(head)]
    for r in rows:
        cov = "-" if r["coverage_2sigma"] is None else f"{r['coverage_2sigma']:.3f}"
        nis = "-" if r["nis_mean"] is None else f"{r['nis_mean']:.2f}"
        lines.append(
            f"{r['plant']:<11} {r['approach']:<7} {r['mean_abs_switch_error']:10.5f} "
            f"[{r['ci95_lo']:.5f}, {r['ci95_hi']:.5f}] {r['switches_per_h']:7.1f} {r['syncs_per_h']:8.1f} {cov:>6} {nis:>6}"
        )
    lines.append("")
    lines.append("paired differences of per-run mean |switch error| (negative: the first is better)")
    for p in pairs:
        lines.append(
            f"  {p['plant']:<11} {p['difference']:<14} {p['mean']:+.5f} [{p['ci95_lo']:+.5f}, {p['ci95_hi']:+.5f}]"
        )
    return "\n".join(lines)


def run_study(protocol: PlantsProtocol, progress: ProgressFn | None) -> dict[str, object]:
    out: dict[str, object] = {
        "rows": [],
        "paired": [],
        "faults": [],
        "front": [],
        "coverage": [],
        "notes": [],
        "traces": {},
        "runs_folders": {},
    }
    for name in protocol.plants:
        p = _Plant(name, protocol.duration_s)
        traces, rows, notes, summaries = nominal(p, protocol.runs, protocol.seed, progress, protocol.approaches)
        out["runs_folders"][name] = (p, traces, summaries)  # type: ignore[index]
        out["rows"] += rows  # type: ignore[operator]
        out["notes"] += notes  # type: ignore[operator]
        out["paired"] += paired(p, traces, protocol.seed)  # type: ignore[operator]
        by = {t.approach: t for t in traces}
        out["traces"][name] = by  # type: ignore[index]
        if protocol.fault_runs > 0:
            shown: dict[str, Trace] = {}
            out["faults"] += fault_rows(p, by, protocol.fault_runs, protocol.seed, progress, shown)  # type: ignore[operator]
            if shown:
                out.setdefault("fault_traces", {})[name] = (p.fault_names[0], p.fault_time_s, shown)  # type: ignore[union-attr]
        if protocol.front_runs > 0:
            out["front"] += front(p, protocol.front_runs, protocol.seed, progress)  # type: ignore[operator]
        if p.model is not None and protocol.mc_samples > 0 and "PT" in by:  # under PT's heater commands
            cmds = p.model.command(by["PT"].command[0].astype(bool))
            out["coverage"].append(coverage_check(p.model, cmds, protocol.mc_samples, protocol.seed))  # type: ignore[union-attr]
    return out


DESCRIPTION = (
    "Run the study on every plant (incubator, water-tank, three-tank): the approaches' switch errors "
    "with CIs, syncs, coverage and NIS; paired MDTS - UAPT and MDTS - EKF; each plant's faults under "
    "three detectors; the communication-accuracy front; the twin's sigma against Monte Carlo. Writes "
    "plants.csv, paired.csv, faults.csv, front.csv, coverage.csv, summary.json, manifest.json, a "
    "figure per plant and a folder per plant with its runs.csv (for 'twinbench compare') to --out."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``reproduce plants``."""
    p.add_argument("--runs", type=base.runs, default=100, help="Monte Carlo runs per approach and plant (default 100)")
    p.add_argument(
        "--fault-runs",
        type=base.whole("--fault-runs", 0),
        default=20,
        help="runs per fault x detector x approach (default 20; 0: skip)",
    )
    p.add_argument(
        "--front-runs",
        type=base.whole("--front-runs", 0),
        default=20,
        help="runs per point of the communication-accuracy front (default 20; 0: skip)",
    )
    p.add_argument(
        "--mc-samples",
        type=base.whole("--mc-samples", 0),
        default=500,
        help="Monte Carlo samples of the sigma check (default 500; 0: skip)",
    )
    p.add_argument("--plants", default=",".join(PLANTS), help=f"comma-separated (default {','.join(PLANTS)})")
    base.add_seed(p)
    base.add_duration(p, "seconds per run for every plant (default: each plant's own; faults then start at half of it)")
    base.add_out(p)
    base.add_style(p)
    base.add_no_figures(p)
    base.add_approaches(
        p, APPROACHES, "run, tabled and drawn (the paired rows, faults and σ check need theirs: MDTS, UAPT, EKF, PT)"
    )
    base.add_quiet(p)


def _plants(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    if not names:
        raise TwinbenchError("--plants is empty")
    for i, n in enumerate(names):
        if n in names[:i]:
            raise TwinbenchError(f"--plants: {n} listed twice")
        if n != "incubator":
            plants.plant_model(n)
    return names


def check_work(protocol: PlantsProtocol) -> None:
    """The up-front work estimate of ``reproduce plants`` (:func:`twinbench.core.limits.check`), per
    plant: its fault-free, fault and front runs and Monte Carlo samples, of every approach, at the
    plant's ticks and solver steps; refused in one line before anything runs or is written."""
    from twinbench.core import limits

    for name in protocol.plants:
        p = _Plant(name, protocol.duration_s)
        sc = p.scenario if p.model is None else p.sc
        runs = protocol.runs + protocol.fault_runs * max(1, len(p.fault_names)) + protocol.front_runs
        limits.check(
            limits.Work(
                f"reproduce plants ({name})",
                runs + protocol.mc_samples,
                sc.n_ticks,
                len(protocol.approaches),
                sc.n_steps,
            )
        )


def write_runs_folder(
    folder: Path,
    p: _Plant,
    traces: list[Trace],
    summaries: dict[str, dict[str, object]],
    protocol: PlantsProtocol,
    argv: list[str],
) -> None:
    """One plant's fault-free runs as a ``twinbench run``-style folder, ``<out>/<plant>/``: its
    ``runs.csv`` (:data:`twinbench.output.results.RUNS_COLUMNS`, the per-run metrics
    ``compare`` pairs), ``summary.json`` (``report``'s table: ``summaries``, each approach's, from
    :func:`nominal`) and a ``manifest.json`` naming the plant and its unit (``compare``'s
    :func:`~twinbench.analysis.compare.quantity_of`)."""
    folder.mkdir()
    limit = p.scenario.reliability_limit_c if p.model is None else p.sc.reliability_limit
    lines = [",".join(results.RUNS_COLUMNS)]
    for tr in traces:
        lines += results.runs_lines(tr, protocol.seed, results.per_run(tr, limit))
    results.write_text(folder, "runs.csv", "\n".join(lines) + "\n")
    mt: dict[str, dict[str, object]] = {}
    for tr in traces:
        for key, value in summaries[tr.approach].items():
            mt.setdefault(key, {})[tr.approach] = value
    summary = {"experiment": f"plants-{p.name}", "points": [{"point": {}, "metrics": mt}], "metrics": mt}
    results.write_text(folder, "summary.json", results.dumps(summary))
    scenario: dict[str, object] = {"plant": p.name, "duration_s": p.duration_s, "reliability_limit": limit}
    if p.model is not None:  # the incubator's metrics are in °C, its quantity without a unit key
        scenario["unit"] = p.model.unit
    point = {
        "name": f"plants-{p.name}",
        "description": f"reproduce plants: the fault-free runs on {p.name}",
        "scenario": scenario,
        "approaches": [t.approach for t in traces],
        "runs": protocol.runs,
        "seed": protocol.seed,
    }
    results.write_manifest(folder, [point], protocol.seed, ["twinbench", *argv])


def draw_figures(folder: Path, res: dict[str, object], style: str) -> None:
    """Each plant's figure (``plant_<name>``) and, with fault runs, its fault figure (``fault_<name>``)."""
    from twinbench.output import figures  # matplotlib: imported only when the figures are drawn

    for name, by in res["traces"].items():  # type: ignore[attr-defined]
        if name == "incubator":
            unit, state = "°C", "box temperature T"
        else:
            pm = plants.plant_model(name)
            unit, state = pm.unit, f"{pm.state_names[pm.measured]} (measured)"
        figures.plant_figure(name, by, unit, state, folder, style=figures.STYLES[style])
        if name in res.get("fault_traces", {}):  # type: ignore[attr-defined]
            fname, fault_s, shown = res["fault_traces"][name]  # type: ignore[index]
            figures.plant_fault_figure(name, fname, shown, fault_s, unit, state, folder, figures.STYLES[style])


def run_command(args: argparse.Namespace, argv: list[str]) -> int:
    """``reproduce plants``: run, write the folder, print the table."""
    protocol = PlantsProtocol(
        _plants(args.plants),
        APPROACHES if args.approaches is None else args.approaches,
        args.runs,
        args.fault_runs,
        args.front_runs,
        args.mc_samples,
        args.seed,
        args.duration,
    )
    check_work(protocol)
    out = results.output_dir(args.out, "plants")
    display = console.progress(args.quiet)
    t0 = time.perf_counter()
    res = run_study(protocol, display)
    console.done(display)
    rows = res["rows"]
    summary = {k: res[k] for k in ("rows", "paired", "faults", "front", "coverage", "notes")}
    with results.atomic_dir(out) as tmp:
        results.write_text(tmp, "plants.csv", _csv(rows))  # type: ignore[arg-type]
        results.write_text(tmp, "paired.csv", _csv(res["paired"]))  # type: ignore[arg-type]
        results.write_text(tmp, "faults.csv", _csv(res["faults"]))  # type: ignore[arg-type]
        results.write_text(tmp, "front.csv", _csv(res["front"]))  # type: ignore[arg-type]
        results.write_text(tmp, "coverage.csv", _csv(res["coverage"]))  # type: ignore[arg-type]
        results.write_text(tmp, "summary.json", results.dumps(summary))
        results.write_manifest(tmp, protocol, args.seed, ["twinbench", *argv])
        for name, (p, traces, summaries) in res["runs_folders"].items():  # type: ignore[union-attr]
            write_runs_folder(tmp / name, p, traces, summaries, protocol, argv)
        style = base.figure_style(args)
        if style is not None:
            draw_figures(tmp, res, style)
    print(table(rows, res["paired"]))  # type: ignore[arg-type]
    for note in res["notes"]:  # type: ignore[union-attr]
        print(f"note: {note}")
    print(base.closing_line(f"{args.runs} runs per approach and plant, seed {args.seed}", t0, out))
    return 0


def study() -> base.Study:
    """The study on every plant (issue 14)."""
    return base.builtin("plants", DESCRIPTION, add_arguments, run_command)
