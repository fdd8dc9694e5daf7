"""One style across the figures, fault and alarm marks, --approaches, and study folders in compare/report.

Synthetic folders and traces (no simulation): the figures' artists are read back from matplotlib.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.colors
import numpy as np
import pytest
from tests.test_outputs import MAKERS, _nominal_folder, _runs_folder

from twinbench import cli
from twinbench.output import figures

TO_RGB = matplotlib.colors.to_rgb


@pytest.fixture
def drawn(monkeypatch: pytest.MonkeyPatch) -> dict[str, object]:
    """stem -> the figure, for every figure saved (the files are not written)."""
    figs: dict[str, object] = {}

    def keep(fig, out, stem, style=figures.SCREEN):  # type: ignore[no-untyped-def]
        figs[stem] = fig
        return Path(out) / f"{stem}.png"

    monkeypatch.setattr(figures, "_save", keep)
    return figs


def _lines(fig: object) -> dict[str, object]:
    return {ln.get_label(): ln for ax in fig.axes for ln in ax.lines}  # type: ignore[attr-defined]


def _legend_texts(fig: object) -> set[str]:
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]  # type: ignore[attr-defined]
    return {t.get_text() for leg in legends for t in leg.get_texts()}


def _traces(trace_factory):  # type: ignore[no-untyped-def]
    t = np.arange(0, 900, 3.0)
    cmd = ((t // 90) % 2).astype(np.int8)[None]
    pt = trace_factory(command=cmd, time_s=t, true_t=(30 + t / 100)[None])
    mdts = trace_factory(command=cmd, time_s=t, true_t=(30 - t / 200)[None], alarm_tick=np.array([205]))
    return t, pt, mdts


def test_an_approach_has_one_colour_in_every_figure(tmp_path, drawn, trace_factory):
    t, pt, mdts = _traces(trace_factory)
    figures.failure_figure({"PT/none": pt, "MDTS/consistency": mdts}, 0, 600.0, tmp_path)
    figures.flow_pipe(t, 30 + 0 * t, 30 + 0 * t, np.full(t.size, 0.05), (t // 90) % 2, "MDTS", tmp_path)
    rng = np.random.default_rng(0)
    figures.switch_error_violins({"PT": rng.normal(0, 0.2, 30), "MDTS": rng.normal(0, 0.1, 30)}, tmp_path)
    rows = [
        {"approach": "MDTS", "detector": "nis", "false_alarms_per_hour": 0.1, "latency_median_s": 9.0},
        {"approach": "MDTS", "detector": "cusum", "false_alarms_per_hour": 1.0, "latency_median_s": 5.0},
    ]
    figures.tradeoff_figure(rows, tmp_path)
    mdts_c = TO_RGB(figures.APPROACH_COLORS["MDTS"])
    assert TO_RGB(_lines(drawn["failure"])["MDTS/consistency: true T"].get_color()) == mdts_c
    assert TO_RGB(_lines(drawn["flow_pipe"])["MDTS: perceived T"].get_color()) == mdts_c
    bodies = drawn["switch_errors"].axes[0].collections  # type: ignore[attr-defined]
    assert [TO_RGB(b.get_facecolor()[0][:3]) for b in bodies[:2]] == [TO_RGB(figures.APPROACH_COLORS["PT"]), mdts_c]
    trade = _lines(drawn["detector_tradeoff"])
    assert TO_RGB(trade["MDTS / nis"].get_color()) == TO_RGB(trade["MDTS / cusum"].get_color()) == mdts_c
    assert trade["MDTS / nis"].get_linestyle() != trade["MDTS / cusum"].get_linestyle()  # the detector's style
    assert TO_RGB(_lines(drawn["flow_pipe"])["true T"].get_color()) == TO_RGB(figures.TRUTH_COLOR)
    assert (
        figures.approach_color("DIR:MDTS/nis")
        == figures.approach_color("MDTS (consistency)")
        == figures.APPROACH_COLORS["MDTS"]
    )
    assert figures.approach_color("my_plugin") == figures.approach_color("my_plugin")  # stable, from the name


def test_fault_onset_and_first_alarm_are_marked_and_in_the_legend(tmp_path, drawn, trace_factory):
    t, pt, mdts = _traces(trace_factory)
    figures.failure_figure({"PT/none": pt, "MDTS/consistency": mdts}, 0, 600.0, tmp_path)
    figures.flow_pipe(
        t, 30 + 0 * t, 30 + 0 * t, np.full(t.size, 0.05), (t // 90) % 2, "MDTS", tmp_path, fault_s=600.0, alarm_s=615.0
    )
    for stem, alarm_at in (("failure", float(t[205])), ("flow_pipe", 615.0)):
        lines = _lines(drawn[stem])
        (fault,) = [ln for k, ln in lines.items() if k.startswith("fault onset")]
        assert list(fault.get_xdata()) == [600.0, 600.0]
        (alarm,) = [ln for k, ln in lines.items() if k.startswith("MDTS") and "first alarm" in k]
        assert list(alarm.get_xdata()) == [alarm_at]
        assert TO_RGB(alarm.get_color()) == TO_RGB(figures.APPROACH_COLORS["MDTS"])
        assert {fault.get_label(), alarm.get_label()} <= _legend_texts(drawn[stem])
    assert not any("alarm" in k for k in _lines(drawn["failure"]) if k.startswith("PT"))  # PT never alarms


def _fault_run_folder(path: Path) -> Path:
    """A run folder of a faulty experiment: runs.csv with an alarm, trace_run0.csv, the manifest's fault."""
    _runs_folder(path)
    runs = (path / "runs.csv").read_text(encoding="utf-8").splitlines()
    runs.append("MDTS,consistency,0,0,0.2,8.0,17.0,0.95,0.2,612")
    (path / "runs.csv").write_text("\n".join(runs) + "\n", encoding="utf-8")
    tr = ["approach,detector,time_s,true_t,perceived_t,perceived_sigma,command,reading"]
    for app, det in (("KF", "none"), ("MDTS", "consistency")):
        tr += [f"{app},{det},{k * 3},{30 + k * 0.01},{30 + k * 0.01},0.1,{k % 2},30" for k in range(300)]
    (path / "trace_run0.csv").write_text("\n".join(tr) + "\n", encoding="utf-8")
    fault = {"start_s": 600.0, "g_box_factor": 8.1}
    manifest = {"resolved": [{"scenario": {"faults": [fault]}}], "seed_entropy": 0}
    (path / "manifest.json").write_text(json.dumps(manifest), encoding="utf-8")
    return path


