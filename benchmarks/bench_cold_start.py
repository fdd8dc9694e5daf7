"""Benchmark: the first and second ``twinbench reproduce paper`` in a fresh virtual environment.

Run:  python benchmarks/bench_cold_start.py [--tree .] [--workdir /tmp/twinbench-cold] [--runs 100]

What it does, as a new user would (issue 16, item 4):

1. ``python3 -m venv A && A/bin/pip install TREE`` (not editable), with an empty
   ``TWINBENCH_CACHE_DIR``;
2. ``A/bin/twinbench reproduce paper`` twice: the first compiles the kernels it needs and stores
   them in the cache, the second loads them;
3. ``python3 -m venv B && B/bin/pip install TREE`` — another environment at another path, the
   same user cache — and ``B/bin/twinbench reproduce paper`` once: whether the compiled kernels
   survive a reinstall (twinbench keys them by a hash of its sources, not by the file's path and
   mtime: :func:`twinbench.core.paths.source_key`).

Prints, per run, the wall time and the CPU time (user + system of the child) — on a machine shared
with other jobs the CPU time is the steadier figure — and the number of kernels compiled
(``[cache] data saved`` lines of ``NUMBA_DEBUG_CACHE=1``). Targets: first ≤ 12 s, second ≤ 7 s.
pip's own time is not counted. With ``--old-tree OLD`` (e.g. a ``git archive main`` of today's
code) steps 1-3 are repeated for that tree with its own empty cache, after this one,
and the ratios old/new are printed.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def fresh_env(where: Path, tree: Path) -> Path:
    """A new venv at ``where`` with ``tree`` installed (non-editable); its twinbench script."""
    if where.exists():
        shutil.rmtree(where)
    subprocess.run([sys.executable, "-m", "venv", str(where)], check=True)
    subprocess.run([str(where / "bin" / "pip"), "install", "-q", str(tree)], check=True)
    return where / "bin" / "twinbench"


def timed_paper(twinbench: Path, cache: Path, out: Path, runs: int) -> tuple[float, float, int]:
    """(wall s, CPU s, kernels compiled) of one ``reproduce paper --runs RUNS``."""
    env = dict(os.environ, TWINBENCH_CACHE_DIR=str(cache), NUMBA_DEBUG_CACHE="1")
    env.pop("NUMBA_CACHE_DIR", None)
    cpu0, t0 = _child_cpu(), time.perf_counter()
    proc = subprocess.run(
        [str(twinbench), "reproduce", "paper", "--runs", str(runs), "--out", str(out), "--quiet"],
        env=env,
        cwd=str(out.parent),
        capture_output=True,
        text=True,
    )
    wall, cpu = time.perf_counter() - t0, _child_cpu() - cpu0
    if proc.returncode != 0:
        raise SystemExit(f"reproduce paper failed:\n{proc.stderr[-2000:]}")
    compiled = sum("data saved" in line for line in (proc.stdout + proc.stderr).splitlines())
    return wall, cpu, compiled


def protocol(tree: Path, work: Path, runs: int, label: str) -> list[tuple[str, float, float, int]]:
    """Steps 1-3 of the module docstring for one tree under ``work/label``: its result rows."""
    base = work / label
    base.mkdir(parents=True, exist_ok=True)
    cache = base / "cache"
    for d in ("cache", "out1", "out2", "out3"):
        if (base / d).exists():
            shutil.rmtree(base / d)
    tb_a = fresh_env(base / "venv-a", tree)
    rows = [
        (f"{label}: venv A, first run (empty cache)", *timed_paper(tb_a, cache, base / "out1", runs)),
        (f"{label}: venv A, second run", *timed_paper(tb_a, cache, base / "out2", runs)),
    ]
    tb_b = fresh_env(base / "venv-b", tree)
    rows.append((f"{label}: venv B (new install, same cache)", *timed_paper(tb_b, cache, base / "out3", runs)))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", type=Path, default=Path(__file__).resolve().parents[1])
    ap.add_argument("--old-tree", type=Path, default=None, help="another source tree (today's code) to compare")
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/twinbench-cold"))
    ap.add_argument("--runs", type=int, default=100)
    args = ap.parse_args()
    work = args.workdir
    work.mkdir(parents=True, exist_ok=True)
    print(f"tree {args.tree}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    rows = protocol(args.tree, work, args.runs, "new")
    old = [] if args.old_tree is None else protocol(args.old_tree, work, args.runs, "old")
    print(f"{'reproduce paper --runs ' + str(args.runs):<52} {'wall s':>7} {'CPU s':>7} {'compiled':>8}")
    for name, wall, cpu, n in rows + old:
        print(f"{name:<52} {wall:7.1f} {cpu:7.1f} {n:8d}")
    for (name, wall, cpu, _), (_, o_wall, o_cpu, _) in zip(rows, old, strict=False):
        print(f"ratio old/new, {name.split(': ', 1)[1]:<40} {o_wall / wall:5.2f}x wall, {o_cpu / cpu:5.2f}x CPU")
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
