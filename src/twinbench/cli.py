"""The ``twinbench`` command line: thin — parse, call, print. Bad input: one line, exit 2."""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

from twinbench import __version__
from twinbench.core import registry
from twinbench.core.errors import TwinbenchError
from twinbench.output import progress as console
from twinbench.studies import base as studies_base


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), no usage dump."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise TwinbenchError(f"{self.prog}: {message}")


_whole = studies_base.whole
_count = studies_base.count
_runs = studies_base.runs
_seed = studies_base.seed
_positive = studies_base.positive
_Progress = console.Progress
_progress = console.progress
_done = console.done


def build_parser(
    extra_studies: tuple[str, ...] = (), study_plugins: bool = True, only_study: str | None = None
) -> argparse.ArgumentParser:
    """The argument parser of every command (``reproduce``'s subcommands: the study registry).

    ``extra_studies``: ``"package.module:factory"`` strings added as ``reproduce`` subcommands;
    ``study_plugins``: False leaves the ``twinbench.studies`` entry points unscanned and unimported
    (:func:`main` for every command but ``reproduce``); ``only_study``: the built-in study being
    run (:func:`main`), the only one whose module is imported.
    """
    parser = _Parser(
        prog="twinbench",
        description="Benchmarks of digital-twin uncertainty mitigation (MDTS) against its baselines.",
    )
    parser.add_argument("--version", action="version", version=f"twinbench {__version__}")
    parser.add_argument(
        "--debug",
        action="store_true",
        help="on an error, print the full traceback (a plug-in's own stack included) before the one-line message",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_reproduce(sub, extra_studies, study_plugins, only_study)
    _add_run_commands(sub)
    _add_data_commands(sub)
    _add_tune(sub, only_study is not None)
    sub.add_parser(
        "list",
        help="list presets, approaches, detectors, faults, metrics and studies",
        description="List presets, approaches, detectors, faults, metrics and studies, one line each.",
    )
    return parser


def _add_tune(sub, listed_only: bool) -> None:  # type: ignore[no-untyped-def]
    """``tune``: the baselines' noise and the detectors' thresholds on training seeds (studies/tune.py);
    ``listed_only`` (another command, ``reproduce NAME``, is run): listed, its module not imported."""
    help_ = "tune the Kalman baselines' noise and the detectors' thresholds on training seeds"
    if listed_only:
        sub.add_parser("tune", help=help_, add_help=False)
        return
    from twinbench.studies import tune

    p = sub.add_parser(
        "tune",
        help=help_,
        description=tune.DESCRIPTION,
    )
    tune.add_arguments(p)


def _broken_study(exc: TwinbenchError) -> Callable[[argparse.Namespace, list[str]], int]:
    """The run of a study plug-in that failed to load: its one-line error, when (only) it is asked for."""

    def run(args: argparse.Namespace, argv: list[str]) -> int:
        raise exc

    return run


def _add_reproduce(sub, extra_studies: tuple[str, ...], plugins: bool, only: str | None) -> None:  # type: ignore[no-untyped-def]
    """``reproduce NAME`` for every study of :data:`twinbench.studies.base.REGISTRY` (built-ins, the
    ``twinbench.studies`` entry points) and ``extra_studies``. A plug-in that fails to load (or a
    broken entry-point scan) fails only ``reproduce``, with its one-line error. ``only``: the
    built-in study the command line asks for; the other built-ins are then listed without being
    imported."""
    rep = sub.add_parser(
        "reproduce", help="reproduce a study of the paper", description="Reproduce a study of the paper."
    )
    rep_sub = rep.add_subparsers(dest="study", required=True, parser_class=_Parser)
    reg = studies_base.REGISTRY
    try:
        found = reg.plugins().values() if plugins else ()
        entries = [*reg.builtins().values(), *found, *(reg.entry(x) for x in extra_studies)]
    except TwinbenchError as exc:  # a clash or a bad name among the entry points: reported by `reproduce`
        rep.set_defaults(study_error=exc)
        entries = list(reg.builtins().values())
    for entry in entries:
        if only is not None and entry.name != only and entry.builtin:
            # another built-in than the one asked for: listed, not imported (start-up time)
            rep_sub.add_parser(entry.name, help=entry.description, add_help=False)
            continue
        try:
            study = entry.load()
        except TwinbenchError as exc:
            if entry.builtin:
                raise
            p = rep_sub.add_parser(entry.name, help=f"(plug-in that does not load: {exc})", add_help=False)
            p.add_argument("rest", nargs=argparse.REMAINDER)
            p.set_defaults(run_study=_broken_study(exc))
            continue
        p = rep_sub.add_parser(entry.name, help=study.help, description=study.description)
        study.add_arguments(p)
        p.set_defaults(run_study=study.run)


def _add_run_commands(sub) -> None:  # type: ignore[no-untyped-def]
    """The experiment-file subcommands: run, compare, report."""
    runp = sub.add_parser(
        "run",
        help="run an experiment file (TOML)",
        description=(
            "Run an experiment file: every grid point x approach x detector on the same seeds. Writes "
            "switch_errors.csv, uncertainty.csv, runs.csv, trace_run0.csv, detections.csv (with "
            "detectors or faults), summary.json and manifest.json to --out. The plant is the incubator "
            "([plant] preset = NAME) or a plant model ([plant] model = water-tank, three-tank, a plug-in). "
            "Examples: benchmarks/experiments/*.toml."
        ),
    )
    runp.add_argument("experiment", type=Path, help="the experiment file (TOML)")
    runp.add_argument("--runs", type=_runs, default=None, help="override the file's runs")
    runp.add_argument("--seed", type=_seed, default=None, help="override the file's seed")
    runp.add_argument(
        "--fuse-when",
        choices=("always", "consistent"),
        default=None,
        help="override the file's [mdts] fuse_when: MDTS fuses every reading (always, the authors' code) "
        "or only consistent pairs (consistent, the paper's text)",
    )
    studies_base.add_out(runp)
    studies_base.add_quiet(runp)
    runp.add_argument(
        "--workers", type=_count("--workers"), default=None, help="run tasks in a local pool of N processes"
    )
    runp.add_argument("--scheduler", default=None, help="run tasks on a dask.distributed scheduler (tcp://HOST:PORT)")
    runp.add_argument(
        "--scheduler-timeout",
        type=_number,
        default=None,
        help="seconds to wait for the scheduler to answer and for its first worker (default 20)",
    )
    runp.add_argument(
        "--task-runs",
        type=_count("--task-runs"),
        default=None,
        help="runs per task (default: all runs of a point in-process, 25 with --workers/--scheduler)",
    )

    cmp_ = sub.add_parser(
        "compare",
        help="compare results folders: means, bootstrap CIs, paired differences",
        description=(
            "Compare the runs.csv of one or more 'twinbench run' folders (or the detections.csv of "
            "'reproduce failure' folders, the realdata.csv of 'reproduce realdata' folders, the metrics.csv "
            "of 'replay' folders): for each metric and label (approach[/detector]), the mean over "
            "runs (recordings) with a 95% bootstrap CI, and the paired difference against --reference on "
            "common seeds and runs (the same recordings)."
        ),
    )
    cmp_.add_argument("folders", type=Path, nargs="+", help="results folders")
    cmp_.add_argument("--reference", default=None, help="reference label (default: the first); e.g. MDTS or DIR:MDTS")
    cmp_.add_argument("--json", type=Path, default=None, help="also write the comparison as JSON here")
    cmp_.add_argument(
        "--labels",
        type=_names,
        default=None,
        help="comma-separated labels to show, in this order (default: every label; e.g. MDTS,KF)",
    )
    cmp_.add_argument(
        "--metrics",
        type=_names,
        default=None,
        help="comma-separated metrics to show, in this order (default: all: "
        "mean_abs_switch_error_c,rmse_c,coverage_2sigma,syncs,alarm_time_s,reliable_share,reliable_share_hidden; "
        "a failure folder's: latency_s,alarm_time_s; a realdata or replay folder's: "
        "mean_latency_s,false_alarms_per_h,resets_per_h)",
    )
    cmp_.add_argument(
        "--format",
        default="text",
        choices=("text", "markdown", "latex", "csv", "json"),
        help="what to print: text (default), markdown, latex (booktabs), csv or json",
    )

    rpt = sub.add_parser(
        "report",
        help="figures and a Markdown report of a results folder",
        description=(
            "Write figures/ and report.md into a results folder of any kind (run, reproduce paper, failure, "
            "uncertainty, tradeoff, plants and each plant's folder, realdata, replay): its tables with every "
            "column explained, and its figures."
        ),
    )
    rpt.add_argument("folder", type=Path, help="a results folder")
    studies_base.add_style(rpt)
    rpt.add_argument(
        "--approaches",
        type=_names,
        default=None,
        help="comma-separated approaches the redrawn figures draw (default: every one in the folder; a study "
        "folder whose figures report does not redraw — failure, replay, realdata, plants — refuses it)",
    )


def cmd_run(args: argparse.Namespace, argv: list[str]) -> int:
    from twinbench.core import limits
    from twinbench.experiments import backends, runner
    from twinbench.experiments import spec as experiments
    from twinbench.output import results

    if args.workers is not None and args.scheduler is not None:
        raise TwinbenchError("--workers and --scheduler exclude each other")
    if args.scheduler_timeout is not None and args.scheduler is None:
        raise TwinbenchError("--scheduler-timeout needs --scheduler")
    dask = (
        backends.Dask(
            args.scheduler,
            timeout_s=backends.SCHEDULER_TIMEOUT_S if args.scheduler_timeout is None else args.scheduler_timeout,
        )
        if args.scheduler is not None
        else None
    )  # the address checked before anything is read or computed
    exps = experiments.with_overrides(experiments.load(args.experiment), args.runs, args.seed, args.fuse_when)
    block = (
        args.task_runs
        if args.task_runs is not None
        else (None if args.workers is None and args.scheduler is None else 25)
    )
    fp = runner.fingerprint(exps, block)
    resumed = runner.find_resumable(Path("results"), exps[0].name, fp) if args.out is None else None
    out = results.output_dir(args.out if resumed is None else resumed, exps[0].name)
    limits.check(
        limits.Work(
            str(args.experiment),
            sum(e.runs for e in exps),
            max(e.scenario.n_ticks for e in exps),
            max(len(backends.configs(e)) for e in exps),
            max(e.scenario.n_steps for e in exps),
        )
    )
    backend: backends.Backend = backends.InProcess()
    if args.workers is not None:
        backend = backends.ProcessPool(args.workers)
    elif dask is not None:
        backend = dask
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
    print(
        f"{exps[0].name}: {len(exps)} point(s), {exps[0].runs} runs, seed {exps[0].seed}, "
        f"{time.perf_counter() - t0:.1f} s wall; results in {out}"
    )
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from twinbench.analysis import compare
    from twinbench.output import results

    if args.json is not None:
        results.new_file(args.json, "--json")
    quantity = compare.quantity_of(list(args.folders))
    result = compare.compare(list(args.folders), args.reference, labels=args.labels, metrics=args.metrics)
    for warning in compare.pairing_warnings(list(args.folders)):
        print(f"warning: {warning}", file=sys.stderr)
    print(compare.render(result, args.format, quantity))
    if args.json is not None:
        results.write_new_file(args.json, results.dumps(result), "--json")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from twinbench.output import report

    path = report.build(args.folder, args.style, None if args.approaches is None else tuple(args.approaches))
    print(f"wrote {path} and {path.parent / 'figures'}")
    return 0


def _listed(entry: object, width: int) -> str:
    """One line of ``twinbench list``: name, description, and the origin of a plug-in."""
    from twinbench.core.registry import Entry

    assert isinstance(entry, Entry)
    mark = "" if entry.builtin else f"  [plug-in: {entry.origin}]"
    return f"  {entry.name:<{width}} {entry.description}{mark}"


def cmd_list() -> int:
    from twinbench.detectors import base as detectors
    from twinbench.estimators import approaches
    from twinbench.system import plants
    from twinbench.system.faults import FAULT_DESCRIPTIONS
    from twinbench.system.model import PlantModel

    entries = plants.REGISTRY.entries()
    approach_entries = approaches.REGISTRY.entries()
    width = max(16, *(len(e.name) for e in [*entries, *approach_entries]))  # one column for the three
    print("presets:")
    for e in entries:
        if e.name in plants.PRESETS or (not e.builtin and isinstance(e.load(), plants.PlantPreset)):
            print(_listed(e, width))
    print("plants:")
    print(
        f"  {'incubator':<{width}} the heated incubator of the paper (two-state Newton cooling, bang-bang heater); "
        "presets above"
    )
    for e in entries:
        if e.name not in plants.PRESETS and (e.builtin or not isinstance(e.load(), plants.PlantPreset)):
            print(_listed(e, width))
            model = e.load()  # a PlantModel: its own faults ([[faults]] kind = NAME on this plant)
            for f in model.faults if isinstance(model, PlantModel) else ():
                print(f"  {'':<{width}}   fault {f.name}: {f.description}")
    print("approaches:")
    for e in approach_entries:
        print(_listed(e, width))
    print("detectors:")
    for e in detectors.REGISTRY.entries():
        print(_listed(e, 20))
    print("faults (the incubator's; sensor_bias and stuck_sensor on every plant; a plant model's own: above):")
    for name, text in FAULT_DESCRIPTIONS.items():
        print(f"  {name:<18} {text}")
    print("metrics:")
    for name, text in METRIC_DESCRIPTIONS.items():
        print(f"  {name:<24} {text}")
    print("studies (twinbench reproduce NAME):")
    for e in studies_base.REGISTRY.entries():  # a plug-in's line: its Study's one-line help
        print(_listed(e if e.builtin else dataclasses.replace(e, description=e.load().help), 16))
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


def _names(text: str) -> list[str]:
    """A comma-separated list of names (``compare --labels``, ``--metrics``)."""
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return names


def _columns(text: str) -> tuple[str, ...]:
    cols = tuple(c.strip() for c in text.split(",") if c.strip())
    if not cols:
        raise argparse.ArgumentTypeError(f"expected comma-separated column names, got {text!r}")
    twice = sorted({c for i, c in enumerate(cols) if c in cols[:i]})
    if twice:
        raise argparse.ArgumentTypeError(f"column {twice[0]} listed twice in {text!r}")
    return cols


def _horizons(text: str) -> tuple[int, ...]:
    try:
        hs = tuple(int(h) for h in text.split(",") if h.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"horizons must be whole numbers >= 1, got {text!r}") from None
    if not hs or min(hs) < 1:
        raise argparse.ArgumentTypeError(f"horizons must be whole numbers >= 1, got {text!r}")
    if len(set(hs)) != len(hs):
        raise argparse.ArgumentTypeError(f"a horizon is listed twice in {text!r}")
    return hs


def _number(text: str) -> float:
    return studies_base.number(text, "a number", math.isfinite, "a finite number")


def _add_layout_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--layout",
        default="auto",
        help="column layout: auto (known file names, else room = the steadiest of t1..t3), "
        "lid2021 (box t2,t3; room t1; ns), cal2023 (box t1,t2; room t3; ns), y2020 (box t2,t3; room t1; s), "
        "uniform2020 (box t1,t2,t3; no room sensor; s)",
    )
    p.add_argument("--box-columns", type=_columns, default=None, help="override: comma-separated box sensor columns")
    p.add_argument("--room-column", default=None, help="override: the room sensor column")


