"""The communication/accuracy sweep: interpolation at matched rates, the CSVs, a tiny front."""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from twinbench import cli
from twinbench.core.errors import TwinbenchError
from twinbench.engines import harness
from twinbench.estimators.approaches import APPROACHES
from twinbench.studies import tradeoff
from twinbench.system import plants
from twinbench.system.scenario import paper_scenario

sys.path.insert(0, str(Path(__file__).parent))
from conftest import experiment_text


def test_interpolation_is_linear_in_log_rate() -> None:
    x = np.array([1.0, 10.0, 100.0, 1000.0])
    got = tradeoff.interpolate_curve(x, {"y": np.array([4.0, 3.0, 2.0, 1.0])}, (5.0, 20.0, 100.0, 0.5, 2000.0))
    np.testing.assert_allclose(got["y"][:3], [4.0 - math.log10(5.0), 3.0 - math.log10(2.0), 2.0], rtol=1e-12)
    assert np.isnan(got["y"][3]) and np.isnan(got["y"][4])  # no extrapolation


def test_interpolation_drops_zero_rates_and_averages_ties() -> None:
    x = np.array([0.0, 10.0, 10.0, 1000.0, np.nan])
    y = np.array([9.0, 2.0, 4.0, 1.0, 7.0])
    got = tradeoff.interpolate_curve(x, {"y": y}, (10.0, 100.0, 5.0))
    np.testing.assert_allclose(got["y"][:2], [3.0, 2.0], rtol=1e-12)
    assert np.isnan(got["y"][2])
    empty = tradeoff.interpolate_curve(np.zeros(3), {"y": np.ones(3)}, (5.0,))
    assert np.isnan(empty["y"][0])


def fp(sem: str, app: str, param: str, value: float, rate: float, err: float) -> tradeoff.FrontPoint:
    return tradeoff.FrontPoint(
        semantics=sem,
        approach=app,
        parameter=param,
        value=value,
        syncs_per_hour=rate,
        mean_abs_switch_error_c=err,
        ci_lo=err - 0.1,
        ci_hi=err + 0.1,
        rmse_c=2 * err,
        rmse_ci_lo=2 * err - 0.2,
        rmse_ci_hi=2 * err + 0.2,
        coverage_2sigma=0.9,
        runs=3,
        readings_per_hour=rate,
    )


def test_matched_rows_on_a_hand_made_front() -> None:
    pts = [
        fp("paper", "BKF", "none", float("nan"), 1200.0, 0.1),
        fp("paper", "VKF", "threshold_c2", 0.0, 1200.0, 0.1),
        fp("paper", "VKF", "threshold_c2", 0.05, 12.0, 0.4),
        fp("paper", "VKF", "threshold_c2", 0.08, 1.2, 0.5),
        fp("paper", "MDTS", "reliability_limit_c", 0.3, 24.0, 0.2),
        fp("paper", "MDTS", "reliability_limit_c", 1.0, 2.4, 0.3),
        fp("paper", "UADT", "none", float("nan"), 0.0, 0.6),
    ]
    rows = tradeoff.matched(pts, (5.0, 20.0, 100.0))
    assert [(r["approach"], r["syncs_per_hour"]) for r in rows] == [
        ("VKF", 5.0),
        ("VKF", 20.0),
        ("VKF", 100.0),
        ("MDTS", 5.0),
        ("MDTS", 20.0),
        ("MDTS", 100.0),
    ]
    f = math.log(5.0 / 1.2) / math.log(12.0 / 1.2)
    assert rows[0]["mean_abs_switch_error_c"] == pytest.approx(0.5 + f * (0.4 - 0.5))
    assert rows[0]["ci_lo"] == pytest.approx(0.4 + f * (0.3 - 0.4))
    assert rows[0]["value"] == pytest.approx(0.08 + f * (0.05 - 0.08))
    g = math.log(100.0 / 12.0) / math.log(1200.0 / 12.0)
    assert rows[2]["rmse_c"] == pytest.approx(0.8 + g * (0.2 - 0.8))
    assert math.isnan(float(rows[5]["mean_abs_switch_error_c"]))  # MDTS never reaches 100 /h here
    text = tradeoff.matched_csv(rows)
    back = list(csv.DictReader(io.StringIO(text)))
    assert tuple(back[0]) == tradeoff.MATCHED_COLUMNS and back[5]["mean_abs_switch_error_c"] == ""


