"""twinbench from Python: run an experiment, read its tables, compare and plot — the CLI's code paths.

::

    from twinbench import api

    res = api.run("benchmarks/experiments/paper_nominal.toml", runs=20, seed=0, out="results/nominal")
    print(res.table())                          # label, mean |switch error| with its 95 % CI, RMSE, ...
    cmp = api.compare(res, reference="MDTS", labels=["MDTS", "KF"])
    print(cmp.render("latex"))                  # the booktabs table of `twinbench compare --format latex`
    api.plot(res)                               # figures/ and report.md, as `twinbench report`

:func:`run` takes an experiment file or the same content as a dict (the keys of
:mod:`twinbench.experiments.spec`, checked the same way) and does what ``twinbench run FILE
[--runs N] [--seed S] [--out DIR] [--workers N]`` does, through the same functions
(:func:`twinbench.experiments.spec.load` / ``expand``, :func:`twinbench.core.limits.check`,
:func:`twinbench.experiments.runner.run_experiments`, :func:`~twinbench.experiments.runner.write_results`):
the folder it writes is the command's, file for file. :func:`load` reads a results folder,
:func:`compare` is ``twinbench compare`` (:func:`twinbench.analysis.compare.compare`) and
:func:`plot` is ``twinbench report`` (:func:`twinbench.output.report.build`). Bad input raises
:class:`~twinbench.core.errors.TwinbenchError` with the CLI's one-line message.

Tables are :class:`Table` — columns and rows of plain Python values, a column as a numpy array —
rather than pandas DataFrames: pandas is not a dependency of twinbench, and ``Table.to_dicts()``
gives ``pandas.DataFrame(table.to_dicts())`` in one line for those who have it.
"""

from __future__ import annotations

import copy
import math
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinbench.analysis import compare as compare_mod
from twinbench.core.errors import TwinbenchError

__all__ = ["Comparison", "Results", "Table", "compare", "load", "plot", "run"]


@dataclass(frozen=True)
class Table:
    """A small table: named columns, rows of plain values (str, int, float; NaN where undefined)."""

    columns: tuple[str, ...]
    rows: tuple[tuple[object, ...], ...]

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, column: str) -> np.ndarray:
        """One column as a numpy array (float where every value is a number, else object)."""
        if column not in self.columns:
            raise KeyError(f"no column {column!r} (columns: {', '.join(self.columns)})")
        i = self.columns.index(column)
        values = [r[i] for r in self.rows]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            return np.array(values, dtype=float)
        return np.array(values, dtype=object)

    def to_dicts(self) -> list[dict[str, object]]:
        """The rows as dicts, column → value (``pandas.DataFrame(table.to_dicts())`` makes a frame)."""
        return [dict(zip(self.columns, r)) for r in self.rows]

    def row(self, label: str) -> dict[str, object]:
        """The row whose first column is ``label``."""
        for r in self.rows:
            if r and r[0] == label:
                return dict(zip(self.columns, r))
        raise KeyError(f"no row {label!r}")

    def __str__(self) -> str:
        def cell(v: object) -> str:
            if isinstance(v, float):
                return "-" if not math.isfinite(v) else f"{v:.4f}"
            return str(v)

        cells = [list(self.columns), *([cell(v) for v in r] for r in self.rows)]
        widths = [max(len(c[i]) for c in cells) for i in range(len(self.columns))]
        return "\n".join("  ".join(c[i].ljust(widths[i]) for i in range(len(c))).rstrip() for c in cells)


def _num(v: object) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else float("nan")


def _ci(block: Mapping[str, object], label: str) -> tuple[float, float, float]:
    v = block[label] if label in block else None
    if not isinstance(v, Mapping):
        return _num(v), float("nan"), float("nan")
    ci = v["ci95"] if "ci95" in v else [None, None]
    assert isinstance(ci, list)
    return _num(v["value"]), _num(ci[0]), _num(ci[1])


SUMMARY_COLUMNS = (
    "label",
    "mean_abs_switch_error_c",
    "ci95_lo",
    "ci95_hi",
    "rmse_c",
    "rmse_ci95_lo",
    "rmse_ci95_hi",
    "coverage_2sigma",
    "syncs_per_run",
)
"""Columns of :meth:`Results.table` (after the swept keys of a sweep); as ``summary.json``'s."""


