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
    rc = main(["reproduce", "plants", "--plants", "water-tank", "--runs", "2", "--fault-runs", "1",
               "--front-runs", "1", "--mc-samples", "20", "--duration", "6", "--out", str(out), "--quiet"])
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
    assert json.loads((out / "summary.json").read_text())["rows"][0]["plant"] == "water-tank"
    assert "MDTS - UAPT" in capsys.readouterr().out


def test_unknown_plant_is_one_line(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["reproduce", "plants", "--plants", "moon-base", "--runs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "moon-base" in err[0]
