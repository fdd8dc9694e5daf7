"""The ``twinbench`` command line: thin — parse, call, print. Bad input: one line, exit 2."""

from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

from twinbench import __version__
from twinbench.core.errors import TwinbenchError


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), no usage dump."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise TwinbenchError(f"{self.prog}: {message}")


def _whole(option: str, minimum: int) -> Callable[[str], int]:
    """An argparse type for a whole number >= ``minimum`` whose error names ``option``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{option} must be a whole number >= {minimum}, got {text!r}")
        return value

    return parse


def _count(option: str) -> Callable[[str], int]:
    """A whole number >= 1 (runs, workers, samples ...)."""
    return _whole(option, 1)


_runs = _count("runs")
_seed = _whole("seed", 0)


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every command.

    Long (~130 lines) on purpose: it is a flat declaration of the commands and their options, one
    ``add_argument`` per line, read top to bottom; splitting it would scatter the CLI's reference.
    """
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
    paper.add_argument("--approaches", default="PT,UAPT,UADT,MDTS",
                       help="comma-separated (default PT,UAPT,UADT,MDTS); also plug-ins or 'package.module:factory'")
    paper.add_argument("--preset", default="paper",
                       help="plant preset (default paper; see 'twinbench list'), a plug-in, 'package.module:factory' or a .toml")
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
    fail.add_argument("--sweep-runs", type=_count("--sweep-runs"), default=None, help="runs per trade-off point (default: --runs)")
    fail.add_argument("--no-sweep", action="store_true", help="skip the trade-off curves")
    fail.add_argument("--quiet", action="store_true", help="no progress output")

    unc = rep_sub.add_parser(
        "uncertainty",
        help="is the twin's sigma trustworthy: paper vs linear vs Monte Carlo, and the ablation",
        description=(
            "Calibrate the twin's uncertainty open loop (paper rules, linear propagation and a Monte "
            "Carlo reference under the paper UADT's heater schedule: sigma(t), coverage of +-2 sigma, "
            "the error budget), then rerun the paper's comparison with the linear twin (UADT-L, "
            "MDTS-L) next to PT, UAPT, UADT, MDTS and KF, and sweep MDTS-L's reliability limit. Writes "
            "sigma_t.csv, ablation.csv, summary.json, manifest.json and flow_pipes.png/svg to --out."
        ),
    )
    unc.add_argument("--out", type=Path, default=None, help="results folder (default: a fresh one under results/)")
    unc.add_argument("--samples", type=_count("--samples"), default=10_000, help="Monte Carlo samples (default 10000)")
    unc.add_argument("--runs", type=_runs, default=100, help="closed-loop runs per approach and per limit (default 100)")
    unc.add_argument("--seed", type=_seed, default=0, help="experiment seed (default 0)")
    unc.add_argument("--quiet", action="store_true", help="no progress output")

    tro = rep_sub.add_parser(
        "tradeoff",
        help="communication against accuracy: MDTS vs variance-, innovation-triggered and periodic KFs",
        description=(
            "Sweep the triggered Kalman filters (VKF, IKF, PKF) over their thresholds and MDTS (paper "
            "semantics) / MDTS-L (linear) over the reliability limit, with the per-step KF and the "
            "never-syncing twin as end points, on the same seeds: syncs per hour against mean |switch "
            "error| (95% CI), RMSE and coverage; the approaches at 5, 20 and 100 syncs per hour by "
            "interpolation. Writes front.csv, matched.csv, summary.json, manifest.json and "
            "tradeoff_front.png/svg to --out."
        ),
    )
    tro.add_argument("--runs", type=_runs, default=100, help="Monte Carlo runs per point (default 100)")
    tro.add_argument("--seed", type=_seed, default=0, help="experiment seed (default 0)")
    tro.add_argument("--out", type=Path, default=None, help="results folder (default: a fresh one under results/)")
    tro.add_argument("--semantics", default="paper,linear", help="comma-separated: paper, linear (default paper,linear)")
    tro.add_argument("--duration", type=_positive, default=None, help="seconds per run (default: the preset's)")
    tro.add_argument("--quiet", action="store_true", help="no progress output")

    runp = sub.add_parser(
        "run",
        help="run an experiment file (TOML)",
        description=(
            "Run an experiment file: every grid point x approach x detector on the same seeds. Writes "
            "switch_errors.csv, uncertainty.csv, runs.csv, trace_run0.csv, detections.csv (with "
            "detectors or faults), summary.json and manifest.json to --out. Examples: benchmarks/experiments/*.toml."
        ),
    )
    runp.add_argument("experiment", type=Path, help="the experiment file (TOML)")
    runp.add_argument("--runs", type=_runs, default=None, help="override the file's runs")
    runp.add_argument("--seed", type=_seed, default=None, help="override the file's seed")
    runp.add_argument("--out", type=Path, default=None, help="results folder (default: a fresh one under results/)")
    runp.add_argument("--quiet", action="store_true", help="no progress output")
    runp.add_argument("--workers", type=_count("--workers"), default=None, help="run tasks in a local pool of N processes")
    runp.add_argument("--scheduler", default=None, help="run tasks on a dask.distributed scheduler (tcp://HOST:PORT)")
    runp.add_argument("--task-runs", type=_count("--task-runs"), default=None,
                      help="runs per task (default: all runs of a point in-process, 25 with --workers/--scheduler)")

    cmp_ = sub.add_parser(
        "compare",
        help="compare results folders: means, bootstrap CIs, paired differences",
        description=(
            "Compare the runs.csv of one or more 'twinbench run' folders: for each metric and label "
            "(approach[/detector]), the mean over runs with a 95% bootstrap CI, and the paired "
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

    _add_data_commands(sub)

    sub.add_parser(
        "list",
        help="list presets, approaches, detectors, faults and metrics",
        description="List presets, approaches, detectors, faults and metrics, one line each.",
    )
    return parser


class _Progress:
    """Progress of long work on stderr: on a terminal one line rewritten in place (with a bar for
    "[k/n ..." messages); otherwise (a log file, a pipe) one time-stamped line per message, at most
    one every :attr:`interval_s` seconds, so a redirected run still shows it is alive."""

    interval_s = 5.0

    def __init__(self) -> None:
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.last_line = -math.inf
        self.pending = ""

    def __call__(self, msg: str) -> None:
        now = time.perf_counter()
        if not self.tty:
            self.pending = msg
            if now - self.last_line >= self.interval_s:
                self._line(now)
            return
        counted = re.match(r"\[(\d+)/(\d+)", msg)  # "[k/n ...]": draw a bar in front
        bar = ""
        if counted and int(counted.group(2)) > 0:
            filled = int(24 * int(counted.group(1)) / int(counted.group(2)))
            bar = "|" + "#" * filled + "-" * (24 - filled) + "| "
        print(f"\r\x1b[2K{bar}{msg}", end="", file=sys.stderr, flush=True)
        self.pending = msg

    def _line(self, now: float) -> None:
        print(f"[{now - self.t0:7.1f} s] {self.pending}", file=sys.stderr, flush=True)
        self.last_line, self.pending = now, ""

    def done(self) -> None:
        """End the display: the terminal line is closed; a throttled last message is printed."""
        if self.tty:
            print(file=sys.stderr, flush=True)
        elif self.pending:
            self._line(time.perf_counter())


def _progress(quiet: bool) -> _Progress | None:
    """The progress display of a command; None with ``--quiet``."""
    return None if quiet else _Progress()


def _done(progress: _Progress | None) -> None:
    if progress is not None:
        progress.done()


def _closed_loop_work(what: str, scenario: object, runs: int, series: int) -> object:
    """The :class:`twinbench.core.limits.Work` of ``runs`` closed-loop runs of ``series`` approaches."""
    from twinbench.core import limits

    return limits.Work(what, runs, scenario.n_ticks, series, scenario.n_steps)  # type: ignore[attr-defined]


def cmd_reproduce_paper(args: argparse.Namespace, argv: list[str]) -> int:
    from twinbench.engines import harness
    from twinbench.core import limits
    from twinbench.system import plants
    from twinbench.studies import paper as reproduce
    from twinbench.output import results
    from twinbench.estimators.approaches import check, parse_approaches

    chosen = parse_approaches(args.approaches)
    scenario = harness.paper_scenario(plants.preset(args.preset), args.duration)
    for a in chosen:
        check(a, scenario, "--approaches")
    protocol = reproduce.PaperProtocol(scenario, tuple(a.name for a in chosen), args.runs, args.seed)
    out = results.output_dir(args.out, "paper")
    limits.check(_closed_loop_work("reproduce paper", scenario, args.runs, len(chosen)))  # type: ignore[arg-type]
    progress = _progress(args.quiet)
    t0 = time.perf_counter()
    traces, summary, timings = reproduce.run_protocol(scenario, chosen, args.runs, args.seed, progress)
    _done(progress)
    summary["wall_time_s"] = {k: round(v, 3) for k, v in timings.items()}
    reproduce.write_folder(out, traces, summary, protocol, args.seed, ["twinbench", *argv])
    print(reproduce.table(summary))
    print(f"\n{args.runs} runs x {scenario.duration_s:g} s, seed {args.seed}, "
          f"{time.perf_counter() - t0:.1f} s wall; results in {out}")
    return 0


def cmd_reproduce_failure(args: argparse.Namespace, argv: list[str]) -> int:
    from twinbench.analysis import alarms
    from twinbench.studies import failure
    from twinbench.output import figures
    from twinbench.engines import harness
    from twinbench.core import limits
    from twinbench.system import plants
    from twinbench.studies import paper as reproduce
    from twinbench.output import results

    scenario = harness.paper_scenario(plants.paper())
    out = results.output_dir(args.out, "failure")
    configs = failure.default_configs()
    limits.check(_closed_loop_work("reproduce failure", scenario, args.runs, 3 * len(configs)))  # type: ignore[arg-type]
    progress = _progress(args.quiet)
    t0 = time.perf_counter()
    summary, rows, ref = failure.run_failure(scenario, configs, args.runs, args.seed, progress)
    sweep: list[dict[str, object]] = []
    if not args.no_sweep:
        kf = "BKF" if "BKF" in failure.APPROACHES else None
        pairs = [("MDTS", "consistency"), ("MDTS", "nis"), ("MDTS", "cusum")]
        if kf is not None:
            pairs += [(kf, "consistency"), (kf, "nis"), (kf, "cusum")]
        sweep = failure.tradeoff(scenario, tuple(pairs), args.sweep_runs or args.runs, args.seed, progress)
        summary["tradeoff"] = sweep
    _done(progress)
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
    from twinbench.experiments import backends
    from twinbench.experiments import spec as experiments
    from twinbench.core import limits
    from twinbench.output import results
    from twinbench.experiments import runner

    if args.workers is not None and args.scheduler is not None:
        raise TwinbenchError("--workers and --scheduler exclude each other")
    exps = experiments.with_overrides(experiments.load(args.experiment), args.runs, args.seed)
    block = args.task_runs if args.task_runs is not None else (None if args.workers is None and args.scheduler is None else 25)
    fp = runner.fingerprint(exps, block)
    resumed = runner.find_resumable(Path("results"), exps[0].name, fp) if args.out is None else None
    out = results.output_dir(args.out if resumed is None else resumed, exps[0].name)
    limits.check(limits.Work(
        str(args.experiment), sum(e.runs for e in exps), max(e.scenario.n_ticks for e in exps),
        max(len(backends.configs(e)) for e in exps), max(e.scenario.n_steps for e in exps),
    ))
    backend: backends.Backend = backends.InProcess()
    if args.workers is not None:
        backend = backends.ProcessPool(args.workers)
    elif args.scheduler is not None:
        backend = backends.Dask(args.scheduler)
    store = out.parent / f".{out.name}.tasks"
    progress = _progress(args.quiet)
    if resumed is not None and progress is not None:
        progress(f"resuming the interrupted run in {out}")
    t0 = time.perf_counter()
    outcomes = runner.run_experiments(exps, progress, backend, block, store)
    _done(progress)
    summary = runner.write_results(out, exps, outcomes, ["twinbench", *argv])
    shutil.rmtree(store, ignore_errors=True)
    print(runner.table(summary))
    print(f"{exps[0].name}: {len(exps)} point(s), {exps[0].runs} runs, seed {exps[0].seed}, "
          f"{time.perf_counter() - t0:.1f} s wall; results in {out}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from twinbench.analysis import compare
    from twinbench.output import results

    if args.json is not None:
        results.new_file(args.json, "--json")
    result = compare.compare(list(args.folders), args.reference)
    for warning in compare.pairing_warnings(list(args.folders)):
        print(f"warning: {warning}", file=sys.stderr)
    print(compare.table(result))
    if args.json is not None:
        results.write_new_file(args.json, results.dumps(result), "--json")
    return 0


def cmd_reproduce_uncertainty(args: argparse.Namespace, argv: list[str]) -> int:
    from twinbench.engines import harness
    from twinbench.core import limits
    from twinbench.system import plants
    from twinbench.output import results
    from twinbench.studies import uncertainty as uncertainty_study

    if args.samples < 2:
        raise TwinbenchError(f"--samples must be >= 2, got {args.samples}")
    scenario = harness.paper_scenario(plants.paper())
    protocol = uncertainty_study.UncertaintyProtocol(
        scenario=scenario, samples=args.samples, runs=args.runs, sweep_runs=args.runs, seed=args.seed
    )
    out = results.output_dir(args.out, "uncertainty")
    limits.check(limits.Work("reproduce uncertainty (Monte Carlo)", args.samples, scenario.n_ticks, 2,
                             scenario.n_steps, bytes_per_item=64))
    limits.check(_closed_loop_work("reproduce uncertainty", scenario, args.runs,
                                   len(protocol.approaches) + len(protocol.limits_c)))  # type: ignore[arg-type]
    progress = _progress(args.quiet)
    t0 = time.perf_counter()
    result = uncertainty_study.run_study(protocol, progress)
    _done(progress)
    uncertainty_study.write_folder(out, result, protocol, ["twinbench", *argv])
    print(uncertainty_study.table(result.summary))
    print(f"\n{args.samples} MC samples, {args.runs} runs, seed {args.seed}, "
          f"{time.perf_counter() - t0:.1f} s wall; results in {out}")
    return 0


def cmd_reproduce_tradeoff(args: argparse.Namespace, argv: list[str]) -> int:
    from twinbench.engines import harness
    from twinbench.core import limits
    from twinbench.system import plants
    from twinbench.output import results
    from twinbench.studies import tradeoff

    semantics = tradeoff.parse_semantics(args.semantics)
    missing = tradeoff.missing_approaches(semantics)
    if missing:
        raise TwinbenchError(f"--semantics {','.join(semantics)} needs approach(es) {', '.join(missing)}, not registered")
    scenario = harness.paper_scenario(plants.paper(), args.duration)
    protocol = tradeoff.TradeoffProtocol(scenario=scenario, runs=args.runs, seed=args.seed, semantics=semantics)
    out = results.output_dir(args.out, "tradeoff")
    series = (1 + len(protocol.vkf_thresholds_c2) + len(protocol.ikf_deltas_c) + len(protocol.pkf_periods)
              + len(protocol.mdts_limits_c) + len(protocol.mdts_l_limits_c) + 2)
    limits.check(_closed_loop_work("reproduce tradeoff", scenario, args.runs, series))  # type: ignore[arg-type]
    progress = _progress(args.quiet)
    t0 = time.perf_counter()
    points = tradeoff.run_front(protocol, progress)
    _done(progress)
    rows = tradeoff.matched(points, protocol.targets_per_hour)
    tradeoff.write_folder(out, points, rows, protocol, ["twinbench", *argv])
    print(tradeoff.front_table(points))
    print("\nat matched sync rates (interpolated in log syncs/h between bracketing points; '-': outside the curve)")
    print(tradeoff.matched_table(rows))
    print(f"\n{args.runs} runs x {scenario.duration_s:g} s per point, seed {args.seed}, "
          f"{time.perf_counter() - t0:.1f} s wall; results in {out}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from twinbench.output import report

    path = report.build(args.folder)
    print(f"wrote {path} and {path.parent / 'figures'}")
    return 0


def _listed(entry: object, width: int) -> str:
    """One line of ``twinbench list``: name, description, and the origin of a plug-in."""
    from twinbench.core.registry import Entry

    assert isinstance(entry, Entry)
    mark = "" if entry.builtin else f"  [plug-in: {entry.origin}]"
    return f"  {entry.name:<{width}} {entry.description}{mark}"


def cmd_list() -> int:
    from twinbench.estimators import approaches
    from twinbench.detectors import base as detectors
    from twinbench.system import plants
    from twinbench.system.faults import FAULT_DESCRIPTIONS

    print("presets:")
    for e in plants.REGISTRY.entries():
        print(_listed(e, 16))
    print("approaches:")
    for e in approaches.REGISTRY.entries():
        print(_listed(e, 16))
    print("detectors:")
    for e in detectors.REGISTRY.entries():
        print(_listed(e, 20))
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


def _columns(text: str) -> tuple[str, ...]:
    cols = tuple(c.strip() for c in text.split(",") if c.strip())
    if not cols:
        raise argparse.ArgumentTypeError(f"expected comma-separated column names, got {text!r}")
    return cols


def _horizons(text: str) -> tuple[int, ...]:
    try:
        hs = tuple(int(h) for h in text.split(",") if h.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"horizons must be whole numbers >= 1, got {text!r}") from None
    if not hs or min(hs) < 1:
        raise argparse.ArgumentTypeError(f"horizons must be whole numbers >= 1, got {text!r}")
    return hs


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if value != value or abs(value) == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _add_layout_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--layout", default="auto",
                   help="column layout: auto (known file names, else room = the steadiest of t1..t3), "
                        "lid2021 (box t2,t3; room t1; ns), cal2023 (box t1,t2; room t3; ns), y2020 (box t2,t3; room t1; s), "
                        "uniform2020 (box t1,t2,t3; no room sensor; s)")
    p.add_argument("--box-columns", type=_columns, default=None, help="override: comma-separated box sensor columns")
    p.add_argument("--room-column", default=None, help="override: the room sensor column")


def _add_data_commands(sub) -> None:  # type: ignore[no-untyped-def]
    """The real-data subcommands: data fetch/list, calibrate, replay."""
    dat = sub.add_parser("data", help="recorded runs of the real incubator: list, fetch",
                         description="Recorded runs of the real incubator (INTO-CPS-Association/example_digital-twin_incubator).")
    dat_sub = dat.add_subparsers(dest="data_command", required=True, parser_class=_Parser)
    fetch = dat_sub.add_parser(
        "fetch", help="download a recording (hash-pinned) from the upstream repository",
        description=(
            "Download the named recording from INTO-CPS-Association/example_digital-twin_incubator at "
            "commit 2f08c4f6916258582715e6fc705b4c315d55baaa into DEST/<folder>/<file>, check its pinned "
            "SHA-256 and move it into place atomically; on a mismatch nothing is written. A file already "
            "there with the right hash is kept. Names: see 'twinbench data list'."
        ),
    )
    fetch.add_argument("name", help="recording name (see 'twinbench data list')")
    fetch.add_argument("--dest", type=Path, default=None,
                       help="destination folder (default: $TWINBENCH_DATA if set, else the per-user data folder; "
                            "'twinbench data list' shows it)")
    fetch.add_argument("--base-url", default=None, help="download from BASE/<folder>/<file> instead of GitHub (a mirror)")
    fetch.add_argument("--timeout", type=_positive, default=30.0, help="network timeout in seconds (default 30)")
    lst = dat_sub.add_parser("list", help="known recordings with sizes and SHA-256",
                             description="List every upstream recording: name, size, SHA-256, upstream path, whether a copy "
                                         "is present, kind and layout (box/room sensor columns, time unit), its events file.")
    lst.add_argument("--dir", type=Path, default=None,
                     help="look for copies only here (default: $TWINBENCH_DATA, the source checkout's "
                          "../shared/data/incubator, the per-user data folder, in that order)")

    cal = sub.add_parser(
        "calibrate", help="fit the two-state model to a recording; print parameters +- sigma; write a preset",
        description=(
            "Fit C_air, G_box, C_heater, G_heater (and the unknown initial heater temperature) of the "
            "two-state model by least squares on the open-loop prediction of the box temperature, driven "
            "by the recorded heater command and room temperature (exact ZOH over the actual sample "
            "intervals). P_on = V*I is fixed at the start preset's (the overall scale of C, G and P is not "
            "identifiable). Prints each parameter +- its standard uncertainty (s^2 (J^T J)^-1) and the "
            "correlations; --out writes a preset TOML (twin = truth = fitted, twin_sigma = fitted sigmas)."
        ),
    )
    cal.add_argument("data", type=Path, metavar="DATA.csv", help="recording CSV")
    cal.add_argument("--out", type=Path, default=None, metavar="PRESET.toml", help="write the calibrated preset here (TOML; must not exist)")
    cal.add_argument("--start", default="incubator",
                     help="start values and V, I: incubator, incubator-2021, paper or a .toml (default incubator)")
    cal.add_argument("--check", action="append", default=[], metavar="DATA.csv[,EVENTS.csv]",
                     help="also report h-step-ahead prediction errors on this recording (lid-open windows of "
                          "EVENTS.csv left out; layout auto); repeatable")
    cal.add_argument("--horizons", type=_horizons, default=(1, 100), help="prediction horizons in samples (default 1,100)")
    _add_layout_args(cal)

    rp = sub.add_parser(
        "replay", help="replay a recording open loop: UADT, MDTS, KF, UKF with every detector",
        description=(
            "Replay a recording open loop (the recorded heater command is the input): UADT and MDTS in the "
            "paper's semantics and the KF/UKF baselines follow the readings; every detector watches each "
            "approach. An alarm re-synchronises the approach with the reading and re-arms the detector. "
            "Writes alarms.csv (approach,detector,time_s), summary.json (with --events: latency per lid "
            "opening and false alarms outside [open, close + 60 s]), replay.png/svg and manifest.json to --out."
        ),
    )
    rp.add_argument("data", type=Path, metavar="DATA.csv", help="recording CSV")
    rp.add_argument("--events", type=Path, default=None, metavar="EVENTS.csv", help="events.csv with the lid openings (time in ns, event)")
    rp.add_argument("--preset", default="incubator",
                    help="plant preset: incubator, incubator-2021 (the 2020-2021 hardware), paper, or a .toml (default incubator)")
    rp.add_argument("--out", type=Path, default=None, help="results folder (default: a fresh one under results/)")
    rp.add_argument("--approaches", default="UADT,MDTS,KF,UKF",
                    help="comma-separated (default UADT,MDTS,KF,UKF); also plug-in estimators or 'package.module:factory'")
    rp.add_argument("--detectors", default=None,
                    help="comma-separated detectors (default: every built-in); also plug-ins or 'package.module:factory' "
                         "(plug-ins run on KF, UKF and plug-in estimators)")
    rp.add_argument("--th0", type=_number, default=None, help="heater temperature at the first sample, C (default: the first reading)")
    rp.add_argument("--tune-on", type=Path, default=None,
                    metavar="CAL.csv",
                    help="choose each detector's threshold as the most sensitive one with no alarm on this lid-closed "
                         "recording (layout auto; default: the detectors' defaults)")
    rp.add_argument("--tune-preset", default=None, help="preset for --tune-on (default: --preset)")
    rp.add_argument("--tune-th0", type=_number, default=None, help="--th0 for the --tune-on recording")
    _add_layout_args(rp)
    rp.add_argument("--quiet", action="store_true", help="no progress output")


def _load_recording(args: argparse.Namespace, path: Path, purpose: str):  # type: ignore[no-untyped-def]
    from twinbench.data import recordings as data

    return data.require_samples(data.load(path, args.layout, args.box_columns, args.room_column), purpose)


def cmd_data_fetch(args: argparse.Namespace) -> int:
    from twinbench.data import fetch
    from twinbench.core import paths

    dest = args.dest if args.dest is not None else paths.default_fetch_dir()
    got = fetch.fetch(args.name, dest, args.base_url or fetch.BASE_URL, args.timeout)
    verb = "downloaded" if got.downloaded else "already present"
    print(f"{got.name}: {verb}, {got.size_bytes} bytes, sha256 {got.sha256}: {got.path}")
    return 0


def cmd_data_list(args: argparse.Namespace) -> int:
    from twinbench.data import recordings as data
    from twinbench.data import fetch
    from twinbench.core import paths

    where = (("--dir", args.dir),) if args.dir is not None else paths.data_search_dirs()
    print("copies are looked for in (first match wins):")
    for what, folder in where:
        print(f"  {what:<16} {folder}{'' if folder.is_dir() else '  (no such folder)'}")
    known = sorted(data.RECORDINGS.values(), key=lambda r: (r.folder, r.file))  # the order of UPSTREAM.sha256
    print(f"recordings (upstream commit {fetch.COMMIT}; {len(known)} files, "
          f"{sum(r.upstream_only for r in known)} upstream only):")
    width = max(len(r.name) for r in known)
    for r in known:
        state = "absent" + (", upstream only: 'twinbench data fetch' needs the network" if r.upstream_only else "")
        for what, folder in where:
            path = data.known_path(r.name, folder)
            if path.is_file():
                ok = fetch.sha256_file(path) == r.sha256
                state = f"present ({what}){'' if ok else ', HASH DIFFERS'}"
                break
        print(f"  {r.name:<{width}} {r.size_bytes:>7} B  sha256 {r.sha256}  {r.folder}/{r.file}  [{state}]  "
              f"{r.kind}: {r.describe_layout()}{f'; events {r.events}' if r.events else ''}  {r.what}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from twinbench.studies import calibration
    from twinbench.data import recordings as data
    from twinbench.system import plants
    from twinbench.studies import replay
    from twinbench.output import results

    if args.out is not None:
        results.new_file(args.out, "--out")
    rec = _load_recording(args, args.data, "calibrate the model")
    start = replay.resolve_preset(args.start)
    checks = []
    for spec in args.check:
        parts = spec.split(",")
        if len(parts) > 2:
            raise TwinbenchError(f"--check {spec!r}: expected DATA.csv or DATA.csv,EVENTS.csv")
        other = data.load(parts[0])
        checks.append((other, data.load_events(parts[1], other).intervals if len(parts) == 2 else ()))
    cal = calibration.calibrate(rec, start.twin)
    print(calibration.table(cal))
    if checks:
        print(f"\nh-step-ahead prediction errors of the calibrated model (RMSE / mean, C; horizons {args.horizons} samples):")
        for other, windows in checks:
            pe = calibration.prediction_errors(other, cal.params, args.horizons, windows)
            cells = "  ".join(f"h={h}: {r:.3f} / {b:+.3f} (n={n})"
                              for h, r, b, n in zip(pe.horizon_steps, pe.rmse_c, pe.bias_c, pe.n_predictions))
            print(f"  {other.name}: {cells}")
    if args.out is not None:
        preset = calibration.calibrated_preset(cal, f"twinbench calibrate {args.data}")
        results.write_new_file(args.out, plants.dump_preset_file(preset), "--out")
        print(f"\npreset written to {args.out}")
    return 0


def cmd_replay(args: argparse.Namespace, argv: list[str]) -> int:
    import dataclasses

    from twinbench.data import recordings as data
    from twinbench.studies import replay
    from twinbench.output import results

    approaches = replay.parse_approaches(args.approaches)
    detector_names = replay.parse_detectors(args.detectors)
    rec = _load_recording(args, args.data, "replay it")
    events = data.load_events(args.events, rec) if args.events is not None else None
    preset = replay.resolve_preset(args.preset)
    config = replay.ReplayConfig(th0_c=args.th0)
    tune_rec = data.require_samples(data.load(args.tune_on), "tune on it") if args.tune_on is not None else None
    out = results.output_dir(args.out, "replay")
    progress = _progress(args.quiet)
    t0 = time.perf_counter()
    if tune_rec is not None:
        tune_preset = replay.resolve_preset(args.tune_preset) if args.tune_preset else preset
        if progress:
            progress(f"choosing thresholds on {tune_rec.name} ...")
        settings = replay.choose_settings(tune_rec, tune_preset, approaches, dataclasses.replace(config, th0_c=args.tune_th0),
                                          detector_names)
    else:
        settings = replay.default_settings(approaches, detector_names)
    if progress:
        progress(f"replaying {rec.name}: {len(settings)} approach x detector runs ...")
    signals = replay.replay(rec, preset, settings, config)
    _done(progress)
    summ = replay.write_folder(out, rec, preset, settings, signals, events, config, ["twinbench", *argv])
    print(replay.table(summ))
    print(f"\n{rec.name}: {rec.n_samples} samples, preset {preset.name}, "
          f"{time.perf_counter() - t0:.1f} s wall; results in {out}  (! = no clean threshold on the tuning run)")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
        if args.command == "reproduce" and args.study == "paper":
            return cmd_reproduce_paper(args, argv)
        if args.command == "reproduce" and args.study == "failure":
            return cmd_reproduce_failure(args, argv)
        if args.command == "reproduce" and args.study == "uncertainty":
            return cmd_reproduce_uncertainty(args, argv)
        if args.command == "reproduce" and args.study == "tradeoff":
            return cmd_reproduce_tradeoff(args, argv)
        if args.command == "run":
            return cmd_run(args, argv)
        if args.command == "compare":
            return cmd_compare(args)
        if args.command == "report":
            return cmd_report(args)
        if args.command == "data" and args.data_command == "fetch":
            return cmd_data_fetch(args)
        if args.command == "data" and args.data_command == "list":
            return cmd_data_list(args)
        if args.command == "calibrate":
            return cmd_calibrate(args)
        if args.command == "replay":
            return cmd_replay(args, argv)
        if args.command == "list":
            return cmd_list()
        raise TwinbenchError(f"unknown command {args.command!r}")
    except TwinbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `twinbench list | head`: the reader left; stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as exc:  # the machine, not the input: a full disk, a folder removed mid-run
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc} (nothing was left half-written)", file=sys.stderr)
        return 1
    except MemoryError:
        print("error: out of memory (use fewer runs or a shorter duration; nothing was written)", file=sys.stderr)
        return 1
