"""``twinbench.api``: the CLI's code paths from Python — the same folder, tables, comparison, figures."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench import api, cli
from twinbench.analysis import compare
from twinbench.core.errors import TwinbenchError

sys.path.insert(0, str(Path(__file__).parent))
from conftest import experiment_text

EXPERIMENT = {
    "name": "api-test",
    "runs": 3,
    "seed": 5,
    "duration_s": 300.0,
    "approaches": ["PT", "UAPT", "MDTS"],
    "detectors": ["nis"],
    "plant": {"preset": "paper"},
}
TOML = experiment_text(**EXPERIMENT)
DATA_FILES = ("switch_errors.csv", "uncertainty.csv", "runs.csv", "trace_run0.csv", "summary.json", "detections.csv")


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("api")
    (tmp / "exp.toml").write_text(TOML, encoding="utf-8")
    assert cli.main(["run", str(tmp / "exp.toml"), "--runs", "4", "--out", str(tmp / "cli"), "--quiet"]) == 0
    res = api.run(EXPERIMENT, runs=4, out=tmp / "api")
    assert res.folder == tmp / "api"
    return tmp / "cli", tmp / "api"


def test_run_writes_the_folder_twinbench_run_writes(folders: tuple[Path, Path]) -> None:
    cli_dir, api_dir = folders
    for name in DATA_FILES:
        if (cli_dir / name).exists() or (api_dir / name).exists():
            assert (api_dir / name).read_bytes() == (cli_dir / name).read_bytes(), name
    m_cli, m_api = (json.loads((d / "manifest.json").read_text()) for d in folders)
    assert m_api["resolved"] == m_cli["resolved"] and m_api["seed_entropy"] == m_cli["seed_entropy"] == 5


def test_the_summary_table_is_summary_json(folders: tuple[Path, Path]) -> None:
    res = api.load(folders[1])
    t = res.table()
    summary = json.loads((folders[1] / "summary.json").read_text())
    m = summary["points"][0]["metrics"]
    assert list(t["label"]) == list(m["mean_abs_switch_error_c"])
    assert len(t) == 4  # PT (no model: no detector), UAPT, MDTS, MDTS/nis
    mdts = t.row("MDTS")
    assert mdts["mean_abs_switch_error_c"] == m["mean_abs_switch_error_c"]["MDTS"]["value"]
    assert [mdts["ci95_lo"], mdts["ci95_hi"]] == m["mean_abs_switch_error_c"]["MDTS"]["ci95"]
    assert mdts["rmse_c"] == m["rmse_c"]["MDTS"]["value"] and mdts["syncs_per_run"] == m["syncs_per_run"]["MDTS"]
    assert np.isnan(t.row("PT")["coverage_2sigma"])  # PT states no σ
    assert t["ci95_lo"].dtype == float and (t["ci95_lo"] <= t["mean_abs_switch_error_c"]).all()
    assert res.text().splitlines()[2].startswith("PT")  # the table `twinbench run` prints
    runs = res.runs()
    assert len(runs) == 4 * 4 and set(runs["approach"]) == {"PT", "UAPT", "MDTS"}
    assert "MDTS" in str(t) and t.to_dicts()[0]["label"] == "PT"


def test_compare_is_twinbench_compare(folders: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    c = api.compare(api.load(folders[1]), reference="MDTS", labels=["MDTS", "UAPT"], metrics=["rmse_c"])
    assert c.result == compare.compare([folders[1]], "MDTS", labels=["MDTS", "UAPT"], metrics=["rmse_c"])
    assert c.metrics == ("rmse_c",) and c.reference == "MDTS" and c.warnings == ()
    argv = ["compare", str(folders[1]), "--reference", "MDTS", "--labels", "MDTS,UAPT", "--metrics", "rmse_c"]
    for fmt in ("text", "latex"):
        assert cli.main([*argv, "--format", fmt]) == 0
        assert capsys.readouterr().out.rstrip("\n") == c.render(fmt)
    t = c.table("rmse_c")
    assert list(t["label"]) == ["MDTS", "UAPT"] and t.row("UAPT")["n_paired"] == 4
    # two folders of the same seed and set-up pair run by run
    both = api.compare(*folders, reference="cli:MDTS", metrics=["mean_abs_switch_error_c"])
    assert both.table().row("api:MDTS")["diff"] == 0.0
    with pytest.raises(TwinbenchError, match="not compared"):
        c.table("syncs")


def test_plot_is_twinbench_report(folders: tuple[Path, Path]) -> None:
    figs = api.plot(folders[1])
    assert figs and all(p.parent == folders[1] / "figures" for p in figs)
    assert {p.suffix for p in figs} >= {".png", ".svg"} and (folders[1] / "report.md").is_file()


def test_bad_input_is_the_clis_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(TwinbenchError, match="bogus"):
        api.run({**EXPERIMENT, "bogus": 1}, out=tmp_path / "x")
    with pytest.raises(TwinbenchError, match="runs=0"):
        api.run(EXPERIMENT, runs=0, out=tmp_path / "y")
    with pytest.raises(TwinbenchError, match="no such results folder"):
        api.load(tmp_path / "nothing")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    EXPERIMENT_COPY = json.loads(json.dumps(EXPERIMENT))
    with pytest.raises(TwinbenchError):
        api.run({**EXPERIMENT, "approaches": ["NOPE"]}, out=tmp_path / "z")
    assert json.loads(json.dumps(EXPERIMENT)) == EXPERIMENT_COPY  # the caller's dict is not touched