def test_front_csv_columns_and_blanks() -> None:
    pts = [
        fp("paper", "BKF", "none", float("nan"), 1200.96, 0.1),
        fp("linear", "PKF", "period_ticks", 10.0, 120.0, 0.2),
    ]
    back = list(csv.DictReader(io.StringIO(tradeoff.front_csv(pts))))
    assert tuple(back[0]) == tradeoff.FRONT_COLUMNS
    assert back[0]["value"] == "" and back[0]["runs"] == "3" and float(back[0]["syncs_per_hour"]) == 1200.96
    assert back[1]["semantics"] == "linear" and float(back[1]["value"]) == 10.0


@pytest.fixture(scope="module")
def tiny_front() -> tuple[tradeoff.TradeoffProtocol, list[tradeoff.FrontPoint]]:
    sc = paper_scenario(plants.paper(), 45.0)
    protocol = tradeoff.TradeoffProtocol(
        scenario=sc,
        runs=2,
        seed=4,
        vkf_thresholds_c2=(0.0, math.inf),
        ikf_deltas_c=(0.0,),
        pkf_periods=(1, 5),
        mdts_limits_c=(0.3,),
        mdts_l_limits_c=(0.3,),
        targets_per_hour=(100.0,),
    )
    return protocol, tradeoff.run_front(protocol)


