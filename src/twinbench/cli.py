"""The ``twinbench`` command line: thin — parse, call, print. Bad input: one line, exit 2."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from twinbench import __version__
from twinbench.errors import TwinbenchError


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), no usage dump."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise TwinbenchError(f"{self.prog}: {message}")


def _runs(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"runs must be a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"runs must be a whole number >= 1, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be a whole number >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"seed must be a whole number >= 0, got {text!r}")
    return value


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="twinbench",
        description="Benchmarks of digital-twin uncertainty mitigation (MDTS) against its baselines.",
    )
    parser.add_argument("--version", action="version", version=f"twinbench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    rep = sub.add_parser("reproduce", help="reproduce a study of the paper", description="Reproduce a study of the paper.")
    rep_sub = rep.add_subparsers(dest="study", required=True, parser_class=_Parser)
    paper = rep_sub.add_parser(
        "paper",
        help="the incubator study: PT, UAPT, UADT, MDTS, 100 runs x 2500 s",
        description=(
            "Run the paper's incubator study (PT, UAPT, UADT, MDTS; 100 runs x 2500 s at 1 ms Euler "
            "steps, paper semantics), print the switch-error table and write switch_errors.csv, "
            "uncertainty.csv, summary.json and manifest.json to --out."
        ),
    )
    paper.add_argument("--runs", type=_runs, default=100, help="Monte Carlo runs (default 100)")
    paper.add_argument("--seed", type=_seed, default=0, help="experiment seed, the SeedSequence entropy (default 0)")
    paper.add_argument("--out", type=Path, default=None, help="results folder (default: a fresh one under results/)")
    paper.add_argument("--approaches", default="PT,UAPT,UADT,MDTS", help="comma-separated (default PT,UAPT,UADT,MDTS)")
    paper.add_argument("--preset", default="paper", help="plant preset (default paper; see 'twinbench list')")
    paper.add_argument("--duration", type=_positive, default=None, help="seconds per run (default: the preset's)")
    paper.add_argument("--quiet", action="store_true", help="no progress output")

    fail = rep_sub.add_parser(
        "failure",
        help="the failure experiment: faults, detectors, latency and false alarms",
        description=(
            "Run the paper's failure experiment (box broken at 600 s of 2500 s runs) for PT, MDTS and "
            "the Kalman filter with each detector, plus fault-free runs (false alarms) and a small "
            "fault (G_box x 1.5); sweep each detector's threshold for the trade-off curves. Writes "
            "detections.csv, tradeoff.csv, summary.json, manifest.json and the figures to --out."
        ),
    )
    fail.add_argument("--runs", type=_runs, default=100, help="Monte Carlo runs per case (default 100)")
    fail.add_argument("--seed", type=_seed, default=0, help="experiment seed (default 0)")
    fail.add_argument("--out", type=Path, default=None, help="results folder (default: a fresh one under results/)")
    fail.add_argument("--sweep-runs", type=_runs, default=None, help="runs per trade-off point (default: --runs)")
    fail.add_argument("--no-sweep", action="store_true", help="skip the trade-off curves")
    fail.add_argument("--quiet", action="store_true", help="no progress output")

    runp = sub.add_parser(
        "run",
        help="run an experiment file (TOML)",
        description=(
            "Run an experiment file: every grid point x approach x detector on the same seeds. Writes "
            "switch_errors.csv, uncertainty.csv, runs.csv, trace_run0.csv, detections.csv (with "
            "detectors or faults), summary.json and manifest.json to --out. See benchmarks/*.toml."
        ),
    )
    runp.add_argument("experiment", type=Path, help="the experiment file (TOML)")
    runp.add_argument("--runs", type=_runs, default=None, help="override the file's runs")
    runp.add_argument("--seed", type=_seed, default=None, help="override the file's seed")
    runp.add_argument("--out", type=Path, default=None, help="results folder (default: a fresh one under results/)")
    runp.add_argument("--quiet", action="store_true", help="no progress output")

    cmp_ = sub.add_parser(
        "compare",
        help="compare results folders: means, bootstrap CIs, paired differences",
        description=(
            "Compare the runs.csv of one or more 'twinbench run' folders: for each metric and label "
            "(approach[/detector]), the mean over runs with a 95%% bootstrap CI, and the paired "
            "difference against --reference on common seeds and runs."
        ),
    )
    cmp_.add_argument("folders", type=Path, nargs="+", help="results folders")
    cmp_.add_argument("--reference", default=None, help="reference label (default: the first); e.g. MDTS or DIR:MDTS")
    cmp_.add_argument("--json", type=Path, default=None, help="also write the comparison as JSON here")

    rpt = sub.add_parser(
        "report",
        help="figures and a Markdown report of a results folder",
        description="Write figures/ (PNG and SVG) and report.md into a results folder, from its data files.",
    )
    rpt.add_argument("folder", type=Path, help="a results folder")

    sub.add_parser(
        "list",
        help="list presets, approaches, detectors, faults and metrics",
        description="List presets, approaches, detectors, faults and metrics, one line each.",
    )
    return parser


def _progress(quiet: bool):  # type: ignore[no-untyped-def]
    """A one-line progress display on a terminal (rewritten in place); None when quiet or piped."""
    if quiet or not sys.stderr.isatty():
        return None

    def show(msg: str) -> None:
        print(f"\r\x1b[2K{msg}", end="", file=sys.stderr, flush=True)

    return show


def _done(progress: object) -> None:
    if progress is not None:
        print(file=sys.stderr, flush=True)


def cmd_reproduce_paper(args: argparse.Namespace, argv: list[str]) -> int:
    from twinbench import harness, plants, reproduce, results
    from twinbench.approaches import parse_approaches

    chosen = parse_approaches(args.approaches)
    scenario = harness.paper_scenario(plants.preset(args.preset), args.duration)
    protocol = reproduce.PaperProtocol(scenario, tuple(a.name for a in chosen), args.runs, args.seed)
    out = args.out if args.out is not None else results.default_out_dir("paper")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise TwinbenchError(f"output folder {out} already exists and is not empty")
    t0 = time.perf_counter()
    traces, summary, timings = reproduce.run_protocol(scenario, chosen, args.runs, args.seed, _progress(args.quiet))
    summary["wall_time_s"] = {k: round(v, 3) for k, v in timings.items()}
    reproduce.write_folder(out, traces, summary, protocol, args.seed, ["twinbench", *argv])
    print(reproduce.table(summary))
    print(f"\n{args.runs} runs x {scenario.duration_s:g} s, seed {args.seed}, "
          f"{time.perf_counter() - t0:.1f} s wall; results in {out}")
    return 0


def cmd_reproduce_failure(args: argparse.Namespace, argv: list[str]) -> int:
    from twinbench import alarms, failure, figures, harness, plants, reproduce, results

    scenario = harness.paper_scenario(plants.paper())
    out = args.out if args.out is not None else results.default_out_dir("failure")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise TwinbenchError(f"output folder {out} already exists and is not empty")
    progress = _progress(args.quiet)
    t0 = time.perf_counter()
    configs = failure.default_configs()
    summary, rows, ref = failure.run_failure(scenario, configs, args.runs, args.seed, progress)
    sweep: list[dict[str, object]] = []
    if not args.no_sweep:
        kf = "BKF" if "BKF" in failure.APPROACHES else None
        pairs = [("MDTS", "consistency"), ("MDTS", "nis"), ("MDTS", "cusum")]
        if kf is not None:
            pairs += [(kf, "consistency"), (kf, "nis"), (kf, "cusum")]
        sweep = failure.tradeoff(scenario, tuple(pairs), args.sweep_runs or args.runs, args.seed, progress)
        summary["tradeoff"] = sweep
    protocol = {"scenario": scenario, "configs": configs, "runs": args.runs, "seed": args.seed,
                "deadline_s": failure.DEADLINE_S}
    with results.atomic_dir(out) as tmp:
        results.write_text(tmp, "detections.csv", alarms.detections_csv(rows))
        if sweep:
            results.write_text(tmp, "tradeoff.csv", failure.tradeoff_csv(sweep))
            figures.tradeoff_figure(sweep, tmp)
        shown = {k: v for k, v in ref.items() if k in ("PT/none", "MDTS/consistency")}
        figures.failure_figure(shown, 0, 600.0, tmp)
        results.write_text(tmp, "summary.json", results.dumps(summary))
        results.write_text(tmp, "manifest.json", results.dumps(results.manifest(protocol, args.seed, ["twinbench", *argv])))
    print(failure.table(summary))
    print(f"\n{args.runs} runs per case, seed {args.seed}, {time.perf_counter() - t0:.1f} s wall; results in {out}")
    return 0


def cmd_run(args: argparse.Namespace, argv: list[str]) -> int:
    from twinbench import experiments, results, runner

    exps = experiments.with_overrides(experiments.load(args.experiment), args.runs, args.seed)
    out = args.out if args.out is not None else results.default_out_dir(exps[0].name)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise TwinbenchError(f"output folder {out} already exists and is not empty")
    progress = _progress(args.quiet)
    t0 = time.perf_counter()
    outcomes = runner.run_experiments(exps, progress)
    _done(progress)
    summary = runner.write_results(out, exps, outcomes, ["twinbench", *argv])
    print(runner.table(summary))
    print(f"{exps[0].name}: {len(exps)} point(s), {exps[0].runs} runs, seed {exps[0].seed}, "
          f"{time.perf_counter() - t0:.1f} s wall; results in {out}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from twinbench import compare, results

    result = compare.compare(list(args.folders), args.reference)
    print(compare.table(result))
    if args.json is not None:
        args.json.write_text(results.dumps(result), encoding="utf-8")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from twinbench import report

    path = report.build(args.folder)
    print(f"wrote {path} and {path.parent / 'figures'}")
    return 0


def cmd_list() -> int:
    from twinbench.approaches import APPROACHES
    from twinbench.plants import PRESETS

    print("presets:")
    for name, factory in PRESETS.items():
        first = (factory.__doc__ or "").strip().splitlines()[0]
        print(f"  {name:<10} {first}")
    print("approaches:")
    for a in APPROACHES.values():
        print(f"  {a.name:<10} {a.description}")
    from twinbench.detectors import DETECTOR_DESCRIPTIONS
    from twinbench.faults import FAULT_DESCRIPTIONS

    print("detectors:")
    for name, text in DETECTOR_DESCRIPTIONS.items():
        print(f"  {name:<20} {text}")
    print("faults:")
    for name, text in FAULT_DESCRIPTIONS.items():
        print(f"  {name:<18} {text}")
    print("metrics:")
    for name, text in METRIC_DESCRIPTIONS.items():
        print(f"  {name:<24} {text}")
    return 0


METRIC_DESCRIPTIONS = {
    "mean_abs_switch_error_c": "mean |perceived - true T| at heater switches, with a run-bootstrap 95% CI",
    "rmse_c": "RMSE of perceived vs true T over all ticks",
    "coverage_2sigma": "fraction of ticks with true T within perceived T +- 2 sigma (ideal 0.95)",
    "nees / nis": "normalised estimation error / innovation squared, with chi2 95% bands",
    "syncs_per_run": "times per run the twin took information from the plant (resets, updates)",
    "latency_s": "alarm time - fault time (detections.csv)",
    "false_alarms_per_hour": "alarms on fault-free runs per monitored hour",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
        if args.command == "reproduce" and args.study == "paper":
            return cmd_reproduce_paper(args, argv)
        if args.command == "reproduce" and args.study == "failure":
            return cmd_reproduce_failure(args, argv)
        if args.command == "run":
            return cmd_run(args, argv)
        if args.command == "compare":
            return cmd_compare(args)
        if args.command == "report":
            return cmd_report(args)
        if args.command == "list":
            return cmd_list()
        raise TwinbenchError(f"unknown command {args.command!r}")
    except TwinbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
