"""``twinbench report DIR``: the figures of a results folder and a Markdown report beside them.

Reads what the folder has — ``switch_errors.csv``, ``uncertainty.csv``, ``trace_run0.csv``,
``tradeoff.csv``, ``summary.json`` — and writes ``figures/`` (PNG and SVG) and ``report.md``.
Every figure is regenerated from the data files, so a figure is one command from a results folder.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from twinbench.core import writes
from twinbench.core.errors import TwinbenchError
from twinbench.core.textfiles import cell_number, read_csv_rows, read_json


def _rows(path: Path, required: tuple[str, ...]) -> list[dict[str, str]]:
    return read_csv_rows(path, required)


def _label(row: dict[str, str]) -> str:
    det = row["detector"] if "detector" in row else "none"
    return row["approach"] if det == "none" else f"{row['approach']}/{det}"


FILES: dict[str, tuple[str, ...]] = {
    "switch_errors.csv": ("approach", "error"),
    "uncertainty.csv": ("approach", "sigma_reading", "sigma_model", "sigma_fused"),
    "trace_run0.csv": ("approach", "time_s", "true_t", "perceived_t", "perceived_sigma", "command"),
    "tradeoff.csv": ("approach", "detector", "parameter"),
    "runs.csv": ("approach", "detector", "run"),
}
"""The data files a report reads (when present) and the columns each must have."""


def _load(folder: Path) -> tuple[dict[str, list[dict[str, str]]], dict[str, object]]:
    """Every data file of ``folder`` and its summary, read and checked before anything is written."""
    if not folder.is_dir():
        raise TwinbenchError(f"{folder}: no such results folder")
    if not (folder / "summary.json").is_file():
        raise TwinbenchError(f"{folder}: no summary.json (not a complete results folder)")
    summary = read_json(folder / "summary.json")
    if not isinstance(summary, dict):
        raise TwinbenchError(f"{folder / 'summary.json'}: expected a JSON object")
    tables = {name: _rows(folder / name, cols) for name, cols in FILES.items() if (folder / name).is_file()}
    return tables, summary


def _num(path: Path, i: int, column: str, row: dict[str, str]) -> float:
    return cell_number(path, i, column, row[column])


def build(folder: Path) -> Path:
    """Write ``figures/`` and ``report.md`` into ``folder``; returns the report path.

    Every input is read and checked first; the figures are drawn into a hidden scratch folder that
    replaces ``figures/`` only when all are drawn, and ``report.md`` is written last, atomically: a
    failure leaves the folder as it was.
    """
    from twinbench.output import figures

    folder = Path(folder)
    tables, summary = _load(folder)
    writes.clean_leftovers(folder)  # scratch of a killed earlier report
    series: dict[str, object] = {}
    if "switch_errors.csv" in tables:
        path = folder / "switch_errors.csv"
        errs: dict[str, list[float]] = {}
        for i, r in enumerate(tables["switch_errors.csv"], start=2):
            errs.setdefault(_label(r), []).append(_num(path, i, "error", r))
        series["switch"] = {k: np.array(v) for k, v in errs.items()}
    if "uncertainty.csv" in tables:
        path = folder / "uncertainty.csv"
        sig: dict[str, list[float]] = {"U′ (reading)": [], "U (twin)": [], "μ (fused)": []}
        for i, r in enumerate(tables["uncertainty.csv"], start=2):
            if r["approach"] == "UAPT" and r["sigma_reading"]:
                sig["U′ (reading)"].append(_num(path, i, "sigma_reading", r))
            if r["approach"] in ("MDTS", "MDTS-L"):
                if r["sigma_model"]:
                    sig["U (twin)"].append(_num(path, i, "sigma_model", r))
                if r["sigma_fused"]:
                    sig["μ (fused)"].append(_num(path, i, "sigma_fused", r))
        if any(sig.values()):
            series["uncertainty"] = {k: np.array(v) for k, v in sig.items()}
    if "trace_run0.csv" in tables:
        path = folder / "trace_run0.csv"
        per: dict[str, list[tuple[int, dict[str, str]]]] = {}
        for i, r in enumerate(tables["trace_run0.csv"], start=2):
            per.setdefault(_label(r), []).append((i, r))
        pick = next((k for k in ("MDTS", "MDTS-L", "KF", "UADT") if k in per), next(iter(per), None))
        if pick is not None:
            cols = ("time_s", "true_t", "perceived_t", "perceived_sigma", "command")
            series["flow"] = (pick, {k: np.array([_num(path, i, k, r) for i, r in per[pick]]) for k in cols})
    if "tradeoff.csv" in tables:
        path = folder / "tradeoff.csv"
        text_cols = ("approach", "detector", "parameter")
        series["tradeoff"] = [
            {k: (None if v == "" else (v if k in text_cols else cell_number(path, i, k, v))) for k, v in r.items()}
            for i, r in enumerate(tables["tradeoff.csv"], start=2)
        ]
    table = _summary_table(summary)

    fig_dir = folder / "figures"
    scratch = writes.partial_name(fig_dir)
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir()
    made: list[tuple[str, str]] = []
    try:
        if "switch" in series:
            made.append(("Error at heater switches", figures.switch_error_violins(series["switch"], scratch).name))  # type: ignore[arg-type]
        if "uncertainty" in series:
            made.append(("Uncertainties U′, U, μ", figures.uncertainty_violins(series["uncertainty"], scratch).name))  # type: ignore[arg-type]
        if "flow" in series:
            pick, col = series["flow"]  # type: ignore[misc]
            made.append((f"Flow pipe of run 0 ({pick})", figures.flow_pipe(
                col["time_s"], col["true_t"], col["perceived_t"], col["perceived_sigma"], col["command"], pick, scratch).name))
        if "tradeoff" in series:
            made.append(("Detector trade-off", figures.tradeoff_figure(series["tradeoff"], scratch).name))  # type: ignore[arg-type]
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    lines = [f"# Results: {folder.name}", ""]
    if table:
        lines += ["## Summary", "", *table, ""]
    lines += ["## Figures", ""]
    for title, png in made:
        lines += [f"### {title}", "", f"![{title}](figures/{png})", ""]
    old = folder / f".figures.old.partial-{os.getpid()}"
    if fig_dir.exists():
        os.rename(fig_dir, old)  # the figures report itself drew last time
    os.rename(scratch, fig_dir)
    shutil.rmtree(old, ignore_errors=True)
    out = folder / "report.md"
    tmp = writes.partial_name(out)
    tmp.write_text("\n".join(lines), encoding="utf-8")
    os.replace(tmp, out)
    return out


def _summary_table(summary: dict[str, object]) -> list[str]:
    """Markdown rows: mean |switch error| with CI, coverage, syncs per label."""
    if "metrics" in summary and isinstance(summary["metrics"], dict):
        m = summary["metrics"]
    elif "approaches" in summary and isinstance(summary["approaches"], dict):
        m = {}
        for app, s in summary["approaches"].items():
            for k, v in s.items():
                m.setdefault(k, {})[app] = v
    else:
        return []
    if "mean_abs_switch_error_c" not in m:
        return []
    out = ["| approach | mean \\|switch error\\| (°C) | 95% CI | coverage ±2σ | syncs/run |", "|---|---|---|---|---|"]
    for label, v in m["mean_abs_switch_error_c"].items():
        cov = m["coverage_2sigma"][label] if "coverage_2sigma" in m else None
        syncs = m["syncs_per_run"][label] if "syncs_per_run" in m else None
        out.append(
            f"| {label} | {v['value']:.4f} | [{v['ci95'][0]:.4f}, {v['ci95'][1]:.4f}] | "
            f"{'-' if cov is None else f'{cov:.3f}'} | {'-' if syncs is None else f'{syncs:.1f}'} |"
        )
    return out
