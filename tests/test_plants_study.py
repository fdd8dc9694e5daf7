"""``twinbench reproduce plants`` end to end at a tiny size, and ``twinbench list``."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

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
    jsonschema = pytest.importorskip("jsonschema")
    from twinbench.output import schemas

    for name in schemas.NAMES:
        jsonschema.validate(json.loads((out / f"{name}.json").read_text(encoding="utf-8")), schemas.load(name))
    jsonschema.validate(json.loads((out / "water-tank" / "manifest.json").read_text()), schemas.load("manifest"))


def test_a_plants_folder_is_compared_plant_by_plant(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "p"
    args = ["--plants", "water-tank", "--runs", "3", "--fault-runs", "0", "--front-runs", "0", "--mc-samples", "0"]
    assert main(["reproduce", "plants", *args, "--duration", "6", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    # the parent holds no runs: a one-line pointer to the plant's own folder
    assert main(["compare", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"twinbench compare {out / 'water-tank'}" in err
    # the plant's folder pairs the same runs as the study's paired rows: MDTS - UAPT to 1e-12
    assert main(["compare", str(out / "water-tank"), "--reference", "UAPT", "--format", "json"]) == 0
    got = json.loads(capsys.readouterr().out)
    # (the JSON's metric → label → figures; a plant model's metrics in its own unit, m)
    row = got["mean_abs_switch_error_c"]["MDTS"]
    paired = json.loads((out / "summary.json").read_text())["paired"]
    want = next(r for r in paired if r["difference"] == "MDTS - UAPT")
    assert row["n"] == row["n_paired"] == 3
    assert row["diff"] == pytest.approx(want["mean"], rel=1e-12)
    assert row["diff_ci95"] == pytest.approx([want["ci95_lo"], want["ci95_hi"]], rel=1e-12)
    rows = list(csv.DictReader((out / "water-tank" / "runs.csv").open()))
    assert [r["approach"] for r in rows[::3]] == ["PT", "UAPT", "UADT", "MDTS", "UADT-L", "MDTS-L", "EKF", "UKF"]
    assert main(["report", str(out / "water-tank")]) == 0
    assert "(m)" in (out / "water-tank" / "report.md").read_text(encoding="utf-8")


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