def test_tiny_front(tiny_front) -> None:
    protocol, pts = tiny_front
    sc = protocol.scenario
    by = {(p.semantics, p.approach, p.value if p.parameter != "none" else None): p for p in pts}
    every = sc.n_ticks / (sc.duration_s / 3600.0)
    for sem in ("paper", "linear"):
        bkf = by[(sem, "BKF", None)]
        assert bkf.syncs_per_hour == pytest.approx(every) and bkf.readings_per_hour == pytest.approx(every)
        for key in ((sem, "VKF", 0.0), (sem, "IKF", 0.0), (sem, "PKF", 1.0)):  # threshold 0 is the BKF
            assert dataclasses.replace(by[key], approach="BKF", parameter="none", value=bkf.value) == bkf
        never = by[(sem, "VKF", math.inf)]
        assert never.syncs_per_hour == 0.0 and never.readings_per_hour == 0.0
        assert by[(sem, "PKF", 5.0)].syncs_per_hour == pytest.approx((sc.n_ticks // 5) / (sc.duration_s / 3600.0))
        twin = by[(sem, tradeoff.TWIN[sem][1], None)]
        assert twin.syncs_per_hour == 0.0 and twin.runs == 2
        mdts = by[(sem, tradeoff.TWIN[sem][0], 0.3)]
        assert mdts.readings_per_hour == pytest.approx(every)
        for p in pts:
            if p.semantics == sem:
                assert p.ci_lo <= p.mean_abs_switch_error_c <= p.ci_hi
                assert p.rmse_ci_lo <= p.rmse_c <= p.rmse_ci_hi
    # the filters do not depend on the semantics: the same rows under both
    kf = [p for p in pts if p.approach in ("BKF", "VKF", "IKF", "PKF")]
    paper = [dataclasses.replace(p, semantics="x") for p in kf if p.semantics == "paper"]
    linear = [dataclasses.replace(p, semantics="x") for p in kf if p.semantics == "linear"]
    assert paper == linear


def test_tiny_front_folder(tiny_front, tmp_path) -> None:
    protocol, pts = tiny_front
    rows = tradeoff.matched(pts, protocol.targets_per_hour)
    out = tmp_path / "front"
    tradeoff.write_folder(out, pts, rows, protocol, ["twinbench", "test"])
    names = {p.name for p in out.iterdir()}
    assert {
        "front.csv",
        "matched.csv",
        "summary.json",
        "manifest.json",
        "tradeoff_front.png",
        "tradeoff_front.svg",
    } <= names
    assert len((out / "front.csv").read_text().splitlines()) == len(pts) + 1


def test_semantics_parsing_and_missing_approaches(monkeypatch) -> None:
    assert tradeoff.parse_semantics("paper, linear") == ("paper", "linear")
    for bad in ("", "paper,paper", "exact"):
        with pytest.raises(TwinbenchError):
            tradeoff.parse_semantics(bad)
    assert tradeoff.missing_approaches(("paper", "linear")) == []
    monkeypatch.delitem(APPROACHES, "MDTS-L")
    assert tradeoff.missing_approaches(("linear",)) == ["MDTS-L"]
    assert cli.main(["reproduce", "tradeoff", "--semantics", "linear", "--out", "/nonexistent/x"]) == 2


def test_cli_rejects_bad_semantics(capsys) -> None:
    assert cli.main(["reproduce", "tradeoff", "--semantics", "paper,paper"]) == 2
    assert "listed twice" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# the experiment file: [triggers], sweep_mode = "zip", and the runner using them

BENCH = __import__("pathlib").Path(__file__).resolve().parents[1] / "benchmarks" / "experiments"

TRIGGERED_FILE = experiment_text(name="t", runs=2, seed=3, duration_s=30.0, approaches=["VKF", "PKF", "MDTS"])


def test_shipped_front_file_is_the_paper_sweep() -> None:
    from twinbench.experiments import spec as experiments

    exps = experiments.load(BENCH / "tradeoff_front.toml")
    assert len(exps) == 12 and all(e.semantics == "paper" and e.runs == 100 for e in exps)
    assert [e.triggers.vkf_threshold_c2 for e in exps] == list(tradeoff.VKF_THRESHOLDS_C2)
    assert [e.triggers.ikf_delta_c for e in exps] == list(tradeoff.IKF_DELTAS_C)
    assert [e.triggers.pkf_period_ticks for e in exps] == list(tradeoff.PKF_PERIODS)
    assert [e.scenario.reliability_limit_c for e in exps] == list(tradeoff.MDTS_LIMITS_C)
    assert all(isinstance(e.triggers.pkf_period_ticks, int) for e in exps)
    base = paper_scenario(plants.paper())
    assert all(
        e.scenario == dataclasses.replace(base, reliability_limit_c=e.scenario.reliability_limit_c) for e in exps
    )


def test_zip_and_triggers_errors(tmp_path) -> None:
    from twinbench.experiments import spec as experiments

    cases = {
        'sweep_mode = "zip"\n[sweep]\n"mdts.reliability_limit_c" = [0.2, 0.3]\n"triggers.ikf_delta_c" = [0.1]\n': "sweep.triggers.ikf_delta_c: sweep_mode 'zip' needs arrays of equal length",
        'sweep_mode = "diagonal"\n': "sweep_mode: expected 'product' or 'zip'",
        "[triggers]\nvkf_threshold_c2 = -1.0\n": "triggers: threshold_c2 must be a number >= 0",
        "[triggers]\nfoo = 1.0\n": "triggers.foo: unknown key",
        "[triggers]\npkf_period_ticks = 2.5\n": "triggers.pkf_period_ticks: expected a whole number",
        '[sweep]\n"triggers.pkf_period_ticks" = [1, 2.5]\n': "sweep.triggers.pkf_period_ticks[1]: expected a whole number",
    }
    for extra, msg in cases.items():
        path = tmp_path / "e.toml"
        path.write_text(TRIGGERED_FILE + extra, encoding="utf-8")
        with pytest.raises(TwinbenchError) as exc:
            experiments.load(path)
        assert msg in str(exc.value) and "\n" not in str(exc.value), str(exc.value)
    path = tmp_path / "e.toml"
    path.write_text(TRIGGERED_FILE.replace('"VKF", "PKF", ', "") + "[triggers]\nikf_delta_c = 0.3\n", encoding="utf-8")
    with pytest.raises(TwinbenchError, match="no listed approach is a triggered filter"):
        experiments.load(path)


def test_product_stays_the_default(tmp_path) -> None:
    from twinbench.experiments import spec as experiments

    path = tmp_path / "e.toml"
    path.write_text(
        TRIGGERED_FILE + '[sweep]\n"mdts.reliability_limit_c" = [0.2, 0.3]\n"triggers.pkf_period_ticks" = [1, 2, 3]\n',
        encoding="utf-8",
    )
    exps = experiments.load(path)
    assert [(e.scenario.reliability_limit_c, e.triggers.pkf_period_ticks) for e in exps] == [
        (0.2, 1),
        (0.2, 2),
        (0.2, 3),
        (0.3, 1),
        (0.3, 2),
        (0.3, 3),
    ]
    path.write_text(TRIGGERED_FILE, encoding="utf-8")
    assert experiments.load(path)[0].triggers is None


def test_runner_uses_the_file_thresholds(tmp_path) -> None:
    from twinbench.experiments import runner
    from twinbench.experiments import spec as experiments

    path = tmp_path / "e.toml"
    path.write_text(
        TRIGGERED_FILE + 'sweep_mode = "zip"\n[sweep]\n"triggers.vkf_threshold_c2" = [0.0, inf]\n'
        '"triggers.pkf_period_ticks" = [1, 4]\n',
        encoding="utf-8",
    )
    exps = experiments.load(path)
    out = {(o.point, o.trace.approach): o.trace for o in runner.run_experiments(exps)}
    n = exps[0].scenario.n_ticks
    first, second = exps[0].point, exps[1].point
    assert out[(first, "VKF")].syncs.sum(axis=1).tolist() == [n, n]
    assert out[(second, "VKF")].syncs.sum() == 0
    assert out[(first, "PKF")].syncs.sum(axis=1).tolist() == [n, n]
    assert out[(second, "PKF")].syncs.sum(axis=1).tolist() == [n // 4] * 2
    assert np.array_equal(out[(first, "VKF")].perceived_t, out[(first, "PKF")].perceived_t)  # both the BKF


def _same(a, b) -> bool:  # type: ignore[no-untyped-def]
    import dataclasses as dc

    return all(
        np.array_equal(getattr(a, f.name), getattr(b, f.name), equal_nan=True)
        if isinstance(getattr(a, f.name), np.ndarray)
        else getattr(a, f.name) == getattr(b, f.name)
        for f in dc.fields(a)
    )


def test_side_by_side_passes_equal_one_run_per_filter_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    """run_triggered / run_mdts_l (filters side by side, split into groups) = one run_tick each."""
    import dataclasses as dc

    from twinbench.baselines import triggered_kf as tkf
    from twinbench.engines import harness as hn
    from twinbench.estimators.approaches import APPROACHES as apps
    from twinbench.studies import tradeoff as to
    from twinbench.system import plants as pl

    monkeypatch.setattr(to, "MAX_STACKED_ROWS", 8)  # 3 runs: groups of 2 filters
    sc = hn.paper_scenario(pl.paper(), 120.0)
    filters = [tkf.vkf(sc, 0.0), tkf.vkf(sc, 0.03), tkf.ikf(sc, 0.2), tkf.pkf(sc, 1), tkf.pkf(sc, 7)]
    got = to.run_triggered(sc, filters, 3, 5)
    assert len(got) == len(filters)
    for f, tr in zip(filters, got):
        assert _same(tr, hn.run_tick(sc, f, np.arange(3), 5))
    limits = (0.01, 0.02, 0.7)
    for lim, tr in zip(limits, to.run_mdts_l(sc, limits, 3, 5)):
        ref = hn.run(dc.replace(sc, reliability_limit_c=lim), apps["MDTS-L"], 3, 5)
        assert _same(tr, ref)


def test_cost_rows_and_folder(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """cost.csv: one row per registered cost approach, errors equal to a plain run, wall times > 0."""
    from twinbench.studies import tradeoff as to

    sc = dataclasses.replace(paper_scenario(plants.paper(), 60.0), numerical_error=False)
    rows = to.run_cost(sc, 2, 0)
    assert [r["approach"] for r in rows] == [a for a in to.COST_APPROACHES if a in APPROACHES]
    kf = next(r for r in rows if r["approach"] == "KF")
    ref = to.point(harness.run(sc, APPROACHES["KF"], 2, 0), sc, "linear", "none", float("nan"), 0)
    assert kf["mean_abs_switch_error_c"] == ref.mean_abs_switch_error_c or math.isnan(ref.mean_abs_switch_error_c)
    assert all(float(r["filter_us_per_run_step"]) > 0 and float(r["closed_loop_s"]) > 0 for r in rows)  # type: ignore[arg-type]
    text = to.cost_csv(rows)
    assert text.splitlines()[0] == ",".join(to.COST_COLUMNS) and len(text.splitlines()) == len(rows) + 1
    from twinbench.output import figures

    assert figures.tradeoff_cost_figure(rows, tmp_path).exists()


def test_cost_timing_inside_the_closed_loop_keeps_the_trace() -> None:
    """The cost rows' closed loop with the filter's steps timed (TimedSteps) = harness.run, bit for
    bit, for a plain and a random-drawing (init_random) estimator; the filter's time is > 0 and at
    most the closed loop's."""
    from twinbench.studies import tradeoff as to

    sc = dataclasses.replace(paper_scenario(plants.paper(), 30.0), numerical_error=False)
    for name in ("BKF", "PF", "MDTS-L"):
        tr, closed, wall = to._closed_loop_timed(sc, APPROACHES[name], 3, 4)
        assert _same(tr, harness.run(sc, APPROACHES[name], 3, 4)), name
        assert 0.0 < wall <= closed, name


def test_approaches_choose_what_the_front_draws_not_the_csv(tiny_front, tmp_path, monkeypatch) -> None:
    from twinbench.output import figures

    protocol, pts = tiny_front
    seen: dict[str, list[dict[str, object]]] = {}
    monkeypatch.setattr(figures, "tradeoff_front_figure", lambda rows, out, style: seen.setdefault("front", rows))
    out = tmp_path / "front"
    tradeoff.write_folder(
        out, pts, tradeoff.matched(pts, protocol.targets_per_hour), protocol, ["t"], None, "paper", ("MDTS", "BKF")
    )
    assert {r["approach"] for r in seen["front"]} == {"MDTS", "BKF"} < {p.approach for p in pts}
    assert len((out / "front.csv").read_text().splitlines()) == len(pts) + 1  # every point still written
