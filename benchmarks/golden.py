"""Golden outputs: run a fixed set of commands (same seeds) into a folder, or compare two such folders.

A restructuring or speed-up must change no result beyond floating-point rounding (CONTRIBUTING.md):
make a golden set with the code before, make another with the code after, and compare.

Run:  python benchmarks/golden.py make OUT [--quick] [--only NAME,...]   # OUT must not exist
      python benchmarks/golden.py compare BEFORE AFTER [--rtol 1e-9]

``compare`` reads every ``.csv`` and ``.json`` file present in either folder: the same files, the
same headers (or the after-file's extending the before's: added columns are noted, the others
compared by name) and the same number of rows; every integer cell and every non-numeric cell exactly
equal (so every discrete event — a switch, a sync, an alarm, a detection tick — is the same); every
other numeric cell equal to ``rtol`` relative (with an absolute floor of ``rtol`` × 1e-3 for cells
near zero). Wall-time columns and keys, versions, dates and paths are skipped. It prints one line
per difference (at most 20 per file), a count per file, and exits 1 if anything differs.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "benchmarks" / "experiments"
RECORDING = ROOT.parent / "shared" / "data" / "incubator" / "20210122_lid_opening_kalman"

SKIP_NAMES = {"wall_s", "wall_time_s", "elapsed_s", "created", "created_utc", "timestamp", "started", "finished"}
"""Columns and JSON keys whose values differ between identical runs (times, dates)."""
SKIP_JSON = {
    "argv",
    "versions",
    "python",
    "platform",
    "machine",
    "git",
    "git_sha",
    "timings",
    "timings_s",
    "host",
    "command",
}
"""manifest.json keys that describe the invocation, not the result."""


def commands(quick: bool) -> list[tuple[str, list[str]]]:
    """(folder name, twinbench arguments) of the golden set; each writes its folder with ``--out``."""
    runs = "20" if quick else "100"
    out: list[tuple[str, list[str]]] = [
        (
            "paper",
            ["reproduce", "paper", "--runs", runs, "--approaches", "GT,PT,UAPT,UADT,MDTS,KF,UADT-L,MDTS-L"],
        ),
        ("failure", ["reproduce", "failure", "--runs", "10", "--sweep-runs", "5"]),
        ("uncertainty", ["reproduce", "uncertainty", "--samples", "500", "--runs", "10"]),
        ("tradeoff", ["reproduce", "tradeoff", "--runs", "5", "--duration", "600", "--no-cost"]),
        (
            "plants",
            ["reproduce", "plants", "--runs", "20", "--fault-runs", "5", "--front-runs", "5", "--mc-samples", "50"],
        ),
    ]
    for f in sorted(EXPERIMENTS.glob("*.toml")):
        out.append((f"run_{f.stem}", ["run", str(f), "--runs", "6"]))
    rec = RECORDING / "lid_opening_experiment_jan_2021.csv"
    if rec.exists():
        out.append(
            (
                "replay_2021",
                ["replay", str(rec), "--events", str(RECORDING / "events.csv"), "--preset", "incubator-2021"],
            )
        )
    return out


def make(out: Path, quick: bool, only: str | None = None) -> int:
    picked = None if only is None else set(only.split(","))
    todo = [(n, a) for n, a in commands(quick) if picked is None or n in picked]
    if picked is not None and (unknown := picked - {n for n, _ in todo}):
        print(f"error: --only: no command named {', '.join(sorted(unknown))}", file=sys.stderr)
        return 2
    if out.exists():
        print(f"error: {out} exists", file=sys.stderr)
        return 2
    out.mkdir(parents=True)
    exe = Path(sys.executable).with_name("twinbench")
    failed = 0
    for name, args in todo:
        t0 = time.perf_counter()
        target = out / name
        proc = subprocess.run(
            [str(exe), *args, "--out", str(target), "--quiet"], capture_output=True, text=True, cwd=ROOT
        )
        (out / f"{name}.stdout").write_text(proc.stdout)
        status = "ok" if proc.returncode == 0 else f"exit {proc.returncode}: {proc.stderr.strip()[-300:]}"
        failed += proc.returncode != 0
        print(f"{name:<34} {time.perf_counter() - t0:7.1f} s  {status}", flush=True)
    return 1 if failed else 0


def _num(s: str) -> float | int | None:
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return None


def _same(a: str, b: str, rtol: float) -> bool:
    if a == b:
        return True
    x, y = _num(a), _num(b)
    if x is None or y is None or (isinstance(x, int) and isinstance(y, int)):
        return False
    x, y = float(x), float(y)
    if math.isnan(x) and math.isnan(y):
        return True
    return math.isclose(x, y, rel_tol=rtol, abs_tol=rtol * 1e-3)


ADDED: list[str] = []
"""Notes of :func:`_csv`: files whose after-header extends the before-header (columns added)."""


def _csv(a: Path, b: Path, rtol: float) -> list[str]:
    """Differences of two CSV files. Columns the after-file adds (its header holds the before's
    columns in the same order, and more) are an extension, noted in :data:`ADDED`; the before's
    columns are compared by name."""
    ra = list(csv.reader(a.open(newline="")))
    rb = list(csv.reader(b.open(newline="")))
    if not ra or not rb:
        return [] if ra == rb else ["one file is empty"]
    cols = ra[0]
    if ra[0] != rb[0]:
        where = {h: i for i, h in enumerate(rb[0])}
        if not all(h in where for h in cols) or [where[h] for h in cols] != sorted(where[h] for h in cols):
            return [f"header {ra[0]} != {rb[0]}"]
        ADDED.append(f"{a.name}: columns added {[h for h in rb[0] if h not in cols]}")
        rb = [rb[0]] + [[row[where[h]] for h in cols] for row in rb[1:]]
    if len(ra) != len(rb):
        return [f"{len(ra) - 1} rows != {len(rb) - 1} rows"]
    skip = {i for i, h in enumerate(cols) if h in SKIP_NAMES}
    diffs = []
    for r, (x, y) in enumerate(zip(ra[1:], rb[1:]), start=2):
        for c, (u, v) in enumerate(zip(x, y)):
            if c not in skip and not _same(u, v, rtol):
                diffs.append(f"row {r} {cols[c]}: {u} != {v}")
    return diffs


def _json(a: object, b: object, rtol: float, where: str, top: bool) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            if k in SKIP_NAMES or (top and k in SKIP_JSON):
                continue
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in one")
            else:
                out += _json(a[k], b[k], rtol, f"{where}.{k}", False)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _json(x, y, rtol, f"{where}[{i}]", False)]
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str) or a is None:
        return [] if a == b else [f"{where}: {a!r} != {b!r}"]
    if isinstance(a, int) and isinstance(b, int):
        return [] if a == b else [f"{where}: {a} != {b}"]
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return [] if _same(repr(float(a)), repr(float(b)), rtol) else [f"{where}: {a!r} != {b!r}"]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def compare(before: Path, after: Path, rtol: float) -> int:
    files = sorted(
        {p.relative_to(before) for p in before.rglob("*") if p.suffix in (".csv", ".json")}
        | {p.relative_to(after) for p in after.rglob("*") if p.suffix in (".csv", ".json")}
    )
    bad = 0
    new: list[str] = []
    for rel in files:
        a, b = before / rel, after / rel
        if not b.exists():
            print(f"{rel}: only in before")
            bad += 1
            continue
        if not a.exists():
            new.append(str(rel))
            continue
        if rel.suffix == ".csv":
            diffs = _csv(a, b, rtol)
        else:
            diffs = _json(json.loads(a.read_text()), json.loads(b.read_text()), rtol, "", True)
        if diffs:
            bad += 1
            print(f"{rel}: {len(diffs)} differences")
            for d in diffs[:20]:
                print(f"    {d}")
    if new:
        print(f"new files (an extension, not a difference): {', '.join(new)}")
    for note in sorted(set(ADDED)):
        print(f"extended: {note}")
    print(f"{len(files) - len(new)} files compared at rtol {rtol:g}: {bad} differ")
    return 1 if bad else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make")
    m.add_argument("out", type=Path)
    m.add_argument("--quick", action="store_true", help="20 runs of the paper study instead of 100")
    m.add_argument("--only", help="comma-separated folder names (e.g. run_three_tank_leak,plants): these only")
    c = sub.add_parser("compare")
    c.add_argument("before", type=Path)
    c.add_argument("after", type=Path)
    c.add_argument("--rtol", type=float, default=1e-9)
    args = parser.parse_args()
    os.environ.setdefault("PYTHONHASHSEED", "0")
    if args.cmd == "make":
        return make(args.out, args.quick, args.only)
    return compare(args.before, args.after, args.rtol)


if __name__ == "__main__":
    sys.exit(main())
