"""Results folders: tidy CSVs, ``summary.json`` and ``manifest.json``, written atomically.

A results folder is assembled in a hidden scratch sibling (:data:`twinbench.core.writes.SCRATCH`) and renamed into place
only when every file is written (:mod:`twinbench.core.writes`), so an interrupted run never leaves a
folder that looks complete.

Columns (contracts other tools read; extend, never rename):

* ``switch_errors.csv``: ``approach,run,switch,time_s,perceived,actual,error,actuator`` (the
  switching actuator's name: the plant model's actuator; blank on the incubator's own engines)
* ``uncertainty.csv``: ``approach,run,time_s,sigma_reading,sigma_model,sigma_fused``
  (blank where an approach has no such σ)
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import math
import os
import platform
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import asdict, is_dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from twinbench.analysis import metrics
from twinbench.analysis.metrics import switch_errors
from twinbench.core.errors import TwinbenchError
from twinbench.core.writes import (  # noqa: F401  (re-exported: the results API)
    NAME_MAX,
    NAME_PATTERN,
    atomic_dir,
    check_name,
    check_writable,
    clean_leftovers,
    existing_ancestor,
    lock_output,
    new_file,
    partial_name,
    require_free,
    resolve_output,
    write_new_file,
)
from twinbench.engines.harness import Trace
from twinbench.system.plants import HEATER_RELIABILITY_LIMIT_C

SWITCH_COLUMNS = ("approach", "run", "switch", "time_s", "perceived", "actual", "error")
TRACE_COLUMNS = ("approach", "detector", "time_s", "true_t", "perceived_t", "perceived_sigma", "command", "reading")
UNCERTAINTY_COLUMNS = ("approach", "run", "time_s", "sigma_reading", "sigma_model", "sigma_fused")
DEPENDENCIES = ("numpy", "scipy", "filterpy", "control", "numba", "matplotlib")


def format_numbers(a: np.ndarray) -> np.ndarray:
    """Numbers as text that reads back to the same float (shortest repr); NaN as an empty field."""
    flat = np.ascontiguousarray(np.asarray(a, dtype=float).ravel())
    # one repr per distinct bit pattern (σ's repeat a lot; -0.0 and 0.0 stay apart)
    bits, inverse = np.unique(flat.view(np.int64), return_inverse=True)
    words = np.array([repr(v) if math.isfinite(v) else "" for v in bits.view(np.float64).tolist()], dtype=object)
    return words[inverse].reshape(np.shape(a))


def switch_error_lines(tr: Trace) -> Iterator[tuple[str, str]]:
    """(row of :data:`SWITCH_COLUMNS`, actuator name) of every switch of a trace, its channels' too."""
    se = switch_errors(tr)
    cols = [
        format_numbers(se.time_s),
        format_numbers(se.perceived),
        format_numbers(se.actual),
        format_numbers(se.error),
    ]
    for i in range(len(se.run)):
        yield (
            f"{tr.approach},{se.run[i]},{se.switch[i]},{cols[0][i]},{cols[1][i]},{cols[2][i]},{cols[3][i]}",
            str(se.actuator[i]),
        )


def switch_errors_csv(traces: list[Trace]) -> str:
    """The text of ``switch_errors.csv`` for the given traces (:data:`SWITCH_COLUMNS`, then ``actuator``)."""
    buf = io.StringIO()
    buf.write(",".join(SWITCH_COLUMNS) + ",actuator\n")
    for tr in traces:
        for line, actuator in switch_error_lines(tr):
            buf.write(f"{line},{actuator}\n")
    return buf.getvalue()


def uncertainty_csv(traces: list[Trace]) -> str:
    """The text of ``uncertainty.csv``: one row per approach, run and tick."""
    buf = io.StringIO()
    buf.write(",".join(UNCERTAINTY_COLUMNS) + "\n")
    for tr in traces:
        t = format_numbers(tr.time_s).tolist()
        sr, sm, sf = format_numbers(tr.sigma_reading), format_numbers(tr.sigma_model), format_numbers(tr.sigma_fused)
        for r in range(tr.n_runs):  # rows joined from lists: 0.68 → 0.43 s for the paper study's 333k rows
            head = f"{tr.approach},{r},"
            rows = zip(t, sr[r].tolist(), sm[r].tolist(), sf[r].tolist())
            buf.write("\n".join([head + ",".join(c) for c in rows]) + "\n")
    return buf.getvalue()


