"""``twinbench reproduce paper``: the paper's incubator study (Sec. 5.1), measured.

PT, UAPT, UADT and MDTS, 100 runs × 2500 s at 1 ms Euler steps in the paper's semantics, the
true plant driven by each approach's own heater command; the error at every heater switch, the
uncertainties U′, U, μ at every tick, MDTS's resets, and the UADT σ at 2500 s (paper: 2.52 °C).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from twinbench.engines import harness
from twinbench.analysis import metrics
from twinbench.output import results
from twinbench.estimators.approaches import Approach
from twinbench.engines.harness import Scenario, Trace

ProgressFn = Callable[[str], None]


@dataclass(frozen=True)
class PaperProtocol:
    """What ``reproduce paper`` runs (resolved and written to ``manifest.json``)."""

    scenario: Scenario
    approaches: tuple[str, ...]
    runs: int
    seed: int
    semantics: str = "paper"


def bootstrap_rng(entropy: int) -> np.random.Generator:
    """The analysis stream (bootstrap resampling), separate from every run's streams."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(entropy), 0xB0075])))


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
        results.write_text(tmp, "manifest.json", results.dumps(results.manifest(protocol, seed, command)))
