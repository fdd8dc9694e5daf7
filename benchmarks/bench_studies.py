"""Benchmark: the studies at speed — ``reproduce tradeoff``, ``reproduce failure`` and the fault-size sweep.

Run:  python benchmarks/bench_studies.py [--repeats 3] [--old /path/to/old/.venv/bin/twinbench]

Times, best of ``--repeats``, each of (issue 16, item 3; targets in brackets):

* ``twinbench reproduce tradeoff --runs 100``                                    [≤ 30 s]
* ``twinbench reproduce failure --runs 100``                                     [≤ 30 s]
* ``twinbench run benchmarks/experiments/sweep_fault_size.toml --runs 50``       [≤ 15 s]

with this interpreter's twinbench (``python -m twinbench``), kernels already compiled (one
untimed warm-up call each). With ``--old TWINBENCH`` the same commands of another installation
(today's code) are timed alternately with the new ones in the same session — the machine may be
shared, so the ratio old/new is the figure to read — and the result folders are compared: every
CSV byte for byte (``cmp``; ``cost.csv`` without its two wall-time columns) and ``summary.json``
with its wall times (``wall_time_s``) removed.
Each run prints its wall time and the CPU time of the child (user + system), the steadier figure
on a loaded machine.
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS: dict[str, list[str]] = {
    "tradeoff": ["reproduce", "tradeoff", "--runs", "100"],
    "failure": ["reproduce", "failure", "--runs", "100"],
    "fault-size": ["run", str(ROOT / "benchmarks" / "experiments" / "sweep_fault_size.toml"), "--runs", "50"],
}
TARGET_S = {"tradeoff": 30.0, "failure": 30.0, "fault-size": 15.0}
QUICK: dict[str, list[str]] = {
    "tradeoff": ["reproduce", "tradeoff", "--runs", "2", "--duration", "30"],
    "failure": ["reproduce", "failure", "--runs", "2", "--sweep-runs", "1"],
    "fault-size": ["run", str(ROOT / "benchmarks" / "experiments" / "sweep_fault_size.toml"), "--runs", "2"],
}


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(prefix: list[str], args: list[str], out: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one command writing to ``out`` (removed first)."""
    if out.exists():
        shutil.rmtree(out)
    c0, t0 = _cpu(), time.perf_counter()
    proc = subprocess.run([*prefix, *args, "--out", str(out), "--quiet"], capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed:\n{proc.stderr[-2000:]}")
    return wall, cpu


def _strip(o: object) -> object:
    if isinstance(o, dict):
        return {k: _strip(v) for k, v in o.items() if k not in ("wall_time_s", "wall_s", "timings")}
    if isinstance(o, list):
        return [_strip(v) for v in o]
    return o


TIMED_CSV = {"cost.csv": ("filter_us_per_run_step", "closed_loop_s")}
"""CSVs with wall-time columns (compared without them)."""


def _untimed(path: Path, timed: tuple[str, ...]) -> list[list[str]]:
    """The rows of a CSV without its wall-time columns."""
    rows = [line.split(",") for line in path.read_text().splitlines()]
    keep = [i for i, c in enumerate(rows[0]) if c not in timed]
    return [[r[i] for i in keep] for r in rows]


def same_tables(a: Path, b: Path) -> list[str]:
    """Data files of ``a`` that differ in ``b`` (CSVs byte for byte, summary.json without wall times)."""
    bad = []
    for f in sorted(a.rglob("*")):
        rel = f.relative_to(a)
        if f.name in TIMED_CSV:
            if not (b / rel).exists() or _untimed(f, TIMED_CSV[f.name]) != _untimed(b / rel, TIMED_CSV[f.name]):
                bad.append(str(rel))
        elif f.suffix == ".csv":
            if not (b / rel).exists() or not filecmp.cmp(f, b / rel, shallow=False):
                bad.append(str(rel))
        elif f.name == "summary.json":
            if _strip(json.loads(f.read_text())) != _strip(json.loads((b / rel).read_text())):
                bad.append(str(rel))
    return bad


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--old", type=Path, default=None, help="another installation's twinbench script (today's code)")
    ap.add_argument("--only", default=",".join(COMMANDS), help="comma-separated subset of " + ",".join(COMMANDS))
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/twinbench-bench-studies"))
    args = ap.parse_args()
    new = [sys.executable, "-m", "twinbench"]
    old = None if args.old is None else [str(args.old)]
    work = args.workdir
    work.mkdir(parents=True, exist_ok=True)
    names = [n.strip() for n in args.only.split(",") if n.strip()]
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; best of {args.repeats}")
    for name in names:
        for prefix in [p for p in (new, old) if p is not None]:  # warm-up: compile the kernels
            timed(prefix, QUICK[name], work / f"warm-{name}")
        best: dict[str, tuple[float, float]] = {}
        for _ in range(args.repeats):
            for label, prefix in (("new", new), ("old", old)):
                if prefix is None:
                    continue
                wall, cpu = timed(prefix, COMMANDS[name], work / f"{name}-{label}")
                if label not in best or wall < best[label][0]:
                    best[label] = (wall, cpu)
                print(f"  {name:<10} {label}: {wall:7.1f} s wall, {cpu:7.1f} s CPU", flush=True)
        line = f"{name:<10} new {best['new'][0]:7.1f} s wall ({best['new'][1]:.1f} s CPU), target {TARGET_S[name]:g} s"
        if "old" in best:
            diff = same_tables(work / f"{name}-old", work / f"{name}-new")
            line += (
                f"; old {best['old'][0]:.1f} s ({best['old'][1]:.1f} s CPU), ratio {best['old'][0] / best['new'][0]:.1f}x wall, "
                f"{best['old'][1] / best['new'][1]:.1f}x CPU; tables {'identical' if not diff else 'DIFFER: ' + ', '.join(diff)}"
            )
        print(line, flush=True)
    print(f"load average after {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
