"""Benchmark: MDTS-L on the tick-level exact engine — 10⁵ runs × 2500 s (target < 60 s on 2 cores),
runs/s against the chunk size, and peak memory as the number of runs grows (flat, chunked).

Run:  python benchmarks/bench_exact_engine.py [--runs 100000]

Each measurement runs in a fresh subprocess so that peak RSS is that run's own.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys

CHILD = r"""
import json, resource, sys, time
from twinbench.engines import exact as exact_engine
from twinbench.engines import harness
from twinbench.system import plants
n, chunk = int(sys.argv[1]), int(sys.argv[2])
sc = paper_scenario(plants.paper())
exact_engine.run(sc, 8, 0, chunk_runs=8)          # compile or load the kernel
t0 = time.perf_counter()
res = exact_engine.run(sc, n, 0, chunk_runs=chunk)
wall = time.perf_counter() - t0
err = float(res.sum_abs_switch_error_c.sum() / res.switches.sum())
print(json.dumps({"runs": n, "chunk": chunk, "wall_s": wall, "runs_per_s": n / wall,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "mean_abs_switch_error_c": err, "syncs_per_run": float(res.syncs.mean())}))
"""


def measure(n: int, chunk: int) -> dict[str, float]:
    out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(chunk)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100_000)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print("runs/s against chunk size (10^4 runs):")
    for chunk in (1_000, 5_000, 10_000):
        m = measure(10_000, chunk)
        print(f"  chunk {chunk:>6}: {m['runs_per_s']:8.0f} runs/s, peak RSS {m['peak_rss_mb']:.0f} MB")
    print("peak memory against runs (chunk 10^4):")
    for n in (10_000, 30_000):
        m = measure(n, 10_000)
        print(f"  {n:>7} runs: {m['wall_s']:6.1f} s, peak RSS {m['peak_rss_mb']:.0f} MB")
    m = measure(args.runs, 10_000)
    print(
        f"{args.runs} runs x 2500 s MDTS-L: {m['wall_s']:.1f} s wall ({m['runs_per_s']:.0f} runs/s), "
        f"peak RSS {m['peak_rss_mb']:.0f} MB, mean |switch error| {m['mean_abs_switch_error_c']:.4f} °C, "
        f"{m['syncs_per_run']:.1f} syncs/run (target < 60 s)"
    )


if __name__ == "__main__":
    main()
