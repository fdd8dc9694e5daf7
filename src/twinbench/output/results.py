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
