"""Paper-ready outputs: ``compare --format``, ``report`` of every folder kind, figure elements."""

from __future__ import annotations

import csv
import io
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.analysis import compare
from twinbench.output import figures, report

sys.path.insert(0, str(Path(__file__).parent))
from conftest import experiment_text

# ---------------------------------------------------------------------------------------------
# synthetic results folders, one per kind (the structure each command writes; tiny)


def _runs_folder(path: Path) -> Path:
    path.mkdir()
    rng = np.random.default_rng(1)
    lines = ["approach,detector,run,seed,mean_abs_switch_error_c,switches,syncs,coverage_2sigma,rmse_c,alarm_time_s"]
    for app, mu in (("MDTS", 0.13), ("KF", 0.09), ("my_est", 0.2)):
        for run in range(8):
            e = mu + 0.01 * rng.standard_normal()
            lines.append(f"{app},none,{run},0,{e},8.0,17.0,0.95,{e * 1.1},")
    (path / "runs.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    metrics = {"mean_abs_switch_error_c": {a: {"value": 0.1, "ci95": [0.09, 0.11]} for a in ("MDTS", "KF", "my_est")}}
    (path / "summary.json").write_text(
        json.dumps({"experiment": "x", "points": [], "metrics": metrics}), encoding="utf-8"
    )
    return path


def _nominal_folder(path: Path) -> Path:
    path.mkdir()
    rng = np.random.default_rng(2)
    se = ["approach,run,switch,time_s,perceived,actual,error"]
    un = ["approach,run,time_s,sigma_reading,sigma_model,sigma_fused"]
    tr = ["approach,detector,time_s,true_t,perceived_t,perceived_sigma,command,reading"]
    for app in ("UAPT", "MDTS"):
        for k in range(6):
            se.append(f"{app},0,{k},{k * 3},35,35,{rng.normal(0, 0.1)}")
        for t in range(40):
            un.append(f"{app},0,{t * 3},0.204,{'' if app == 'UAPT' else 0.01 * t},{'' if app == 'UAPT' else 0.005 * t}")
            tr.append(f"{app},none,{t * 3},{20 + t * 0.5},{20 + t * 0.5 + rng.normal(0, 0.05)},0.1,{t % 2},20")
    (path / "switch_errors.csv").write_text("\n".join(se) + "\n", encoding="utf-8")
    (path / "uncertainty.csv").write_text("\n".join(un) + "\n", encoding="utf-8")
    (path / "trace_run0.csv").write_text("\n".join(tr) + "\n", encoding="utf-8")
    approaches = {
        a: {
            "mean_abs_switch_error_c": {"value": 0.13, "ci95": [0.124, 0.135]},
            "median_abs_switch_error_c": 0.12,
            "coverage_2sigma": 0.95,
            "syncs_per_run": 17.0,
            "final_twin_sigma_t_c": 0.29,
        }
        for a in ("UAPT", "MDTS")
    }
    (path / "summary.json").write_text(json.dumps({"approaches": approaches}), encoding="utf-8")
    return path


def _failure_folder(path: Path) -> Path:
    path.mkdir()
    det = {
        "runs": 4,
        "detected_within_deadline": 4,
        "missed": 0,
        "alarms_before_fault": 0,
        "deadline_s": 300.0,
        "latency_median_s": 15.0,
        "latency_mean_s": 15.0,
        "latency_range_s": [15.0, 15.0],
        "max_true_t_after_fault_c": 39.5,
        "final_true_t_mean_c": 21.0,
        "heater_energy_after_fault_kj_mean": 1.5,
    }
    fa = {
        "false_alarms": 0,
        "hours_monitored": 2.78,
        "false_alarms_per_hour": 0.0,
        "mean_run_length_h": None,
        "mean_run_length_lower_bound_h": 2.78,
    }
    summary = {"reference": {"MDTS/nis": det}, "none": {"MDTS/nis": fa}, "small": {"MDTS/nis": det}, "tradeoff": []}
    (path / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    (path / "tradeoff.csv").write_text(
        "approach,detector,parameter,value,false_alarms_per_hour,latency_median_s,detected,missed,alarms_before_fault,runs\n"
        "MDTS,nis,gate,4.0,0.0,9.0,2,0,0,2\nMDTS,nis,gate,6.6,0.0,9.0,2,0,0,2\n"
        "MDTS,cusum,h,8.0,45.0,,0,0,2,2\n",
        encoding="utf-8",
    )
    (path / "failure.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    return path


def _uncertainty_folder(path: Path) -> Path:
    path.mkdir()
    cal = {
        "sigma_at_end_c": {"paper": 2.519, "paper_without_dt2": 0.0706, "linear": 0.385, "mc": 0.41},
        "sigma_max_c": {"paper": 2.519, "linear": 0.73, "mc": 0.757},
        "coverage_vs_mc": {"paper": 0.93, "linear": 0.956},
        "coverage_vs_truth": {"paper": 0.94, "linear": 0.999, "mc": 0.999},
    }
    summary = {"calibration": cal, "ablation": [], "findings": ["linear matches MC"]}
    (path / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    (path / "ablation.csv").write_text(
        "table,approach,reliability_limit_c,runs,mean_abs_switch_error_c,ci95_lo,ci95_hi,median_abs_switch_error_c,"
        "switches_per_run,syncs_per_run,coverage_2sigma,nis_mean,sigma_model_max_c\n"
        "ablation,MDTS,0.3,4,0.132,0.106,0.159,0.126,8,17,0.945,0.655,0.3\n"
        "sweep,MDTS-L,0.1,4,0.085,0.074,0.0997,0.074,8,826,0.93,1.02,0.25\n",
        encoding="utf-8",
    )
    return path


def _tradeoff_folder(path: Path) -> Path:
    path.mkdir()
    head = (
        "semantics,approach,parameter,value,syncs_per_hour,mean_abs_switch_error_c,ci_lo,ci_hi,rmse_c,rmse_ci_lo,"
        "rmse_ci_hi,coverage_2sigma,runs,readings_per_hour"
    )
    rows = [head]
    for v, s in ((0.1, 500.0), (0.3, 20.0), (0.6, 5.0)):
        rows.append(
            f"paper,MDTS,reliability_limit_c,{v},{s},{0.1 + v / 10},{0.09 + v / 10},{0.11 + v / 10},0.13,0.12,0.14,0.95,4,1200"
        )
    rows.append("paper,BKF,none,,1200,0.09,0.085,0.095,0.11,0.10,0.12,0.95,4,1200")
    rows.append("paper,UADT,none,,0,0.27,0.27,0.27,0.3,0.3,0.3,0.94,4,0")
    (path / "front.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    (path / "summary.json").write_text(json.dumps({"front": [], "matched": [], "notes": []}), encoding="utf-8")
    return path


def _replay_folder(path: Path) -> Path:
    path.mkdir()
    res = [
        {
            "approach": "MDTS",
            "detector": "nis",
            "threshold_name": "gate",
            "threshold": 6.63,
            "setting_clean": True,
            "resets": 87,
            "alarms": 2,
            "openings": [{"opening": 1, "latency_s": 13.0}, {"opening": 2, "latency_s": None}],
            "false_alarms": 0,
            "false_alarms_per_hour": 0.0,
        }
    ]
    summary = {"recording": "/x/lid.csv", "n_samples": 467, "preset": "incubator-2021", "results": res}
    (path / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    (path / "events.csv").write_text("event,kind,time_s\n1,open,659\n2,close,719\n", encoding="utf-8")
    (path / "alarms.csv").write_text("approach,detector,time_s\nMDTS,nis,672\n", encoding="utf-8")
    (path / "replay.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    return path


MAKERS = {
    "run": _runs_folder,
    "nominal": _nominal_folder,
    "failure": _failure_folder,
    "uncertainty": _uncertainty_folder,
    "tradeoff": _tradeoff_folder,
    "replay": _replay_folder,
}


# ---------------------------------------------------------------------------------------------
# compare --format


@pytest.fixture
def runs_folder(tmp_path):
    return _runs_folder(tmp_path / "nominal")


def test_decimals_follow_the_ci_width():
    assert compare.decimals_for(0.1244, 0.1346) == 3  # width 0.0102: two significant figures
    assert compare.decimals_for(0.0, 0.0081) == 4
    assert compare.decimals_for(10.0, 12.0) == 1
    assert compare.decimals_for(10.0, 30.0) == 0
    assert compare.decimals_for(0.27, 0.27) == 4  # zero width: the default
    assert compare.decimals_for(0.2717212202927825, 0.2717212202927826) == 4  # zero up to rounding
    assert compare.decimals_for(float("nan"), 1.0, default=2) == 2


@pytest.mark.parametrize("fmt", compare.FORMATS)
def test_every_format_prints(runs_folder, capsys, fmt):
    assert cli.main(["compare", str(runs_folder), "--reference", "MDTS", "--format", fmt]) == 0
    text = capsys.readouterr().out
    result = compare.compare([runs_folder], "MDTS")
    if fmt == "text":
        assert text.strip() == compare.table(result)
    elif fmt == "markdown":
        assert "| label | mean | 95% CI | diff vs ref | diff 95% CI | n |" in text
        assert "| MDTS |" in text and "(ref)" in text
    elif fmt == "latex":
        for needle in (
            "\\begin{tabular}",
            "\\toprule",
            "\\midrule",
            "\\bottomrule",
            "\\end{table}",
            "my\\_est",
            "$\\Delta$ vs MDTS",
        ):
            assert needle in text
        assert text.count("\\midrule") == sum(1 for k in result if k != "reference")
        row = next(line for line in text.splitlines() if line.strip().startswith("KF &"))
        cells = [c.strip() for c in row.rstrip("\\ ").split("&")]
        block = result["mean_abs_switch_error_c"]  # type: ignore[index]
        r = block["KF"]
        # one number of decimals per column: the finest any row's CI needs (two significant figures)
        nd = max(compare.decimals_for(*x["ci95"], -1) for x in block.values())
        dnd = max(compare.decimals_for(*x["diff_ci95"], -1) for x in block.values() if "diff_ci95" in x)
        assert cells[1] == f"{r['mean']:.{nd}f}".replace("-", "$-$") and cells[3] == f"{r['diff']:.{dnd}f}".replace(
            "-", "$-$"
        )
        assert cells[2].startswith("[") and cells[4].startswith("[")
    elif fmt == "csv":
        rows = list(csv.DictReader(io.StringIO(text)))
        assert tuple(rows[0]) == compare.CSV_COLUMNS
        kf = next(r for r in rows if r["metric"] == "rmse_c" and r["label"] == "KF")
        assert float(kf["mean"]) == pytest.approx(result["rmse_c"]["KF"]["mean"])  # type: ignore[index]
        assert float(kf["diff"]) == pytest.approx(result["rmse_c"]["KF"]["diff"])  # type: ignore[index]
        ref = next(r for r in rows if r["metric"] == "rmse_c" and r["label"] == "MDTS")
        assert ref["diff"] == "" and ref["reference"] == "MDTS"
    else:
        assert json.loads(text)["mean_abs_switch_error_c"]["KF"]["n_paired"] == 8


def test_json_option_still_writes_a_file(runs_folder, tmp_path, capsys):
    out = tmp_path / "c.json"
    assert cli.main(["compare", str(runs_folder), "--json", str(out), "--format", "markdown"]) == 0
    assert "| label |" in capsys.readouterr().out
    assert json.loads(out.read_text(encoding="utf-8"))["reference"] == "MDTS"


def test_unknown_format_is_one_line(runs_folder, capsys):
    assert cli.main(["compare", str(runs_folder), "--format", "docx"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--format" in err[0] and "docx" in err[0]


def test_latex_escapes_specials():
    assert compare.tex_escape("a_b&c%d#e$f") == r"a\_b\&c\%d\#e\$f"


# ---------------------------------------------------------------------------------------------
# report: every folder kind, columns explained


def _table_headers(md: str) -> list[str]:
    """The header cells of every Markdown table in ``md``."""
    lines = md.splitlines()
    out = []
    for i, line in enumerate(lines[:-1]):
        if line.startswith("| ") and lines[i + 1].startswith("|---"):
            out += [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line)[1:-1]]
    return out


@pytest.mark.parametrize("kind", list(MAKERS))
def test_report_of_every_kind(tmp_path, capsys, kind):
    folder = MAKERS[kind](tmp_path / kind)
    assert cli.main(["report", str(folder)]) == 0
    capsys.readouterr()
    md = (folder / "report.md").read_text(encoding="utf-8")
    assert f"Kind: `{kind}`" in md
    heads = _table_headers(md)
    assert heads, "a report with no table"
    explained = set(re.findall(r"^- \*\*(.+?)\*\*:", md, flags=re.M))
    missing = {h for h in heads if re.sub(r"opening \d+", "opening k", h) not in explained}
    assert not missing, f"columns without an explanation: {missing}"
    for png in re.findall(r"\]\(([^)]+\.png)\)", md):
        assert (folder / png).is_file(), png
    expected = {
        "nominal": {"figures/switch_errors.png", "figures/uncertainties.png", "figures/flow_pipe.png"},
        "run": {"figures/paired_differences.png"},  # the forest plot of compare's paired differences
        "failure": {"figures/detector_tradeoff.png", "failure.png"},
        "uncertainty": set(),
        "tradeoff": {"figures/tradeoff_front.png"},
        "replay": {"replay.png"},
    }[kind]
    assert expected <= set(re.findall(r"\]\(([^)]+\.png)\)", md))
    if kind == "failure":
        for cli_col in ("`early`", "`maxT`", "`E kJ`", "`lat med`", "`FA/h`"):
            assert cli_col in md


def test_report_paper_style_writes_vector_figures(tmp_path, capsys):
    folder = _nominal_folder(tmp_path / "nominal")
    assert cli.main(["report", str(folder), "--style", "paper"]) == 0
    capsys.readouterr()
    for stem in ("switch_errors", "uncertainties", "flow_pipe"):
        assert (folder / "figures" / f"{stem}.pdf").read_bytes()[:5] == b"%PDF-"
        assert (folder / "figures" / f"{stem}.svg").is_file()


def test_docs_explain_every_report_column():
    page = (Path(__file__).resolve().parents[1] / "docs" / "results.md").read_text(encoding="utf-8")
    for cols in report.COLUMN_DOCS.values():
        for name, _ in cols:
            assert f"**{name}**" in page, name


# ---------------------------------------------------------------------------------------------
# figures: labels with units, a legend entry per series, nothing outside the frame

UNITLESS = {"heater", "heater on"}


def _check(fig) -> None:  # type: ignore[no-untyped-def]
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    legend_texts = {t.get_text() for ax in fig.axes for leg in [ax.get_legend()] if leg for t in leg.get_texts()}
    legend_texts |= {t.get_text() for leg in fig.legends for t in leg.get_texts()}
    for ax in fig.axes:
        for lab in (ax.get_xlabel(), ax.get_ylabel()):
            if lab and lab not in UNITLESS:
                assert re.search(r"\(.+\)", lab) or "per hour" in lab, f"axis label without a unit: {lab!r}"
        if ax.get_ylabel() == "" and ax.get_xlabel() == "" and not ax.get_xticklabels():
            continue
        for artist in [*ax.lines, *ax.collections, *ax.patches]:
            label = artist.get_label()
            if label and not label.startswith("_"):
                assert label in legend_texts, f"series {label!r} has no legend entry"
        box = ax.get_window_extent(r)
        for t in ax.texts:
            e = t.get_window_extent(r)
            assert box.x0 - 1 <= e.x0 and e.x1 <= box.x1 + 1 and box.y0 - 1 <= e.y0 and e.y1 <= box.y1 + 1, t.get_text()
        leg = ax.get_legend()
        if leg is not None and leg._bbox_to_anchor is None:  # placed inside the axes: must fit there
            e = leg.get_window_extent(r)
            assert box.x0 - 1 <= e.x0 and e.x1 <= box.x1 + 1 and box.y0 - 1 <= e.y0 and e.y1 <= box.y1 + 1


@pytest.fixture
def captured(monkeypatch):
    figs: list[object] = []
    real = figures._save

    def keep(fig, out, stem, style=figures.SCREEN):  # type: ignore[no-untyped-def]
        _check(fig)
        figs.append(stem)
        return real(fig, out, stem, style)

    monkeypatch.setattr(figures, "_save", keep)
    return figs


@pytest.mark.parametrize("style", ["screen", "paper"])
def test_figures_have_units_legends_and_stay_in_frame(tmp_path, captured, trace_factory, style):
    sty = figures.STYLES[style]
    rng = np.random.default_rng(0)
    figures.switch_error_violins({"MDTS": rng.normal(0, 0.1, 50), "KF": rng.normal(0, 0.05, 50)}, tmp_path, style=sty)
    figures.uncertainty_violins({"U′ (reading)": np.full(9, 0.2), "U (twin)": rng.random(9)}, tmp_path, style=sty)
    t = np.arange(0, 900, 3.0)
    figures.flow_pipe(
        t, 30 + np.sin(t / 100), 30 + np.sin(t / 100), np.full(t.size, 0.05), (t // 90) % 2, "MDTS", tmp_path, style=sty
    )
    rows = [
        {"approach": "MDTS", "detector": "nis", "false_alarms_per_hour": 0.0, "latency_median_s": 9.0},
        {"approach": "MDTS", "detector": "cusum", "false_alarms_per_hour": 40.0, "latency_median_s": None},
    ]
    figures.tradeoff_figure(rows, tmp_path, style=sty)
    cmd = ((t // 90) % 2).astype(np.int8)[None]
    pt = trace_factory(command=cmd, time_s=t, true_t=(30 + t / 100)[None])
    mdts = trace_factory(command=cmd, time_s=t, true_t=(30 - t / 200)[None], alarm_tick=np.array([205]))
    figures.failure_figure({"PT/none": pt, "MDTS/consistency": mdts}, 0, 600.0, tmp_path, style=sty)
    folder = _runs_folder(tmp_path / f"runs-{style}")
    block = compare.compare([folder], "MDTS")["mean_abs_switch_error_c"]
    figures.paired_forest(block, "MDTS", tmp_path, style=sty)  # type: ignore[arg-type]
    assert captured == [
        "switch_errors",
        "uncertainties",
        "flow_pipe",
        "detector_tradeoff",
        "failure",
        "paired_differences",
    ]


def test_the_forest_plot_draws_each_paired_difference_with_its_ci(tmp_path, monkeypatch):
    folder = _runs_folder(tmp_path / "runs")
    block = compare.compare([folder], "MDTS")["mean_abs_switch_error_c"]
    drawn: dict[str, tuple[float, float, float]] = {}

    def keep(fig, out, stem, style=figures.SCREEN):  # type: ignore[no-untyped-def]
        ax = fig.axes[0]
        at = {float(y): t.get_text() for y, t in zip(ax.get_yticks(), ax.get_yticklabels())}
        (bars,) = [c for c in ax.collections if len(c.get_segments())]
        for x, y, seg in zip(ax.lines[0].get_xdata(), ax.lines[0].get_ydata(), bars.get_segments()):
            drawn[at[float(y)]] = (float(x), float(min(seg[:, 0])), float(max(seg[:, 0])))
        return Path(out) / f"{stem}.png"

    monkeypatch.setattr(figures, "_save", keep)
    figures.paired_forest(block, "MDTS", tmp_path)  # type: ignore[arg-type]
    want = {k: (r["diff"], *r["diff_ci95"]) for k, r in block.items() if "diff" in r}  # type: ignore[union-attr]
    assert set(drawn) == set(want) == {"KF", "my_est"}
    for k in want:
        assert drawn[k] == pytest.approx(want[k])


def test_tradeoff_figure_keeps_a_never_detecting_detector(tmp_path, monkeypatch):
    seen: list[list[str]] = []
    real = figures._save

    def keep(fig, out, stem, style=figures.SCREEN):  # type: ignore[no-untyped-def]
        seen.append([t.get_text() for t in fig.axes[0].get_legend().get_texts()])
        return real(fig, out, stem, style)

    monkeypatch.setattr(figures, "_save", keep)
    rows = [{"approach": "MDTS", "detector": "cusum", "false_alarms_per_hour": 40.0, "latency_median_s": None}]
    figures.tradeoff_figure(rows, tmp_path)
    assert any("MDTS / cusum" in t for t in seen[0])


# ---------------------------------------------------------------------------------------------
# JSON Schemas of summary.json and manifest.json (shipped in twinbench.output.schemas)

TINY = experiment_text(
    name="tiny", runs=2, seed=1, duration_s=120.0, approaches=["PT", "MDTS", "BKF"], detectors=["nis"]
)


def _validate(folder: Path) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    from twinbench.output import schemas

    for name in schemas.NAMES:
        path = folder / f"{name}.json"
        if name == "manifest" and not path.is_file():
            continue  # the synthetic folders have no manifest
        jsonschema.validate(json.loads(path.read_text(encoding="utf-8")), schemas.load(name))


def test_schemas_are_valid_and_not_vacuous():
    jsonschema = pytest.importorskip("jsonschema")
    from twinbench.output import schemas

    for name in schemas.NAMES:
        jsonschema.Draft202012Validator.check_schema(schemas.load(name))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"points": 3, "approaches": []}, schemas.load("summary"))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"package": "twinbench"}, schemas.load("manifest"))


@pytest.mark.parametrize("kind", list(MAKERS))
def test_synthetic_folders_match_the_summary_schema(tmp_path, kind):
    _validate(MAKERS[kind](tmp_path / kind))


def test_real_folders_match_the_schemas(tmp_path, capsys):
    exp = tmp_path / "tiny.toml"
    exp.write_text(TINY, encoding="utf-8")
    assert cli.main(["run", str(exp), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    assert cli.main(["reproduce", "paper", "--runs", "2", "--out", str(tmp_path / "paper"), "--quiet"]) == 0
    capsys.readouterr()
    for name in ("run", "paper"):
        _validate(tmp_path / name)
        assert cli.main(["report", str(tmp_path / name)]) == 0
    assert "Kind: `run`" in (tmp_path / "run" / "report.md").read_text(encoding="utf-8")
    assert "Kind: `nominal`" in (tmp_path / "paper" / "report.md").read_text(encoding="utf-8")


def test_study_drawn_figures_take_the_paper_style(tmp_path):
    """failure, flow pipes and replay figures (drawn by their studies) in the paper style: PDF too."""
    from twinbench.output import figures as figs

    t = np.linspace(0.0, 100.0, 51)
    figs.flow_pipes_figure(t, 30 + 0.1 * t, {"linear": (30 + 0.1 * t, 0.1 + 0 * t)}, tmp_path, style=figs.PAPER)
    figs.replay_figure(
        t,
        30 + 0.1 * t,
        {"KF": (30 + 0.1 * t, 0.1 + 0 * t)},
        {"KF/nis": np.array([50.0])},
        ((20.0, 30.0),),
        tmp_path,
        style=figs.PAPER,
    )
    for stem in ("flow_pipes", "replay"):
        assert (tmp_path / f"{stem}.pdf").stat().st_size > 0 and (tmp_path / f"{stem}.svg").is_file()