def _add_data_commands(sub) -> None:  # type: ignore[no-untyped-def]
    """The real-data subcommands: data fetch/list, calibrate, replay."""
    _add_data_command(sub)
    _add_calibrate_command(sub)
    _add_replay_command(sub)


def _add_data_command(sub) -> None:  # type: ignore[no-untyped-def]
    """``data fetch`` and ``data list``."""
    dat = sub.add_parser(
        "data",
        help="recorded runs of the real incubator: list, fetch",
        description="Recorded runs of the real incubator (INTO-CPS-Association/example_digital-twin_incubator).",
    )
    dat_sub = dat.add_subparsers(dest="data_command", required=True, parser_class=_Parser)
    fetch = dat_sub.add_parser(
        "fetch",
        help="download a recording (hash-pinned) from the upstream repository",
        description=(
            "Download the named recording from INTO-CPS-Association/example_digital-twin_incubator at "
            "commit 2f08c4f6916258582715e6fc705b4c315d55baaa into DEST/<folder>/<file>, check its pinned "
            "SHA-256 and move it into place atomically; on a mismatch nothing is written. A file already "
            "there with the right hash is kept. Names: see 'twinbench data list'."
        ),
    )
    fetch.add_argument("name", help="recording name (see 'twinbench data list')")
    fetch.add_argument(
        "--dest",
        type=Path,
        default=None,
        help="destination folder (default: $TWINBENCH_DATA if set, else the per-user data folder; "
        "'twinbench data list' shows it)",
    )
    fetch.add_argument(
        "--base-url", default=None, help="download from BASE/<folder>/<file> instead of GitHub (a mirror)"
    )
    fetch.add_argument("--timeout", type=_positive, default=30.0, help="network timeout in seconds (default 30)")
    lst = dat_sub.add_parser(
        "list",
        help="known recordings with sizes and SHA-256",
        description="List every upstream recording: name, size, SHA-256, upstream path, whether a copy "
        "is present, kind and layout (box/room sensor columns, time unit), its events file.",
    )
    lst.add_argument(
        "--dir",
        type=Path,
        default=None,
        help="look for copies only here (default: $TWINBENCH_DATA, the source checkout's "
        "../shared/data/incubator, the per-user data folder, in that order)",
    )