def trace_run_csv(traces: list[Trace], run: int = 0, header: bool = True) -> str:
    """Every tick of one run of each trace (``trace_run0.csv``), for flow-pipe figures."""
    buf = io.StringIO()
    if header:
        buf.write(",".join(TRACE_COLUMNS) + "\n")
    for tr in traces:
        cols = [
            format_numbers(tr.time_s),
            format_numbers(tr.true_t[run]),
            format_numbers(tr.perceived_t[run]),
            format_numbers(tr.perceived_sigma[run]),
            format_numbers(tr.reading[run]),
        ]
        for k in range(len(tr.time_s)):
            buf.write(
                f"{tr.approach},{tr.detector},{cols[0][k]},{cols[1][k]},{cols[2][k]},{cols[3][k]},"
                f"{int(tr.command[run, k])},{cols[4][k]}\n"
            )
    return buf.getvalue()


def git_sha() -> str | None:
    """The commit of the source tree the package runs from, if it is a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    sha = out.stdout.strip()
    return sha if out.returncode == 0 and len(sha) == 40 else None


def _jsonable(obj: object) -> object:
    if is_dataclass(obj) and not isinstance(obj, type):
        return {k: _jsonable(v) for k, v in asdict(obj).items()}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    if callable(obj) and hasattr(obj, "__qualname__"):  # a plug-in's factory
        return f"{getattr(obj, '__module__', '?')}:{obj.__qualname__}"
    return repr(obj)  # a plug-in's object: its repr


def manifest(resolved: object, entropy: int, command: list[str]) -> dict[str, object]:
    """Provenance of a results folder: what ran, with which code, seed and platform."""
    versions = {}
    for name in DEPENDENCIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    try:
        own = metadata.version("twinbench")
    except metadata.PackageNotFoundError:
        own = None
    return {
        "package": "twinbench",
        "version": own,
        "git_sha": git_sha(),
        "seed_entropy": int(entropy),
        "command": command,
        "resolved": _jsonable(resolved),
        "dependencies": versions,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


def dumps(obj: object) -> str:
    """JSON text of ``obj`` (dataclasses and arrays converted; NaN -> null)."""
    return json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n"


def default_out_dir(kind: str) -> Path:
    """A fresh folder name under ``results/``: results/KIND-YYYYmmdd-HHMMSS[-N] (the first that
    neither exists nor is locked by another run, :func:`twinbench.core.writes.lock_output`)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("results") / f"{kind}-{stamp}"
    out, n = base, 1
    while out.exists() or out.is_symlink() or _locked_elsewhere(out):
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def _locked_elsewhere(target: Path) -> bool:
    """True if another process holds the output lock of ``target`` (taken here if free)."""
    try:
        lock_output(resolve_output(target, "output"))
    except TwinbenchError:
        return True
    return False


def output_dir(out: Path | None, kind: str) -> Path:
    """The results folder of a command: ``--out`` if given, else a fresh one (:func:`default_out_dir`),
    checked up front — a resolved plain path (:func:`twinbench.core.writes.resolve_output`), free
    (:func:`require_free`), writable (:func:`check_writable`) and locked for this run
    (:func:`twinbench.core.writes.lock_output`: a second run with the same ``--out`` refuses at
    once) — so a run never starts towards a folder it cannot write; leftovers of killed writes
    beside it are removed."""
    given = Path(out) if out is not None else default_out_dir(kind)
    target = resolve_output(given, "--out" if out is not None else "output")
    require_free(target)
    check_writable(target)
    lock_output(target)
    clean_leftovers(existing_ancestor(target.parent))
    return given


def write_text(folder: Path, name: str, text: str) -> None:
    """Write one file of a results folder (inside :func:`atomic_dir`)."""
    (Path(folder) / name).write_text(text, encoding="utf-8")