@dataclass(frozen=True)
class Results:
    """A results folder of ``twinbench run`` (or ``reproduce paper``) and its ``summary.json``."""

    folder: Path
    summary: Mapping[str, object]
    kind: str
    """Which command wrote it (:func:`twinbench.output.report.kind_of`): ``run``, ``nominal``, …"""

    def _points(self) -> list[tuple[dict[str, object], Mapping[str, Mapping[str, object]]]]:
        if self.kind == "run":
            points = self.summary["points"]
            assert isinstance(points, list)
            return [(dict(p["point"]), p["metrics"]) for p in points]
        if self.kind == "nominal":  # reproduce paper: approach → figures; turned into metric → approach
            apps = self.summary["approaches"]
            assert isinstance(apps, Mapping)
            by_metric: dict[str, dict[str, object]] = {}
            for label, figs in apps.items():
                for k, v in figs.items():
                    by_metric.setdefault(k, {})[label] = v
            return [({}, by_metric)]
        raise TwinbenchError(f"{self.folder}: a {self.kind!r} folder has no summary table (use api.plot or its files)")

    def table(self) -> Table:
        """The summary table: one row per label (and grid point), the swept keys first, then
        :data:`SUMMARY_COLUMNS` — the numbers ``twinbench run`` prints, at full precision."""
        points = self._points()
        keys = list(points[0][0]) if points else []
        rows = []
        for point, m in points:
            err = m["mean_abs_switch_error_c"]
            for label in err:
                mean, lo, hi = _ci(err, label)
                rmse = _ci(m["rmse_c"], label) if "rmse_c" in m else (float("nan"),) * 3
                cov = _num(m["coverage_2sigma"][label]) if "coverage_2sigma" in m else float("nan")
                syncs = _num(m["syncs_per_run"][label]) if "syncs_per_run" in m else float("nan")
                rows.append((*(point[k] for k in keys), label, mean, lo, hi, *rmse, cov, syncs))
        cols = (*keys, *SUMMARY_COLUMNS)
        if keys:  # the label first for Table.row: move it ahead of the swept keys
            cols = ("label", *keys, *SUMMARY_COLUMNS[1:])
            rows = [(r[len(keys)], *r[: len(keys)], *r[len(keys) + 1 :]) for r in rows]
        return Table(cols, tuple(rows))

    def text(self) -> str:
        """The table ``twinbench run`` prints (a ``run`` folder)."""
        from twinbench.experiments import runner

        if self.kind != "run":
            raise TwinbenchError(f"{self.folder}: not a 'twinbench run' folder ({self.kind})")
        return runner.table(dict(self.summary))

    def runs(self) -> Table:
        """``runs.csv`` (one row per approach, detector and run; numbers as floats, blank → NaN)."""
        from twinbench.core.textfiles import read_csv_rows

        path = self.folder / "runs.csv"
        if not path.is_file():
            raise TwinbenchError(f"{self.folder}: no runs.csv (not a 'twinbench run' folder)")
        rows = read_csv_rows(path, ("approach", "detector", "run", "seed"))
        cols = tuple(rows[0]) if rows else ("approach", "detector", "run", "seed")
        text = {"approach", "detector"}

        def value(c: str, v: str) -> object:
            if c in text:
                return v
            if c in ("run", "seed"):
                return int(v)
            return float(v) if v != "" else float("nan")

        return Table(cols, tuple(tuple(value(c, r[c]) for c in cols) for r in rows))

    def __str__(self) -> str:
        return str(self.table())


def _experiments(experiment: str | Path | Mapping[str, object]):  # type: ignore[no-untyped-def]
    from twinbench.experiments import spec

    if isinstance(experiment, Mapping):
        # the dict as a parsed file: the same checks, paths relative to the working folder
        return spec.expand(copy.deepcopy(dict(experiment)), "<experiment dict>", Path.cwd())
    return spec.load(experiment)