def _add_calibrate_command(sub) -> None:  # type: ignore[no-untyped-def]
    """``calibrate``: fit the incubator's model to a recording."""
    cal = sub.add_parser(
        "calibrate",
        help="fit the two-state model to a recording; print parameters +- sigma; write a preset",
        description=(
            "Fit C_air, G_box, C_heater, G_heater (and the unknown initial heater temperature) of the "
            "two-state model by least squares on the open-loop prediction of the box temperature, driven "
            "by the recorded heater command and room temperature (exact ZOH over the actual sample "
            "intervals). P_on = V*I is fixed at the start preset's (the overall scale of C, G and P is not "
            "identifiable). Prints each parameter +- its standard uncertainty (s^2 (J^T J)^-1) and the "
            "correlations; --out writes a preset TOML (twin = truth = fitted, twin_sigma = fitted sigmas). "
            "--method kalman fits parameters and noise together by maximum likelihood of the model's Kalman "
            "filter within physical bounds (the 2020 recordings: see the preset incubator-2020-calibrated)."
        ),
    )
    cal.add_argument(
        "data",
        type=Path,
        metavar="DATA.csv",
        nargs="+",
        help="recording CSV; several: one joint fit (one parameter set, a Th(0) per recording)",
    )
    cal.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="PRESET.toml",
        help="write the calibrated preset here (TOML; must not exist): parameters, their sigmas and "
        "correlations, and the process noise (maximum likelihood of the model's Kalman filter)",
    )
    cal.add_argument(
        "--noise",
        action="store_true",
        help="also estimate and print the process noise (implied by --out, --check and several DATA)",
    )
    cal.add_argument(
        "--method",
        choices=("least-squares", "kalman"),
        default="least-squares",
        help="least-squares (default): open-loop least squares, then the noise by maximum likelihood; "
        "kalman: parameters and noise together by maximum likelihood of the model's Kalman filter "
        "(one-step prediction errors), within physical bounds, Th(0) estimated by the filter: "
        "well-posed on the 2020 recordings, where the open-loop fit degenerates (default start "
        "incubator-2021 for this method)",
    )
    cal.add_argument(
        "--start",
        default=None,
        help="start values and V, I: incubator, incubator-2021, paper or a .toml (default incubator; "
        "incubator-2021 with --method kalman)",
    )
    cal.add_argument(
        "--check",
        action="append",
        default=[],
        metavar="DATA.csv[,EVENTS.csv]",
        help="also report h-step-ahead prediction errors on this recording (lid-open windows of "
        "EVENTS.csv left out; layout auto), and the +-2 sigma coverage of the twin's and the "
        "Kalman filter's h-step predictions; repeatable",
    )
    cal.add_argument(
        "--compare",
        action="append",
        default=[],
        metavar="PRESET",
        help="with --check: also the h-step-ahead prediction errors of this preset's model on each checked "
        "recording (which hardware a recording needs); repeatable",
    )
    cal.add_argument(
        "--horizons", type=_horizons, default=(1, 100), help="prediction horizons in samples (default 1,100)"
    )
    _add_layout_args(cal)