def test_report_flow_pipe_of_a_faulty_run_marks_fault_and_alarm(tmp_path, drawn, capsys):
    folder = _fault_run_folder(tmp_path / "run")
    assert cli.main(["report", str(folder)]) == 0
    lines = _lines(drawn["flow_pipe"])
    assert [ln.get_xdata()[0] for k, ln in lines.items() if k.startswith("fault onset")] == [600.0]
    assert [ln.get_xdata()[0] for k, ln in lines.items() if k.startswith("MDTS/consistency: first alarm")] == [612.0]


def test_report_approaches_draws_only_those(tmp_path, drawn, capsys):
    folder = _nominal_folder(tmp_path / "nominal")
    assert cli.main(["report", str(folder), "--approaches", "mdts"]) == 0
    ticks = [t.get_text() for t in drawn["switch_errors"].axes[0].get_xticklabels()]  # type: ignore[attr-defined]
    assert ticks == ["MDTS"]
    assert "MDTS: perceived T" in _lines(drawn["flow_pipe"])
    md = (folder / "report.md").read_text(encoding="utf-8")
    assert "UAPT" in md  # the tables keep every approach
    drawn.clear()
    assert cli.main(["report", str(folder), "--approaches", "UAPT"]) == 0
    ticks = [t.get_text() for t in drawn["switch_errors"].axes[0].get_xticklabels()]  # type: ignore[attr-defined]
    assert ticks == ["UAPT"]
    run = _runs_folder(tmp_path / "runs")
    drawn.clear()
    assert cli.main(["report", str(run), "--approaches", "MDTS,KF"]) == 0
    ticks = [t.get_text() for t in drawn["paired_differences"].axes[0].get_yticklabels()]  # type: ignore[attr-defined]
    assert ticks == ["KF"]  # against MDTS; my_est left out


@pytest.mark.parametrize(
    "argv",
    [
        ["report", "{nominal}", "--approaches", "FOO"],
        ["reproduce", "figures", "--approaches", "PT,FOO"],
        ["reproduce", "failure", "--approaches", "FOO"],
        ["reproduce", "plants", "--approaches", "FOO"],
        ["reproduce", "tradeoff", "--approaches", "FOO"],
        ["reproduce", "uncertainty", "--approaches", "FOO"],
        ["reproduce", "failure", "--approaches", "PT,pt"],
    ],
)
def test_unknown_approach_is_one_line_exit_2(tmp_path, capsys, argv):
    folder = _nominal_folder(tmp_path / "nominal")
    argv = [a.replace("{nominal}", str(folder)) for a in argv] + ["--out", str(tmp_path / "o")] * (argv[0] != "report")
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "FOO" in err[0] or "twice" in err[0]
    assert "--approaches" in err[0] or "approach" in err[0]
    assert not (tmp_path / "o").exists() and not (folder / "report.md").exists()


@pytest.mark.parametrize("kind,command", [("failure", "reproduce failure"), ("replay", "replay")])
def test_compare_refuses_a_study_folder_in_one_line_and_report_reads_it(tmp_path, capsys, kind, command):
    folder = MAKERS[kind](tmp_path / kind)
    assert cli.main(["compare", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"'{command}' folder" in err[0] and "runs.csv" in err[0] and "twinbench report" in err[0]
    assert cli.main(["report", str(folder)]) == 0
    assert f"Kind: `{kind}`" in (folder / "report.md").read_text(encoding="utf-8")
