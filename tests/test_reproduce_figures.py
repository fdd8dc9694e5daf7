"""``twinbench reproduce figures``: every data figure of the paper, its data, captions and numbering.

The command runs once, in-process, on 2 runs of 900 s (seed 0); the tests read the CSVs written
beside the figures (never the pixels) and check them against what each figure claims: DT's curve
is UADT's twin mean until their controllers decide differently, UAPT's σ is the averaged pair's,
MDTS's μ lies below both of its sources, the violins' run 0 is the single-run figures' run, the
failure run alarms and turns the heater off. The figure numbers are checked against the paper's
LaTeX source when it is beside the repository (``../shared/paper/``).
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import re
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.output import results
from twinbench.studies import figures

PAPER = Path(__file__).resolve().parents[1].parent / "shared" / "paper" / "000_07c67e3ca2affb47.txt"
EXPECTED = (3, 4, 5, 6, 7, 9, 11, 12, 13)
SIGMA_PAIR = 0.5 / math.sqrt(3.0) / math.sqrt(2.0)
"""σ of the average of two DS18S20 readings, each uniform ± 0.5 °C (paper Sec. 4.1: 0.204)."""

pytestmark = pytest.mark.usefixtures("one_numba_thread")


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory, one_numba_thread: None) -> Path:
    out = tmp_path_factory.mktemp("figures") / "res"
    code, _, err = _main(["reproduce", "figures", "--runs", "2", "--duration", "900", "--out", str(out), "--quiet"])
    assert code == 0, err
    assert err == ""
    return out


def table(path: Path) -> dict[str, np.ndarray]:
    """A CSV's columns as float arrays (empty fields: NaN), text columns kept as text."""
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert rows, f"{path.name} has no rows"
    cols: dict[str, np.ndarray] = {}
    for name in rows[0]:
        vals = [r[name] for r in rows]
        try:
            cols[name] = np.array([float(v) if v != "" else np.nan for v in vals])
        except ValueError:
            cols[name] = np.array(vals)
    return cols


def latex_figure_numbers(text: str) -> dict[str, int]:
    """``\\label`` -> number of every figure of a LaTeX source: one counter for figure, figure* and
    wrapfigure, in the order the environments begin."""
    out: dict[str, int] = {}
    n = 0
    for m in re.finditer(r"\\begin\{(figure\*?|wrapfigure)\}(.*?)\\end\{\1\}", text, flags=re.S):
        n += 1
        for label in re.findall(r"\\label\{([^}]*)\}", m.group(2)):
            out[label] = n
    return out