REPLAY_APPROACHES = "UADT,MDTS,MDTS-R,KF,UKF"
"""``replay --approaches``'s default: :data:`twinbench.studies.replay.APPROACHES` (a test keeps them equal)."""


def _add_replay_command(sub) -> None:  # type: ignore[no-untyped-def]
    """``replay``: a recording open loop with every approach and detector."""
    rp = sub.add_parser(
        "replay",
        help="replay a recording open loop: UADT, MDTS, MDTS-R, KF, UKF with every detector",
        description=(
            "Replay a recording open loop (the recorded heater command is the input): UADT, MDTS and MDTS-R "
            "in the paper's semantics and the KF/UKF baselines follow the readings; every detector watches each "
            "approach. An alarm re-synchronises the approach with the reading and re-arms the detector. "
            "Writes alarms.csv (approach,detector,time_s), summary.json (with --events: latency per lid "
            "opening and false alarms outside [open, close + 60 s]), metrics.csv (per approach and detector: "
            "syncs per hour, lid and object windows detected with mean latency, false alarms per hour outside "
            "every window), window_latency.csv (with --events: one row per window), replay.png/svg and "
            "manifest.json to --out."
        ),
    )
    rp.add_argument("data", type=Path, metavar="DATA.csv", help="recording CSV")
    rp.add_argument(
        "--events",
        type=Path,
        default=None,
        metavar="EVENTS.csv",
        help="events.csv with the lid openings (time in ns, event)",
    )
    rp.add_argument(
        "--preset",
        default="incubator",
        help="plant preset: incubator (the 2023 hardware), incubator-2021 (the 2020-2021 hardware), "
        "incubator-2020-calibrated (the 2020-2021 hardware with its covariance and process noise), paper, "
        "a plug-in's name, 'module:factory' or a .toml (default incubator)",
    )
    studies_base.add_out(rp)
    rp.add_argument(
        "--approaches",
        default=REPLAY_APPROACHES,
        help=f"comma-separated (default {REPLAY_APPROACHES}: MDTS-R is MDTS with a reliability limit on the "
        "heater's sigma as well; also UADT-L, MDTS-L (linear twin), VKF, IKF, PKF (event-triggered KFs)); also "
        "plug-in estimators or 'package.module:factory'",
    )
    rp.add_argument(
        "--heater-limit",
        type=_number,
        default=None,
        help="MDTS-R's reliability limit on the twin heater temperature's sigma, C (default 1)",
    )
    rp.add_argument(
        "--detectors",
        default=None,
        help="comma-separated detectors (default: every built-in); also plug-ins or 'package.module:factory' "
        "(plug-ins run on KF, UKF and plug-in estimators)",
    )
    rp.add_argument(
        "--th0",
        type=_number,
        default=None,
        help="heater temperature at the first sample, C (default: the first reading)",
    )
    rp.add_argument(
        "--tune-on",
        type=Path,
        default=None,
        metavar="CAL.csv",
        help="choose each detector's threshold as the most sensitive one with no alarm on this lid-closed "
        "recording (layout auto; default: the detectors' defaults)",
    )
    rp.add_argument("--tune-preset", default=None, help="preset for --tune-on (default: --preset)")
    rp.add_argument("--tune-th0", type=_number, default=None, help="--th0 for the --tune-on recording")
    _add_layout_args(rp)
    rp.add_argument(
        "--per-event",
        action="store_true",
        help="also print the per-event table of metrics.csv: syncs per hour, lid and object windows "
        "detected and mean latency, false alarms per hour outside every window",
    )
    studies_base.add_style(rp)
    studies_base.add_no_figures(rp)
    studies_base.add_quiet(rp)


