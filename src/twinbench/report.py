"""``twinbench report DIR``: the figures of a results folder and a Markdown report beside them.

Reads what the folder has — ``switch_errors.csv``, ``uncertainty.csv``, ``trace_run0.csv``,
``tradeoff.csv``, ``summary.json`` — and writes ``figures/`` (PNG and SVG) and ``report.md``.
Every figure is regenerated from the data files, so a figure is one command from a results folder.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from twinbench.errors import TwinbenchError


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _num(v: str) -> float:
    return float(v) if v != "" else float("nan")


def _label(row: dict[str, str]) -> str:
    det = row["detector"] if "detector" in row else "none"
    return row["approach"] if det == "none" else f"{row['approach']}/{det}"


def build(folder: Path) -> Path:
    """Write ``figures/`` and ``report.md`` into ``folder``; returns the report path."""
    from twinbench import figures

    folder = Path(folder)
    if not folder.is_dir():
        raise TwinbenchError(f"{folder}: no such results folder")
    if not (folder / "summary.json").is_file():
        raise TwinbenchError(f"{folder}: no summary.json (not a complete results folder)")
    fig_dir = folder / "figures"
    fig_dir.mkdir(exist_ok=True)
    made: list[tuple[str, Path]] = []
    if (folder / "switch_errors.csv").is_file():
        errs: dict[str, list[float]] = {}
        for r in _rows(folder / "switch_errors.csv"):
            errs.setdefault(_label(r), []).append(_num(r["error"]))
        made.append(("Error at heater switches", figures.switch_error_violins({k: np.array(v) for k, v in errs.items()}, fig_dir)))
    if (folder / "uncertainty.csv").is_file():
        sig: dict[str, list[float]] = {"U′ (reading)": [], "U (twin)": [], "μ (fused)": []}
        for r in _rows(folder / "uncertainty.csv"):
            if r["approach"] == "UAPT" and r["sigma_reading"]:
                sig["U′ (reading)"].append(float(r["sigma_reading"]))
            if r["approach"] in ("MDTS", "MDTS-L"):
                if r["sigma_model"]:
                    sig["U (twin)"].append(float(r["sigma_model"]))
                if r["sigma_fused"]:
                    sig["μ (fused)"].append(float(r["sigma_fused"]))
        if any(sig.values()):
            made.append(("Uncertainties U′, U, μ", figures.uncertainty_violins({k: np.array(v) for k, v in sig.items()}, fig_dir)))
    if (folder / "trace_run0.csv").is_file():
        per: dict[str, list[dict[str, str]]] = {}
        for r in _rows(folder / "trace_run0.csv"):
            per.setdefault(_label(r), []).append(r)
        pick = next((k for k in ("MDTS", "MDTS-L", "KF", "UADT") if k in per), next(iter(per), None))
        if pick is not None:
            rows = per[pick]
            col = {k: np.array([_num(r[k]) for r in rows]) for k in ("time_s", "true_t", "perceived_t", "perceived_sigma", "command")}
            made.append((f"Flow pipe of run 0 ({pick})", figures.flow_pipe(
                col["time_s"], col["true_t"], col["perceived_t"], col["perceived_sigma"], col["command"], pick, fig_dir)))
    if (folder / "tradeoff.csv").is_file():
        rows = _rows(folder / "tradeoff.csv")
        conv = [{k: (None if v == "" else (v if k in ("approach", "detector", "parameter") else float(v))) for k, v in r.items()} for r in rows]
        made.append(("Detector trade-off", figures.tradeoff_figure(conv, fig_dir)))
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    lines = [f"# Results: {folder.name}", ""]
    table = _summary_table(summary)
    if table:
        lines += ["## Summary", "", *table, ""]
    lines += ["## Figures", ""]
    for title, png in made:
        lines += [f"### {title}", "", f"![{title}](figures/{png.name})", ""]
    out = folder / "report.md"
    out.write_text("\n".join(lines), encoding="utf-8")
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