def write_manifest(folder: Path, resolved: object, entropy: int, command: list[str]) -> None:
    """Write the folder's ``manifest.json`` (:func:`manifest` of ``resolved``, ``entropy`` and ``command``)."""
    write_text(folder, "manifest.json", dumps(manifest(resolved, entropy, command)))


# --- runs.csv: the per-run metrics compare pairs ----------------------------------------------

RUNS_COLUMNS = (
    "approach",
    "detector",
    "run",
    "seed",
    "mean_abs_switch_error_c",
    "switches",
    "syncs",
    "coverage_2sigma",
    "rmse_c",
    "alarm_time_s",
    "reliable_share",
    "reliable_share_hidden",
)


def per_run(trace: Trace, reliability_limit: float) -> dict[str, np.ndarray]:
    """Per-run metrics of a trace (arrays of shape (n_runs,)); with several actuators, over every
    actuator's switches and controlled output's ticks (:attr:`Trace.channels`).
    ``reliable_share``: the share of ticks with the model's σ (``sigma_model``) at most
    ``reliability_limit`` (NaN without a model); ``reliable_share_hidden``: the same for the twin's
    unmeasured state (``sigma_hidden``: the incubator's heater temperature) at
    :data:`~twinbench.system.plants.HEATER_RELIABILITY_LIMIT_C` (NaN where it is not recorded)."""
    chans = (trace, *trace.channels)
    joined = lambda f: np.concatenate([f(t) for t in chans], axis=1)
    mask = joined(lambda t: metrics.switch_mask(t.command))
    diff = joined(lambda t: t.perceived_t - t.true_t)
    sigma = joined(lambda t: t.perceived_sigma)
    err = np.abs(diff)
    n_sw = mask.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_abs = np.where(n_sw > 0, (err * mask).sum(axis=1) / np.maximum(n_sw, 1), np.nan)
        ok = np.isfinite(sigma) & (sigma > 0)
        inside = (err <= 2.0 * sigma) & ok
        cov = np.where(ok.any(axis=1), inside.sum(axis=1) / np.maximum(ok.sum(axis=1), 1), np.nan)
    rmse = np.sqrt(np.mean(diff**2, axis=1))
    period = float(trace.time_s[1] - trace.time_s[0]) if len(trace.time_s) > 1 else 0.0
    alarm = np.where(trace.alarm_tick >= 0, trace.alarm_tick * period, np.nan)
    return {
        "mean_abs_switch_error_c": mean_abs,
        "switches": n_sw.astype(float),
        "syncs": trace.syncs.sum(axis=1).astype(float),
        "coverage_2sigma": cov,
        "rmse_c": rmse,
        "alarm_time_s": alarm,
        "reliable_share": _share_within(joined(lambda t: t.sigma_model), reliability_limit),
        "reliable_share_hidden": _share_within(trace.sigma_hidden, HEATER_RELIABILITY_LIMIT_C, trace.n_runs),
    }


def _share_within(sigma: np.ndarray | None, limit: float, n_runs: int = 0) -> np.ndarray:
    """Per run, the share of ticks with a finite ``sigma`` at most ``limit`` (NaN: none finite, or
    ``sigma`` None: ``n_runs`` NaNs)."""
    if sigma is None:
        return np.full(n_runs, np.nan)
    has = np.isfinite(sigma)
    with np.errstate(invalid="ignore"):
        within = (sigma <= limit) & has
    return np.where(has.any(axis=1), within.sum(axis=1) / np.maximum(has.sum(axis=1), 1), np.nan)


def runs_lines(trace: Trace, seed: int, metrics_per_run: dict[str, np.ndarray]) -> list[str]:
    """The ``runs.csv`` rows of one trace (:data:`RUNS_COLUMNS`, without a sweep point's columns):
    ``metrics_per_run`` is its :func:`per_run`; ``seed`` the experiment's seed entropy."""
    fm = {k: format_numbers(metrics_per_run[k]) for k in RUNS_COLUMNS[4:]}
    return [
        f"{trace.approach},{trace.detector},{r},{seed}," + ",".join(str(fm[k][r]) for k in RUNS_COLUMNS[4:])
        for r in range(trace.n_runs)
    ]