def _load_recording(args: argparse.Namespace, path: Path, purpose: str):  # type: ignore[no-untyped-def]
    from twinbench.data import recordings as data

    return data.require_samples(data.load(path, args.layout, args.box_columns, args.room_column), purpose)


def cmd_data_fetch(args: argparse.Namespace) -> int:
    from twinbench.core import paths
    from twinbench.data import fetch

    dest = args.dest if args.dest is not None else paths.default_fetch_dir()
    got = fetch.fetch(args.name, dest, args.base_url or fetch.BASE_URL, args.timeout)
    verb = "downloaded" if got.downloaded else "already present"
    print(f"{got.name}: {verb}, {got.size_bytes} bytes, sha256 {got.sha256}: {got.path}")
    return 0


def cmd_data_list(args: argparse.Namespace) -> int:
    from twinbench.core import paths
    from twinbench.data import fetch
    from twinbench.data import recordings as data

    where = (("--dir", args.dir),) if args.dir is not None else paths.data_search_dirs()
    print("copies are looked for in (first match wins):")
    for what, folder in where:
        print(f"  {what:<16} {folder}{'' if folder.is_dir() else '  (no such folder)'}")
    known = sorted(data.RECORDINGS.values(), key=lambda r: (r.folder, r.file))  # the order of UPSTREAM.sha256
    print(
        f"recordings (upstream commit {fetch.COMMIT}; {len(known)} files, "
        f"{sum(r.upstream_only for r in known)} upstream only):"
    )
    width = max(len(r.name) for r in known)
    for r in known:
        state = "absent" + (", upstream only: 'twinbench data fetch' needs the network" if r.upstream_only else "")
        for what, folder in where:
            path = data.known_path(r.name, folder)
            if path.is_file():
                ok = fetch.sha256_file(path) == r.sha256
                state = f"present ({what}){'' if ok else ', HASH DIFFERS'}"
                break
        print(
            f"  {r.name:<{width}} {r.size_bytes:>7} B  sha256 {r.sha256}  {r.folder}/{r.file}  [{state}]  "
            f"{r.kind}: {r.describe_layout()}{f'; events {r.events}' if r.events else ''}  {r.what}"
        )
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from twinbench.data import recordings as data
    from twinbench.output import results
    from twinbench.studies import calibration, replay
    from twinbench.system import plants

    if args.out is not None:
        results.new_file(args.out, "--out")
    recs = [_load_recording(args, path, "calibrate the model") for path in args.data]
    rec = recs[0]
    start = replay.resolve_preset(
        args.start if args.start is not None else ("incubator-2021" if args.method == "kalman" else "incubator")
    )
    checks = []
    for spec in args.check:
        parts = spec.split(",")
        if len(parts) > 2:
            raise TwinbenchError(f"--check {spec!r}: expected DATA.csv or DATA.csv,EVENTS.csv")
        other = data.load(parts[0])
        checks.append((other, data.load_events(parts[1], other).intervals if len(parts) == 2 else ()))
    if args.compare and not checks:
        raise TwinbenchError("--compare: needs --check (the recordings to compare the presets on)")
    compared = [(name, replay.resolve_preset(name).twin) for name in args.compare]
    noise = None
    if args.method == "kalman":
        joint, noise = calibration.calibrate_ml(tuple(recs), start.twin)
        print(calibration.joint_table(joint, noise, method="kalman"))
    elif len(recs) == 1:
        cal = calibration.calibrate(rec, start.twin)
        print(calibration.table(cal))
        joint = calibration.joint_from_single(cal)
    else:
        joint = calibration.calibrate_joint(tuple(recs), start.twin)
    if args.method != "kalman" and (args.noise or args.out is not None or checks or len(recs) > 1):
        noise = calibration.process_noise(tuple(recs), joint.params, joint.th0_c)
        print(("\n" if len(recs) == 1 else "") + calibration.joint_table(joint, noise))
    if checks:
        print(
            f"\nh-step-ahead prediction errors of the calibrated model (RMSE / mean, C; horizons {args.horizons} samples):"
        )
        for other, windows in checks:
            for label, params in (("", joint.params), *((f" [{n}]", p) for n, p in compared)):
                pe = calibration.prediction_errors(other, params, args.horizons, windows)
                cells = "  ".join(
                    f"h={h}: {r:.3f} / {b:+.3f} (n={n})"
                    for h, r, b, n in zip(pe.horizon_steps, pe.rmse_c, pe.bias_c, pe.n_predictions)
                )
                print(f"  {other.name}{label}: {cells}")
        assert noise is not None
        print(
            f"\n+-2 sigma coverage of h-step-ahead predictions (twin: parameter covariance + process noise; "
            f"KF: process noise only; horizons {args.horizons} samples):"
        )
        for other, windows in checks:
            cv = calibration.coverage(other, joint.params, calibration.param_cov4(joint), noise, args.horizons, windows)
            cells = "  ".join(
                f"h={h}: twin {a:.3f} KF {b:.3f} (n={n})" for h, a, b, n in zip(cv.horizon_steps, cv.twin, cv.kf, cv.n)
            )
            print(f"  {other.name}: {cells}")
    if args.out is not None:
        assert noise is not None
        how = " --method kalman" if args.method == "kalman" else ""
        preset = calibration.joint_preset(
            joint, noise, "twinbench calibrate" + how + " " + " ".join(str(p) for p in args.data)
        )
        results.write_new_file(args.out, plants.dump_preset_file(preset), "--out")
        print(f"\npreset written to {args.out}")
    return 0


