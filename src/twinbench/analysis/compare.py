"""``twinbench compare DIR [DIR ...]``: a table per metric with honest statistics.

Reads ``runs.csv`` of each results folder (``twinbench run``). For every label (folder:approach
[/detector][@point]) and metric: the mean over runs with a 95 % percentile bootstrap CI, and the
paired difference against a reference label on the runs both share (same seed entropy and run
index, i.e. the same sensor errors: common random numbers), with its bootstrap CI.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinbench.core.errors import TwinbenchError
from twinbench.core.textfiles import cell_number, read_csv_rows, read_json

METRICS = ("mean_abs_switch_error_c", "rmse_c", "coverage_2sigma", "syncs", "alarm_time_s")
"""Metrics compared (columns of ``runs.csv``)."""


@dataclass(frozen=True)
class Column:
    """One label's per-run values of one metric, keyed by (seed, run)."""

    label: str
    keys: tuple[tuple[int, int], ...]
    values: np.ndarray


def read_runs(folder: Path) -> dict[str, dict[str, dict[tuple[int, int], float]]]:
    """label → metric → {(seed, run): value} from ``folder/runs.csv``."""
    path = Path(folder) / "runs.csv"
    if not Path(folder).is_dir():
        raise TwinbenchError(f"{folder}: no such results folder")
    if not path.is_file():
        raise TwinbenchError(f"{folder}: no runs.csv (is it a 'twinbench run' results folder?)")
    rows = read_csv_rows(path, ("approach", "detector", "run", "seed"))
    out: dict[str, dict[str, dict[tuple[int, int], float]]] = {}
    fixed = {"approach", "detector", "run", "seed", *METRICS, "switches"}
    extra = [c for c in (rows[0] if rows else {}) if c not in fixed]
    for i, row in enumerate(rows, start=2):
        label = row["approach"] + ("" if row["detector"] == "none" else f"/{row['detector']}")
        if extra:
            label += "@" + ",".join(f"{c}={row[c]}" for c in extra)
        try:
            key = (int(row["seed"]), int(row["run"]))
        except ValueError:
            raise TwinbenchError(f"{path}: row {i}: seed and run must be whole numbers") from None
        for m in METRICS:
            if m in row:
                out.setdefault(label, {}).setdefault(m, {})[key] = cell_number(path, i, m, row[m])
    if not out:
        raise TwinbenchError(f"{path}: no runs after the header")
    return out


def pairing_warnings(folders: list[Path]) -> list[str]:
    """Why runs of different folders may not be paired: different seeds or different experiments
    (read from each folder's ``manifest.json``; a folder without one is not checked)."""
    seen: list[tuple[Path, object, object]] = []
    for f in folders:
        path = Path(f) / "manifest.json"
        if path.is_file():
            m = read_json(path)
            if isinstance(m, dict) and "seed_entropy" in m and "resolved" in m:
                seen.append((Path(f), m["seed_entropy"], m["resolved"]))
    out = []
    for f, seed, resolved in seen[1:]:
        f0, seed0, resolved0 = seen[0]
        if seed != seed0:
            out.append(f"{f} has seed {seed}, {f0} has seed {seed0}: their runs share no sensor errors")
        elif resolved != resolved0:
            out.append(f"{f} and {f0} are different experiments: paired differences compare unlike set-ups")
    return out


def _boot(values: np.ndarray, rng: np.random.Generator, n_boot: int = 2000) -> tuple[float, float, float]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return float("nan"), float("nan"), float("nan")
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    boot = v[idx].mean(axis=1)
    lo, hi = np.quantile(boot, [0.025, 0.975])
    m = float(v.mean())
    return m, min(float(lo), m), max(float(hi), m)


def compare(folders: list[Path], reference: str | None, seed: int = 0) -> dict[str, object]:
    """The comparison as a dict: metric → label → {mean, ci95, n, diff, diff_ci95, n_paired}."""
    data: dict[str, dict[str, dict[tuple[int, int], float]]] = {}
    multi = len(folders) > 1
    names = [Path(f).name for f in folders]
    if len(set(names)) < len(names):  # same basename twice: label by the path as given
        names = [str(f) for f in folders]
    if len(set(names)) < len(names):
        raise TwinbenchError("the same results folder is listed twice")
    for f, name in zip(folders, names):
        for label, d in read_runs(f).items():
            data[f"{name}:{label}" if multi else label] = d
    if not data:
        raise TwinbenchError("nothing to compare: the folders hold no runs")
    labels = list(data)
    ref = labels[0] if reference is None else reference
    if ref not in data:
        raise TwinbenchError(f"--reference {ref!r} is not one of: {', '.join(labels)}")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, 0xC0B9])))
    out: dict[str, object] = {"reference": ref}
    for m in METRICS:
        block: dict[str, object] = {}
        for label in labels:
            if m not in data[label]:
                continue
            vals = data[label][m]
            arr = np.array(list(vals.values()))
            mean, lo, hi = _boot(arr, rng)
            row: dict[str, object] = {"mean": mean, "ci95": [lo, hi], "n": int(np.isfinite(arr).sum())}
            if label != ref and m in data[ref]:
                common = sorted(set(vals) & set(data[ref][m]))
                if not common:
                    raise TwinbenchError(
                        f"{label} and the reference {ref} have no run in common (same seed and run index): "
                        "nothing to pair; compare folders run with the same seed"
                    )
                d = np.array([vals[k] - data[ref][m][k] for k in common])
                dm, dlo, dhi = _boot(d, rng)
                row.update({"diff": dm, "diff_ci95": [dlo, dhi], "n_paired": int(np.isfinite(d).sum())})
            block[label] = row
        if any(np.isfinite(r["mean"]) for r in block.values()):  # type: ignore[index]
            out[m] = block
    return out


def table(result: dict[str, object]) -> str:
    """Printed tables, one per metric."""
    ref = result["reference"]
    lines = [f"reference: {ref} (paired differences on common seeds and runs)"]
    for m, block in result.items():
        if m == "reference":
            continue
        assert isinstance(block, dict)
        lines.append(f"\n{m}")
        head = f"  {'label':<34} {'mean':>9} {'95% CI':>21} {'diff vs ref':>11} {'95% CI':>21} {'n':>5}"
        lines.append(head)
        for label, r in block.items():
            ci = f"[{r['ci95'][0]:9.4f},{r['ci95'][1]:9.4f}]"
            if "diff" in r:
                dci = f"[{r['diff_ci95'][0]:9.4f},{r['diff_ci95'][1]:9.4f}]"
                diff = f"{r['diff']:11.4f}"
            else:
                dci, diff = f"{'':>21}", f"{'(ref)' if label == ref else '':>11}"
            lines.append(f"  {label:<34} {r['mean']:9.4f} {ci} {diff} {dci} {r['n']:5d}")
    return "\n".join(lines)