def test_every_figure_is_written(folder: Path) -> None:
    names = {p.name for p in folder.iterdir()}
    expected = {"captions.md", "index.csv", "manifest.json"}
    for f in figures.FIGURES:
        expected |= {f"{f.stem}.png", f"{f.stem}.svg", f"{f.stem}.csv"}
        assert re.fullmatch(rf"fig{f.number:02d}_[a-z0-9_]+", f.stem)
        assert (folder / f"{f.stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert names == expected
    assert tuple(f.number for f in figures.FIGURES) == EXPECTED
    assert not [p for p in folder.parent.iterdir() if ".twinbench-scratch-" in p.name]


def test_index_and_captions(folder: Path) -> None:
    idx = table(folder / "index.csv")
    assert tuple(int(v) for v in idx["figure"]) == EXPECTED
    assert [str(v) for v in idx["png"]] == [f"{f.stem}.png" for f in figures.FIGURES]
    text = (folder / "captions.md").read_text(encoding="utf-8")
    sections = re.split(r"^## ", text, flags=re.M)[1:]
    assert [int(re.match(r"Fig\. (\d+):", s).group(1)) for s in sections] == list(EXPECTED)  # type: ignore[union-attr]
    for s in sections:
        assert "Matches the paper:" in s and "Differs:" in s
        differs = s.split("Differs:")[1]
        bullets = [ln for ln in differs.splitlines() if ln.startswith("- ")]
        assert bullets
        for b in bullets:  # every difference says where it comes from
            assert "source:" in b or "docs/deviations.md" in b, b


@pytest.mark.skipif(
    not PAPER.exists(), reason="the paper's LaTeX source is not beside the repository (../shared/paper)"
)
def test_numbers_are_the_latex_sources() -> None:
    numbers = latex_figure_numbers(PAPER.read_text(encoding="utf-8"))
    for f in figures.FIGURES:
        assert numbers[f.label] == f.number, f.label
    for n, label in figures.NOT_DATA.items():
        assert numbers[label] == n
    assert sorted([f.number for f in figures.FIGURES] + list(figures.NOT_DATA)) == sorted(numbers.values())


def test_latex_numbering_rule() -> None:
    src = (
        "\\begin{wrapfigure}{r}{1cm}\\label{fig:a}\\end{wrapfigure} text "
        "\\begin{figure*}[t]\\caption{x}\\label{fig:b}\\end{figure*}"
        "\\begin{figure}\\label{fig:c}\\end{figure}"
    )
    assert latex_figure_numbers(src) == {"fig:a": 1, "fig:b": 2, "fig:c": 3}


def test_fig03_is_the_noisy_reading(folder: Path) -> None:
    c = table(folder / "fig03_pt_noisy_run.csv")
    noise = c["pt_perceived_t"] - c["pt_true_t"]
    assert np.all(np.abs(noise) <= 0.5 + 1e-9)  # the average of two errors within ± 0.5 °C
    assert 0.17 < float(np.std(noise)) < 0.24  # 0.204 expected, 301 ticks
    assert set(np.unique(c["pt_command"])) == {0.0, 1.0}


def test_fig04_window_holds_an_early_switch(folder: Path) -> None:
    c = table(folder / "fig04_pt_early_switch.csv")
    assert len(c["time_s"]) <= 2 * figures.ZOOM_HALF_S / 3 + 1
    cmd, x, t = c["pt_command"], c["pt_perceived_t"], c["pt_true_t"]
    k = np.flatnonzero(cmd[1:] != cmd[:-1]) + 1
    assert k.size
    early = [(cmd[i] == 0 and x[i] >= 55.0 > t[i]) or (cmd[i] == 1 and x[i] <= 35.0 < t[i]) for i in k]
    assert any(early)


def test_fig05_sigma_grows(folder: Path) -> None:
    c = table(folder / "fig05_uadt_flow_pipe.csv")
    s = c["uadt_perceived_sigma"]
    assert np.all(np.diff(s) >= 0) and s[-1] > 10 * s[0]
    assert abs(s[0] - 0.006) < 1e-3  # σ(C_air) at the first step (docs/deviations.md row 3)


def test_fig06_uapt_sigma_is_the_averaged_pair(folder: Path) -> None:
    c = table(folder / "fig06_gt_pt_uapt.csv")
    np.testing.assert_allclose(c["uapt_perceived_sigma"], SIGMA_PAIR, rtol=1e-12)
    assert "pt_perceived_sigma" not in c and "gt_perceived_t" not in c
    heating, rule = False, []
    for x in c["gt_true_t"]:  # GT: the classical bang-bang on the true T
        heating = True if x <= 35.0 else (False if x >= 55.0 else heating)
        rule.append(float(heating))
    np.testing.assert_array_equal(c["gt_command"], rule)


def test_fig07_dt_is_uadt_mean_until_the_controllers_differ(folder: Path) -> None:
    c = table(folder / "fig07_gt_dt_uadt.csv")
    differ = np.flatnonzero(c["dt_command"] != c["uadt_command"])
    assert differ.size  # the classical controller switches off before the aware one
    upto = differ[0] + 1
    np.testing.assert_allclose(c["dt_perceived_t"][:upto], c["uadt_perceived_t"][:upto], rtol=0, atol=1e-9)
    assert np.all(c["uadt_perceived_sigma"] > 0) and "dt_perceived_sigma" not in c
    # each drives its own plant: DT's twin is crisp, its plant the truth
    assert not np.allclose(c["dt_perceived_t"], c["dt_true_t"])


def test_fig09_mu_below_the_reading(folder: Path) -> None:
    c = table(folder / "fig09_gt_pt_mdts.csv")
    mu = c["mdts_perceived_sigma"]
    assert np.all(mu < SIGMA_PAIR) and np.all(mu > 0)


def test_fig11_signed_errors_and_run0_is_the_single_run(folder: Path) -> None:
    path = folder / "fig11_switch_error_violins.csv"
    assert path.read_text(encoding="utf-8").splitlines()[0] == ",".join(results.SWITCH_COLUMNS) + ",actuator"
    c = table(path)
    assert set(c["approach"]) == {"UAPT", "UADT", "MDTS"} and set(c["run"]) == {0.0, 1.0}
    np.testing.assert_allclose(c["error"], c["perceived"] - c["actual"], rtol=0, atol=1e-12)
    assert np.any(c["error"] < 0) and np.any(c["error"] > 0)  # signed, not magnitudes
    one = table(folder / "fig09_gt_pt_mdts.csv")
    cmd = one["mdts_command"]
    sw = np.flatnonzero(cmd != np.concatenate([[0.0], cmd[:-1]]))
    mine = (c["approach"] == "MDTS") & (c["run"] == 0)
    np.testing.assert_array_equal(c["time_s"][mine], one["time_s"][sw])
    np.testing.assert_array_equal(c["perceived"][mine], one["mdts_perceived_t"][sw])
    np.testing.assert_array_equal(c["actual"][mine], one["mdts_true_t"][sw])


def test_fig12_uncertainties(folder: Path) -> None:
    c = table(folder / "fig12_uncertainty_violins.csv")
    ua, m = c["approach"] == "UAPT", c["approach"] == "MDTS"
    np.testing.assert_allclose(c["sigma_reading"][ua], SIGMA_PAIR, rtol=1e-12)
    u, mu, up = c["sigma_model"][m], c["sigma_fused"][m], c["sigma_reading"][m]
    assert np.all(u <= 0.3) and u.max() > 0.25  # reset at the 0.3 °C limit
    assert np.all(mu < np.minimum(u, up))
    np.testing.assert_allclose(mu, 1.0 / np.sqrt(1.0 / u**2 + 1.0 / up**2), rtol=1e-9)


def test_fig13_alarm_turns_the_heater_off(folder: Path) -> None:
    c = table(folder / "fig13_failure_detection.csv")
    t, alarm = c["time_s"], c["mdts_alarm"]
    assert np.all(alarm[t <= 600.0] == 0) and alarm[-1] == 1
    a = int(np.flatnonzero(alarm)[0])
    assert np.all(c["mdts_command"][a:] == 0)
    assert float(np.mean(c["pt_command"][t > 600.0])) > 0.9  # PT keeps heating the broken box


@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["--runs", "0"], "runs must be a whole number >= 1"),
        (["--duration", "500"], "Fig. 13 breaks the box at 600 s"),
        (["--style", "poster"], "invalid choice"),
        (["--frobnicate"], "unrecognized arguments"),
    ],
)
def test_bad_flags(tmp_path: Path, argv: list[str], expect: str) -> None:
    code, out, err = _main(["reproduce", "figures", "--out", str(tmp_path / "x"), "--quiet", *argv])
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expect in lines[0], err
    assert "Traceback" not in out + err
    assert not (tmp_path / "x").exists()