def cmd_replay(args: argparse.Namespace, argv: list[str]) -> int:
    import dataclasses

    from twinbench.data import recordings as data
    from twinbench.output import results
    from twinbench.studies import replay

    approaches = replay.parse_approaches(args.approaches)
    detector_names = replay.parse_detectors(args.detectors)
    rec = _load_recording(args, args.data, "replay it")
    events = data.load_events(args.events, rec) if args.events is not None else None
    preset = replay.resolve_preset(args.preset)
    config = replay.ReplayConfig(th0_c=args.th0)
    if args.heater_limit is not None:
        config = dataclasses.replace(config, heater_reliability_limit_c=args.heater_limit)
    tune_rec = data.require_samples(data.load(args.tune_on), "tune on it") if args.tune_on is not None else None
    out = results.output_dir(args.out, "replay")
    progress = _progress(args.quiet)
    t0 = time.perf_counter()
    if tune_rec is not None:
        tune_preset = replay.resolve_preset(args.tune_preset) if args.tune_preset else preset
        if progress:
            progress(f"choosing thresholds on {tune_rec.name} ...")
        settings = replay.choose_settings(
            tune_rec, tune_preset, approaches, dataclasses.replace(config, th0_c=args.tune_th0), detector_names
        )
    else:
        settings = replay.default_settings(approaches, detector_names)
    if progress:
        progress(f"replaying {rec.name}: {len(settings)} approach x detector runs ...")
    caches = replay.model_caches(preset, approaches, config)
    signals = replay.replay(rec, preset, settings, config, caches)
    _done(progress)
    summ = replay.write_folder(
        out,
        rec,
        preset,
        settings,
        signals,
        events,
        config,
        ["twinbench", *argv],
        caches,
        studies_base.figure_style(args),
    )
    print(replay.table(summ))
    if args.per_event:
        print("\n" + replay.metrics_table(signals, settings, events))
    print(
        f"\n{rec.name}: {rec.n_samples} samples, preset {preset.name}, "
        f"{time.perf_counter() - t0:.1f} s wall; results in {out}  (! = no clean threshold on the tuning run)"
    )
    return 0