def run(
    experiment: str | Path | Mapping[str, object],
    runs: int | None = None,
    seed: int | None = None,
    out: str | Path | None = None,
    workers: int | None = None,
) -> Results:
    """Run an experiment (a file, or its content as a dict) into a results folder, as
    ``twinbench run``; ``runs`` / ``seed`` override the file's, ``out`` is the folder (must not
    exist; default a fresh ``results/NAME-…``), ``workers`` a local process pool. Returns
    :func:`load` of the folder written."""
    from twinbench.core import limits
    from twinbench.experiments import backends, runner, spec
    from twinbench.output import results

    for name, v in (("runs", runs), ("workers", workers)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise TwinbenchError(f"{name}={v!r}: expected a whole number >= 1")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise TwinbenchError(f"seed={seed!r}: expected a whole number >= 0")
    exps = spec.with_overrides(_experiments(experiment), runs, seed)
    block = None if workers is None else 25
    folder = results.output_dir(None if out is None else Path(out), exps[0].name)
    limits.check(
        limits.Work(
            str(experiment) if not isinstance(experiment, Mapping) else exps[0].name,
            sum(e.runs for e in exps),
            max(e.scenario.n_ticks for e in exps),
            max(len(backends.configs(e)) for e in exps),
            max(e.scenario.n_steps for e in exps),
        )
    )
    backend: backends.Backend = backends.InProcess()
    if workers is not None:
        backend = backends.ProcessPool(workers)
    store = folder.parent / f".{folder.name}.tasks"
    outcomes = runner.run_experiments(exps, None, backend, block, store)
    source = "<experiment dict>" if isinstance(experiment, Mapping) else str(experiment)
    command = ["twinbench.api.run", source, *(f"{k}={v}" for k, v in (("runs", runs), ("seed", seed)) if v is not None)]
    runner.write_results(folder, exps, outcomes, command)
    shutil.rmtree(store, ignore_errors=True)
    return load(folder)


def load(folder: str | Path) -> Results:
    """A results folder (its ``summary.json`` read and checked; one-line errors as the CLI's)."""
    from twinbench.output import report

    path = Path(folder)
    summary = report.read_summary(path)
    return Results(path, summary, report.kind_of(path, summary))


COMPARE_COLUMNS = tuple(c for c in compare_mod.CSV_COLUMNS if c not in ("metric", "reference"))
"""Columns of :meth:`Comparison.table` (those of ``compare --format csv`` after ``metric``)."""


@dataclass(frozen=True)
class Comparison:
    """What ``twinbench compare`` computes: metric → label → mean, CI, paired difference, …"""

    result: Mapping[str, object]
    """:func:`twinbench.analysis.compare.compare`'s dict (``compare --format json``)."""
    folders: tuple[Path, ...]
    warnings: tuple[str, ...]
    """Why runs of the folders may not pair (different seeds or experiments), as the CLI warns."""

    @property
    def reference(self) -> str:
        return str(self.result["reference"])

    @property
    def metrics(self) -> tuple[str, ...]:
        return tuple(k for k in self.result if k != "reference")

    def table(self, metric: str = "mean_abs_switch_error_c") -> Table:
        """One metric's rows (:data:`COMPARE_COLUMNS`; NaN / "" where undefined)."""
        if metric not in self.metrics:
            raise TwinbenchError(f"metric {metric!r} is not compared here (compared: {', '.join(self.metrics)})")
        block = self.result[metric]
        assert isinstance(block, Mapping)
        rows = []
        for label, r in block.items():
            d = r["diff_ci95"] if "diff_ci95" in r else [None, None]
            rows.append(
                (
                    label,
                    _num(r["mean"]),
                    _num(r["ci95"][0]),
                    _num(r["ci95"][1]),
                    int(r["n"]),
                    _num(r["diff"]) if "diff" in r else float("nan"),
                    _num(d[0]),
                    _num(d[1]),
                    int(r["n_paired"]) if "n_paired" in r else 0,
                    str(r["same_as"]) if "same_as" in r else "",
                )
            )
        return Table(COMPARE_COLUMNS, tuple(rows))

    def render(self, fmt: str = "text") -> str:
        """The comparison as ``compare --format FMT`` prints it (text, markdown, latex, csv, json)."""
        return compare_mod.render(dict(self.result), fmt, compare_mod.quantity_of(list(self.folders)))

    def __str__(self) -> str:
        return self.render("text")


def _folder(source: Results | str | Path) -> Path:
    return source.folder if isinstance(source, Results) else Path(source)


def compare(
    *sources: Results | str | Path,
    reference: str | None = None,
    labels: Sequence[str] | None = None,
    metrics: Sequence[str] | None = None,
) -> Comparison:
    """``twinbench compare DIR ... [--reference R] [--labels ...] [--metrics ...]`` of results
    (:class:`Results` or folders)."""
    if not sources:
        raise TwinbenchError("compare: give at least one results folder")
    if isinstance(labels, str) or isinstance(metrics, str):
        raise TwinbenchError("compare: labels and metrics are lists of names, not one string")
    folders = [_folder(s) for s in sources]
    compare_mod.quantity_of(folders)  # folders of different plants: the CLI's one-line error
    result = compare_mod.compare(
        folders,
        reference,
        labels=None if labels is None else list(labels),
        metrics=None if metrics is None else list(metrics),
    )
    return Comparison(result, tuple(folders), tuple(compare_mod.pairing_warnings(folders)))


def plot(source: Results | str | Path, style: str = "screen") -> list[Path]:
    """``twinbench report DIR [--style paper]``: writes ``figures/`` and ``report.md`` into the
    folder; returns the figure files, sorted."""
    from twinbench.output import report

    path = report.build(_folder(source), style)
    return sorted(p for p in (path.parent / "figures").iterdir() if p.is_file())
