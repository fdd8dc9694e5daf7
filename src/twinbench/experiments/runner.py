"""``twinbench run``: execute an experiment file into a tidy results folder.

Every grid point × approach × detector ("none", then each listed detector on each approach that
has a model) is run on the same seeds. The folder holds:

* ``switch_errors.csv``: ``approach,run,switch,time_s,perceived,actual,error`` then ``detector``,
  ``actuator`` (the switching actuator's name; blank on the incubator's engines) and one column
  per swept key;
* ``uncertainty.csv``: ``approach,run,time_s,sigma_reading,sigma_model,sigma_fused`` (then the
  swept keys), for the detector-free runs;
* ``runs.csv``: one row per approach, detector and run: ``approach,detector,run,seed,
  mean_abs_switch_error_c,switches,syncs,coverage_2sigma,rmse_c,alarm_time_s,reliable_share,
  reliable_share_hidden``
  (+ swept keys) — what ``twinbench compare`` pairs on;
* ``detections.csv`` (with detectors): ``approach,detector,run,fault,fault_time_s,alarm_time_s,latency_s``
  (+ swept keys);
* ``trace_run0.csv``: every tick of run 0 (``approach,detector,time_s,true_t,perceived_t,
  perceived_sigma,command,reading``), for the flow-pipe figure;
* ``summary.json``: ``metrics`` → label → {value, ci95} (label = approach[/detector]), per point;
* ``manifest.json``: the resolved experiment, versions, seed entropy, platform.
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinbench.analysis import alarms, metrics
from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness
from twinbench.engines.harness import Trace
from twinbench.experiments.backends import Backend, InProcess, configs, tasks_of
from twinbench.experiments.spec import Experiment, ModelSetup
from twinbench.output import results
from twinbench.output.results import RUNS_COLUMNS, per_run, runs_lines
from twinbench.studies.paper import bootstrap_rng
from twinbench.system.faults import first_fault_time

ProgressFn = Callable[[str], None]


@dataclass(frozen=True)
class Outcome:
    """One (point, approach, detector) run set."""

    point: tuple[tuple[str, float], ...]
    trace: Trace
    fault_time_s: float | None

    @property
    def label(self) -> str:
        return self.trace.approach if self.trace.detector == "none" else f"{self.trace.approach}/{self.trace.detector}"


def fingerprint(exps: list[Experiment], block_runs: int | None) -> str:
    """What a task store belongs to: the resolved experiment, the blocking and the package version."""
    from twinbench import __version__

    text = repr((exps, block_runs, __version__)).encode("utf-8")
    return hashlib.sha256(text).hexdigest()


def _load_store(store: Path, fp: str) -> dict[str, list[Trace]]:
    """Finished tasks of an interrupted run (empty when there is no store yet)."""
    marker = store / "fingerprint.txt"
    if not store.exists():
        return {}
    for leftover in store.glob(".*.tmp-*"):  # a write killed before its rename
        leftover.unlink(missing_ok=True)
    if not marker.exists() or marker.read_text(encoding="utf-8").strip() != fp:
        raise TwinbenchError(f"{store} holds tasks of a different experiment or version; delete it to start afresh")
    done = {}
    for f in sorted(store.glob("p*-b*.pkl")):
        try:
            with f.open("rb") as fh:
                done[f.stem] = pickle.load(fh)
        except (OSError, pickle.UnpicklingError, EOFError, ImportError, AttributeError) as exc:
            raise TwinbenchError(f"{f}: unreadable stored task ({exc}); delete {store} to start afresh") from None
    return done


def find_resumable(root: Path, name: str, fp: str) -> Path | None:
    """The results folder under ``root`` of an interrupted run of the same experiment (a task store
    ``.NAME-STAMP.tasks`` with fingerprint ``fp`` whose folder was never completed), newest first."""
    if not root.is_dir():
        return None
    for store in sorted(root.glob(f".{name}-*.tasks"), reverse=True):
        marker = store / "fingerprint.txt"
        target = root / store.name[1 : -len(".tasks")]
        if marker.is_file() and marker.read_text(encoding="utf-8").strip() == fp and not target.exists():
            return target
    return None


def _atomic_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def run_experiments(
    exps: list[Experiment],
    progress: ProgressFn | None = None,
    backend: Backend | None = None,
    block_runs: int | None = None,
    store: Path | None = None,
) -> list[Outcome]:
    """Run every point × approach × detector of ``exps`` (same seeds for all).

    The work is split into tasks (point × block of ``block_runs`` runs) run by ``backend``
    (in-process by default). With a ``store`` folder each finished task is saved there
    atomically as it completes, and a rerun after an interruption computes only what is missing;
    the assembled outcomes are the same whatever the backend, blocking or interruptions.
    """
    backend = InProcess() if backend is None else backend
    tasks = tasks_of(exps, block_runs)
    done: dict[str, list[Trace]] = {} if store is None else _load_store(store, fingerprint(exps, block_runs))
    todo = [t for t in tasks if t.key not in done]
    t0 = time.perf_counter()
    if progress is not None and len(done):
        progress(f"resuming: {len(done)} of {len(tasks)} tasks already done")
    for task, traces in backend.run(todo):
        done[task.key] = traces
        if store is not None and not store.exists():  # created with the first finished task
            store.mkdir(parents=True)
            _atomic_bytes(store / "fingerprint.txt", (fingerprint(exps, block_runs) + "\n").encode("utf-8"))
        if store is not None:
            _atomic_bytes(store / f"{task.key}.pkl", pickle.dumps(traces, protocol=pickle.HIGHEST_PROTOCOL))
        if progress is not None:
            progress(
                f"[{len(done)}/{len(tasks)} tasks] point {task.point_index}, runs {task.run_start}-"
                f"{task.run_stop - 1} ({backend.name})  {time.perf_counter() - t0:.0f} s"
            )
    out: list[Outcome] = []
    for p, e in enumerate(exps):
        blocks = sorted((t for t in tasks if t.point_index == p), key=lambda t: t.block_index)
        t_f = (
            e.scenario.first_fault_time() if isinstance(e.scenario, ModelSetup) else first_fault_time(e.scenario.faults)
        )
        for ci, _ in enumerate(configs(e)):
            out.append(Outcome(e.point, harness.concat([done[t.key][ci] for t in blocks]), t_f))
    return out


def _point_cols(point: tuple[tuple[str, float], ...]) -> str:
    return "".join(f",{v:g}" for _, v in point)


def _point_head(exps: list[Experiment]) -> str:
    return "".join(f",{k}" for k, _ in exps[0].point)


def write_results(
    out_dir: Path, exps: list[Experiment], outcomes: list[Outcome], command: list[str]
) -> dict[str, object]:
    """Write the results folder atomically; return the summary."""
    head_pt = _point_head(exps)
    sw = io.StringIO()
    sw.write(",".join(results.SWITCH_COLUMNS) + ",detector,actuator" + head_pt + "\n")
    unc = io.StringIO()
    unc.write(",".join(results.UNCERTAINTY_COLUMNS) + head_pt + "\n")
    runs_csv = io.StringIO()
    runs_csv.write(",".join(RUNS_COLUMNS) + head_pt + "\n")
    trace0 = io.StringIO()
    trace0.write(",".join(results.TRACE_COLUMNS) + head_pt + "\n")
    det_rows: list[tuple[Trace, float | None]] = []
    det_points: list[tuple[str, ...]] = []
    points: dict[tuple[tuple[str, float], ...], dict[str, object]] = {}
    seed = exps[0].seed
    for o in outcomes:
        tr, pc = o.trace, _point_cols(o.point)
        for line, actuator in results.switch_error_lines(tr):
            sw.write(f"{line},{tr.detector},{actuator}{pc}\n")
        if tr.detector == "none":
            for line in results.uncertainty_csv([tr]).splitlines()[1:]:
                unc.write(f"{line}{pc}\n")
            for line in results.trace_run_csv([tr], 0, header=False).splitlines():
                trace0.write(f"{line}{pc}\n")
        if tr.detector != "none" or o.fault_time_s is not None:
            det_rows.append((tr, o.fault_time_s))
            det_points.append(tuple(f"{v:g}" for _, v in o.point))
        exp = next(e for e in exps if e.point == o.point)
        pr = per_run(tr, exp.scenario.reliability_limit_c)
        for line in runs_lines(tr, seed, pr):
            runs_csv.write(f"{line}{pc}\n")
        block = points.setdefault(o.point, {"point": dict(o.point), "metrics": {}})
        s = metrics.approach_summary(tr, bootstrap_rng(seed))
        rmse_mean, rmse_lo, rmse_hi = metrics.bootstrap_mean_ci(pr["rmse_c"], np.arange(tr.n_runs), bootstrap_rng(seed))
        s["rmse_c"] = {"value": rmse_mean, "ci95": [rmse_lo, rmse_hi]}
        if tr.detector != "none":
            s["detection"] = (
                alarms.detection_summary_at(tr, o.fault_time_s, 300.0, None)
                if isinstance(exp.scenario, ModelSetup)
                else alarms.detection_summary(tr, exp.scenario, 300.0)
            )
        mt = block["metrics"]
        assert isinstance(mt, dict)
        for key, value in s.items():
            mt.setdefault(key, {})[o.label] = value
    summary: dict[str, object] = {"experiment": exps[0].name, "points": list(points.values())}
    if len(points) == 1:
        summary["metrics"] = next(iter(points.values()))["metrics"]
    with results.atomic_dir(out_dir) as tmp:
        results.write_text(tmp, "switch_errors.csv", sw.getvalue())
        results.write_text(tmp, "uncertainty.csv", unc.getvalue())
        results.write_text(tmp, "runs.csv", runs_csv.getvalue())
        results.write_text(tmp, "trace_run0.csv", trace0.getvalue())
        if det_rows:
            keys = tuple(k for k, _ in exps[0].point)
            results.write_text(tmp, "detections.csv", alarms.detections_csv(det_rows, keys, det_points))
        results.write_text(tmp, "summary.json", results.dumps(summary))
        results.write_manifest(tmp, exps, seed, command)
    return summary


def table(summary: dict[str, object]) -> str:
    """A compact printed table: mean |switch error| with CI, coverage, syncs per label and point."""
    lines = []
    for block in summary["points"]:  # type: ignore[union-attr]
        pt = block["point"]
        if pt:
            lines.append("point: " + ", ".join(f"{k}={v:g}" for k, v in pt.items()))
        m = block["metrics"]
        head = f"{'label':<24} {'mean|err|':>9} {'95% CI':>19} {'rmse':>7} {'cov2s':>6} {'syncs/run':>9}"
        lines += [head, "-" * len(head)]
        for label, v in m["mean_abs_switch_error_c"].items():
            cov = m["coverage_2sigma"][label] if "coverage_2sigma" in m else None
            lines.append(
                f"{label:<24} {v['value']:9.4f} [{v['ci95'][0]:8.4f},{v['ci95'][1]:8.4f}] "
                f"{m['rmse_c'][label]['value']:7.4f} {'-' if cov is None else f'{cov:.3f}':>6} "
                f"{m['syncs_per_run'][label]:9.2f}"
            )
        lines.append("")
    return "\n".join(lines)