def test_refuses_a_non_empty_out(tmp_path: Path) -> None:
    out = tmp_path / "full"
    out.mkdir()
    (out / "keep.txt").write_text("mine", encoding="utf-8")
    code, _, err = _main(["reproduce", "figures", "--out", str(out), "--quiet", "--runs", "1", "--duration", "700"])
    assert code == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_approaches_select_the_figures_and_their_data(tmp_path: Path) -> None:
    out = tmp_path / "sub"
    code, stdout, err = _main(
        [
            "reproduce",
            "figures",
            "--runs",
            "2",
            "--duration",
            "700",
            "--approaches",
            "pt,MDTS",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0, err
    made = [3, 4, 6, 9, 11, 12, 13]  # Figs. 5 and 7 draw none of PT and MDTS
    assert sorted(int(p.name[3:5]) for p in out.glob("fig*.csv")) == made
    assert sorted(int(p.name[3:5]) for p in out.glob("fig*.png")) == made
    (f09,) = out.glob("fig09_*.csv")
    head = f09.read_text(encoding="utf-8").splitlines()[0].split(",")
    assert {h.split("_", 1)[0] for h in head} == {"time", "pt", "mdts"}  # no GT column
    (f06,) = out.glob("fig06_*.csv")
    assert {h.split("_", 1)[0] for h in f06.read_text(encoding="utf-8").splitlines()[0].split(",")} == {"time", "pt"}
    (f11,) = out.glob("fig11_*.csv")
    assert {r["approach"] for r in csv.DictReader(f11.open(encoding="utf-8"))} == {"MDTS"}
    index = (out / "index.csv").read_text(encoding="utf-8")
    assert [int(r["figure"]) for r in csv.DictReader(io.StringIO(index))] == made
    assert "## Fig. 7" not in (out / "captions.md").read_text(encoding="utf-8")
