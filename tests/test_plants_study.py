"""``twinbench reproduce plants`` end to end at a tiny size, and ``twinbench list``."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from twinbench.cli import main


def test_list_shows_the_three_plants(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    plants = out.split("plants:\n", 1)[1].split("approaches:", 1)[0]
    for name in ("incubator", "water-tank", "three-tank"):
        assert f"  {name}" in plants
    assert "plants" in out.split("studies", 1)[1]


def test_reproduce_plants_writes_every_table(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "p"
    rc = main(
        [
            "reproduce",
            "plants",
            "--plants",
            "water-tank",
            "--runs",
            "2",
            "--fault-runs",
            "1",
            "--front-runs",
            "1",
            "--mc-samples",
            "20",
            "--duration",
            "6",
            "--style",
            "paper",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    rows = list(csv.DictReader((out / "plants.csv").open()))
    assert [r["approach"] for r in rows] == ["PT", "UAPT", "UADT", "MDTS", "UADT-L", "MDTS-L", "EKF", "UKF"]
    assert all(float(r["mean_abs_switch_error"]) > 0 for r in rows)
    faults = list(csv.DictReader((out / "faults.csv").open()))
    assert {f["fault"] for f in faults} == {"leak", "clogged-drain", "stuck-valve"}
    assert {f["detector"] for f in faults} == {"consistency", "nis", "cusum"}
    cov = list(csv.DictReader((out / "coverage.csv").open()))
    assert 0.0 <= float(cov[0]["coverage_linear_2sigma"]) <= 1.0
    assert (out / "plant_water-tank.png").stat().st_size > 0
    assert (out / "plant_water-tank.pdf").stat().st_size > 0  # --style paper: vector
    assert json.loads((out / "summary.json").read_text())["rows"][0]["plant"] == "water-tank"
    assert "MDTS - UAPT" in capsys.readouterr().out
    # the folder's report and its schemas
    assert main(["report", str(out)]) == 0
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "Kind: `plants`" in md and "mean_abs_switch_error" in md and "plant_water-tank.png" in md
    jsonschema = __import__("pytest").importorskip("jsonschema")
    from twinbench.output import schemas

    for name in schemas.NAMES:
        jsonschema.validate(json.loads((out / f"{name}.json").read_text(encoding="utf-8")), schemas.load(name))


def test_unknown_plant_is_one_line(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["reproduce", "plants", "--plants", "moon-base", "--runs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "moon-base" in err[0]


def test_a_plug_in_plant_runs_without_editing_twinbench(tmp_path: Path, cup_plugin: str, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "p"
    rc = main(
        [
            "reproduce",
            "plants",
            "--plants",
            cup_plugin,
            "--runs",
            "2",
            "--fault-runs",
            "0",
            "--front-runs",
            "0",
            "--mc-samples",
            "0",
            "--duration",
            "60",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0, capsys.readouterr().err
    rows = list(csv.DictReader((out / "plants.csv").open()))
    assert {r["plant"] for r in rows} == {cup_plugin} and len(rows) == 8
    assert float(rows[3]["syncs_per_h"]) > 0  # MDTS resets on the plug-in plant


def test_a_broken_plug_in_plant_is_one_line(tmp_path: Path, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "badplant.py").write_text("def cup():\n    return 42\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert main(["reproduce", "plants", "--plants", "badplant:cup", "--runs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "badplant:cup" in err[0] and "PlantModel" in err[0]


def test_approaches_choose_the_rows_and_the_fault_figure_marks_onset_and_alarms(
    tmp_path: Path, capsys, monkeypatch
) -> None:  # type: ignore[no-untyped-def]
    from twinbench.output import figures

    drawn: dict[str, object] = {}
    real = figures._save

    def keep(fig, out, stem, style=figures.SCREEN):  # type: ignore[no-untyped-def]
        drawn[stem] = {ln.get_label(): ln for ax in fig.axes for ln in ax.lines}
        return real(fig, out, stem, style)

    monkeypatch.setattr(figures, "_save", keep)
    out = tmp_path / "p"
    argv = ["reproduce", "plants", "--plants", "water-tank", "--runs", "2", "--fault-runs", "1", "--front-runs", "0"]
    argv += ["--mc-samples", "0", "--duration", "6", "--approaches", "pt,MDTS", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    rows = list(csv.DictReader((out / "plants.csv").open()))
    assert [r["approach"] for r in rows] == ["PT", "MDTS"]
    assert {f["approach"] for f in csv.DictReader((out / "faults.csv").open())} == {"MDTS"}
    assert (out / "paired.csv").read_text() == ""  # MDTS - UAPT and the EKF pairs need approaches left out
    assert (out / "fault_water-tank.png").stat().st_size > 0
    lines = drawn["fault_water-tank"]
    assert [k for k in lines if k.startswith("fault onset")] == ["fault onset at 3 s"]
    assert {k.split(":")[0] for k in lines if k.endswith(": perceived")} == {
        f"MDTS/{d}" for d in ("consistency", "nis", "cusum")
    }
    capsys.readouterr()
    assert main(["report", str(out)]) == 0  # the empty tables of the parts left out are no table
    assert "fault_water-tank.png" in (out / "report.md").read_text(encoding="utf-8")
