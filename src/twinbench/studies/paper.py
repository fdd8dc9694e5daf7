"""``twinbench reproduce paper``: the paper's incubator study (Sec. 5.1), measured.

PT, UAPT, UADT and MDTS, 100 runs × 2500 s at 1 ms Euler steps in the paper's semantics, the
true plant driven by each approach's own heater command; the error at every heater switch, the
uncertainties U′, U, μ at every tick, MDTS's resets, and the UADT σ at 2500 s (paper: 2.52 °C).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from twinbench.analysis import compare, metrics
from twinbench.core import limits
from twinbench.engines import harness
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import Approach, check, parse_approaches
from twinbench.output import progress as console
from twinbench.output import results
from twinbench.studies import base
from twinbench.system import plants
from twinbench.system.scenario import Scenario, paper_scenario

ProgressFn = Callable[[str], None]


@dataclass(frozen=True)
class PaperProtocol:
    """What ``reproduce paper`` runs (resolved and written to ``manifest.json``)."""

    scenario: Scenario
    approaches: tuple[str, ...]
    runs: int
    seed: int
    semantics: str = "paper"


bootstrap_rng = compare.bootstrap_rng
"""The analysis stream (:func:`twinbench.analysis.compare.bootstrap_rng`), fresh per label."""


def run_protocol(
    scenario: Scenario, approaches: tuple[Approach, ...], runs: int, seed: int, progress: ProgressFn | None = None
) -> tuple[list[Trace], dict[str, object], dict[str, float]]:
    """Run every approach on the same seeds; return traces, the summary and wall time per approach."""
    traces: list[Trace] = []
    timings: dict[str, float] = {}
    for a in approaches:
        if progress is not None:
            progress(f"running {a.name}: {runs} runs x {scenario.duration_s:g} s")
        t0 = time.perf_counter()
        traces.append(harness.run(scenario, a, runs, seed))
        timings[a.name] = time.perf_counter() - t0
    summary: dict[str, object] = {"approaches": {}}
    for tr in traces:
        summary["approaches"][tr.approach] = metrics.approach_summary(tr, bootstrap_rng(seed))  # type: ignore[index]
    return traces, summary, timings


def table(summary: dict[str, object]) -> str:
    """The printed table of ``reproduce paper``."""
    rows = summary["approaches"]
    assert isinstance(rows, dict)
    head = (
        f"{'approach':<8} {'mean|err|':>9} {'95% CI':>17} {'median':>7} {'q1':>6} {'q3':>6} "
        f"{'sw/run':>6} {'syncs/run':>9} {'cov2s':>6} {'NIS':>6} {'U range':>15} {'mu range':>15} {'sigma(end)':>10}"
    )
    lines = [head, "-" * len(head)]

    def rng(v: object) -> str:
        return "-" if v is None else f"{v[0]:.3f}-{v[1]:.3f}"  # type: ignore[index]

    def opt(v: object, width: int) -> str:
        return f"{'-':>{width}}" if v is None else f"{v:{width}.3f}"

    for name, s in rows.items():
        m = s["mean_abs_switch_error_c"]
        fin = s["final_twin_sigma_t_c"]
        lines.append(
            f"{name:<8} {m['value']:9.4f} [{m['ci95'][0]:.4f}, {m['ci95'][1]:.4f}] "
            f"{s['median_abs_switch_error_c']:7.4f} {s['quartiles_abs_switch_error_c'][0]:6.3f} "
            f"{s['quartiles_abs_switch_error_c'][1]:6.3f} {s['switches_per_run']:6.2f} {s['syncs_per_run']:9.2f} "
            f"{opt(s.get('coverage_2sigma'), 6)} {opt(s.get('nis_mean'), 6)} "
            f"{rng(s['sigma_model_range_c']):>15} {rng(s['sigma_fused_range_c']):>15} "
            f"{'-' if fin is None else f'{fin:.4f}':>10}"
        )
    return "\n".join(lines)


def write_folder(
    out: Path, traces: list[Trace], summary: dict[str, object], protocol: object, seed: int, command: list[str]
) -> None:
    """Write the results folder of a protocol run, atomically."""
    with results.atomic_dir(out) as tmp:
        results.write_text(tmp, "switch_errors.csv", results.switch_errors_csv(traces))
        results.write_text(tmp, "uncertainty.csv", results.uncertainty_csv(traces))
        results.write_text(tmp, "trace_run0.csv", results.trace_run_csv(traces, 0))
        results.write_text(tmp, "summary.json", results.dumps(summary))
        results.write_manifest(tmp, protocol, seed, command)


# --- the `twinbench reproduce paper` subcommand ---------------------------------------------------

DESCRIPTION = (
    "Run the paper's incubator study (PT, UAPT, UADT, MDTS; 100 runs x 2500 s at 1 ms Euler "
    "steps, paper semantics), print the switch-error table and write switch_errors.csv, "
    "uncertainty.csv, summary.json and manifest.json to --out."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``reproduce paper``."""
    base.add_run_options(p, 100, "Monte Carlo runs (default 100)", base.SEED_ENTROPY_HELP)
    p.add_argument(
        "--approaches",
        default="PT,UAPT,UADT,MDTS",
        help="comma-separated (default PT,UAPT,UADT,MDTS); also plug-ins or 'package.module:factory'",
    )
    p.add_argument(
        "--preset",
        default="paper",
        help="plant preset (default paper; see 'twinbench list'), a plug-in, 'package.module:factory' or a .toml",
    )
    base.add_duration(p)
    base.add_quiet(p)


def run_command(args: argparse.Namespace, argv: list[str]) -> int:
    """``reproduce paper``: the protocol of the options, run, written to the folder, the table printed."""
    chosen = parse_approaches(args.approaches)
    scenario = paper_scenario(plants.preset(args.preset), args.duration)
    for a in chosen:
        check(a, scenario, "--approaches")
    protocol = PaperProtocol(scenario, tuple(a.name for a in chosen), args.runs, args.seed)
    out = results.output_dir(args.out, "paper")
    limits.check(base.closed_loop_work("reproduce paper", scenario, args.runs, len(chosen)))  # type: ignore[arg-type]
    display = console.progress(args.quiet)
    t0 = time.perf_counter()
    traces, summary, timings = run_protocol(scenario, chosen, args.runs, args.seed, display)
    console.done(display)
    summary["wall_time_s"] = {k: round(v, 3) for k, v in timings.items()}
    write_folder(out, traces, summary, protocol, args.seed, ["twinbench", *argv])
    print(table(summary))
    print(base.closing_line(f"{args.runs} runs x {scenario.duration_s:g} s, seed {args.seed}", t0, out))
    return 0


def study() -> base.Study:
    """The paper's incubator study (Sec. 5.1)."""
    return base.builtin("paper", DESCRIPTION, add_arguments, run_command)