def _print_traceback(exc: BaseException) -> None:
    """``--debug``: the traceback of ``exc`` and of every exception it was raised from or while
    handling — also where a one-line error suppressed it (``raise ... from None``: a plug-in's own
    exception is the context of the :class:`TwinbenchError` that names it), innermost first."""
    import traceback

    chain: list[BaseException] = []
    cur: BaseException | None = exc
    while cur is not None and all(cur is not c for c in chain):
        chain.append(cur)
        cur = cur.__cause__ if cur.__cause__ is not None else cur.__context__
    for i, e in enumerate(reversed(chain)):
        if i:
            print("\nwhich led to:\n", file=sys.stderr)
        print("".join(traceback.format_exception(type(e), e, e.__traceback__, chain=False)), end="", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = False
    while argv[:1] == ["--debug"]:  # the global flag, before the command (build_parser lists it)
        debug = True
        argv.pop(0)
    try:
        reproducing = argv[:1] == ["reproduce"]
        extra = (argv[1],) if reproducing and len(argv) > 1 and registry.is_spec(argv[1]) else ()
        only = argv[1] if reproducing and len(argv) > 1 and argv[1] in studies_base.BUILT_IN_STUDIES else None
        args = build_parser(extra, reproducing, only).parse_args(argv)
        if args.command == "reproduce":
            if getattr(args, "study_error", None) is not None:
                raise args.study_error
            return args.run_study(args, argv)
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
        if args.command in ("calibrate", "replay"):
            from twinbench.core import blas

            with blas.threads(1):  # their BLAS calls are 2x2 and 4x4: threads only contend (core/blas.py)
                return cmd_calibrate(args) if args.command == "calibrate" else cmd_replay(args, argv)
        if args.command == "tune":
            from twinbench.studies import tune

            return tune.run_command(args, argv)
        if args.command == "list":
            return cmd_list()
        raise TwinbenchError(f"unknown command {args.command!r}")
    except TwinbenchError as exc:
        if debug:
            _print_traceback(exc)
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
        if debug:
            _print_traceback(exc)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc} (nothing was left half-written)", file=sys.stderr)
        return 1
    except MemoryError as exc:
        if debug:
            _print_traceback(exc)
        print("error: out of memory (use fewer runs or a shorter duration; nothing was written)", file=sys.stderr)
        return 1
    finally:
        from twinbench.core import writes

        writes.release_locks()  # the output locks of this command (core/writes.py)
