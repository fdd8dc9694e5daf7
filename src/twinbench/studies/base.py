"""The study protocol and registry: one file per ``twinbench reproduce NAME`` subcommand.

A study is a :class:`Study` record — name, one-line help, description, ``add_arguments(parser)``
and ``run(args, argv) -> int`` (compute, write the results folder, print the table, return the exit
code). The built-ins are listed in :data:`BUILT_IN_STUDIES` (``"module:factory"`` strings, imported
only when that study is loaded); third parties add one with an entry point in the group
``twinbench.studies`` (``NAME = "their.module:factory"``, the factory taking no argument and
returning a :class:`Study`) without editing twinbench. ``twinbench.cli`` builds ``reproduce``'s
subcommands from :data:`REGISTRY`.

The argparse types and options the studies share (``--runs``, ``--seed``, ``--duration``, ``--out`` ...)
live here too, so a study's options are declared in its own file exactly as the CLI's others are.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from twinbench.core import registry
from twinbench.core.errors import TwinbenchError


@dataclass(frozen=True)
class Study:
    """One ``twinbench reproduce NAME`` subcommand."""

    name: str
    """The subcommand name."""
    help: str
    """One line, shown by ``twinbench reproduce --help`` and ``twinbench list``."""
    description: str
    """The paragraph of ``twinbench reproduce NAME --help``."""
    add_arguments: Callable[[argparse.ArgumentParser], None]
    """Declares the study's options on its subparser."""
    run: Callable[[argparse.Namespace, list[str]], int]
    """Computes, writes the results folder, prints the table; ``argv`` goes to ``manifest.json``."""


BUILT_IN_STUDIES = {
    "paper": "twinbench.studies.paper:study",
    "failure": "twinbench.studies.failure:study",
    "uncertainty": "twinbench.studies.uncertainty:study",
    "tradeoff": "twinbench.studies.tradeoff:study",
    "plants": "twinbench.studies.plants:study",
    "figures": "twinbench.studies.figures:study",
    "realdata": "twinbench.studies.realdata:study",
}
"""The built-in studies, in ``reproduce --help`` order (each module's ``study()`` factory)."""

HELP = {
    "paper": "the incubator study: PT, UAPT, UADT, MDTS, 100 runs x 2500 s",
    "failure": "the failure experiment: faults, detectors, latency and false alarms",
    "uncertainty": "is the twin's sigma trustworthy: paper vs linear vs Monte Carlo, and the ablation",
    "tradeoff": "communication against accuracy: MDTS vs variance-, innovation-triggered and periodic KFs",
    "plants": "does the result generalise: every approach on the incubator, water-tank and three-tank",
    "figures": "every data figure of the paper (Figs. 3-7, 9, 11-13) from one seeded run each, with captions",
    "realdata": "every recorded incubator run replayed with every approach and detector: realdata.csv",
}
"""The built-ins' one-line help, here so listing the studies imports none of them."""


def _adapt(obj: object, name: str, origin: str) -> Study:
    """A plug-in's object (a :class:`Study` or a factory returning one), checked."""
    what = registry.plugin_what("study", name, origin)
    value = obj if isinstance(obj, Study) else registry.call_factory(obj, (), what)
    if not isinstance(value, Study):
        raise TwinbenchError(f"{what}: expected a twinbench.studies.base.Study, got {type(value).__name__}")
    if value.name != name and name != origin:  # an ad-hoc "module:factory" study is called by its string
        raise TwinbenchError(f"{what}: the study calls itself {value.name!r}, registered as {name!r}")
    return value


def _builtin_loader(name: str, spec: str) -> Callable[[], Study]:
    return lambda: _adapt(registry.import_object(spec, f"study {name!r}"), name, registry.BUILT_IN)


def _builtins() -> dict[str, registry.Entry[Study]]:
    return {
        k: registry.Entry(k, HELP[k], registry.BUILT_IN, _builtin_loader(k, spec))
        for k, spec in BUILT_IN_STUDIES.items()
    }


REGISTRY: registry.Registry[Study] = registry.track(registry.Registry("study", _builtins, _adapt))
"""Every study: the built-ins plus the entry points of ``twinbench.studies``."""


def builtin(
    name: str,
    description: str,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace, list[str]], int],
) -> Study:
    """The :class:`Study` of the built-in ``name``, its one-line help from :data:`HELP`."""
    return Study(name, HELP[name], description, add_arguments, run)


# --- argparse types shared by the studies' options ------------------------------------------------


def whole(option: str, minimum: int) -> Callable[[str], int]:
    """An argparse type for a whole number >= ``minimum`` whose error names ``option``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{option} must be a whole number >= {minimum}, got {text!r}")
        return value

    return parse


def count(option: str) -> Callable[[str], int]:
    """A whole number >= 1 (runs, workers, samples ...)."""
    return whole(option, 1)


runs = count("runs")
seed = whole("seed", 0)


def number(text: str, malformed: str, accept: Callable[[float], bool], rejected: str) -> float:
    """``text`` as a float for an argparse type: "expected {malformed}" when it is no number,
    "expected {rejected}" when ``accept`` refuses it (``accept`` sees NaN too)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {malformed}, got {text!r}") from None
    if not accept(value):
        raise argparse.ArgumentTypeError(f"expected {rejected}, got {text!r}")
    return value


def positive(text: str) -> float:
    """A finite number > 0 (durations, timeouts)."""
    return number(text, "a number > 0", lambda v: 0 < v < math.inf, "a finite number > 0")


def closed_loop_work(what: str, scenario: object, n_runs: int, series: int) -> object:
    """The :class:`twinbench.core.limits.Work` of ``n_runs`` closed-loop runs of ``series`` approaches."""
    from twinbench.core import limits

    return limits.Work(what, n_runs, scenario.n_ticks, series, scenario.n_steps)  # type: ignore[attr-defined]


SEED_ENTROPY_HELP = "experiment seed, the SeedSequence entropy (default 0)"
"""The ``--seed`` help of the paper's studies (``reproduce paper``, ``reproduce figures``)."""


def add_seed(p: argparse.ArgumentParser, text: str = "experiment seed (default 0)") -> None:
    """The ``--seed`` option: the experiment's SeedSequence entropy, a whole number >= 0."""
    p.add_argument("--seed", type=seed, default=0, help=text)


def add_run_options(
    p: argparse.ArgumentParser, runs_default: int, runs_help: str, seed_help: str = "experiment seed (default 0)"
) -> None:
    """The ``--runs``, ``--seed`` and ``--out`` options of a study, in that order."""
    p.add_argument("--runs", type=runs, default=runs_default, help=runs_help)
    add_seed(p, seed_help)
    add_out(p)


def add_duration(p: argparse.ArgumentParser, text: str = "seconds per run (default: the preset's)") -> None:
    """The ``--duration`` option: seconds per run, a finite number > 0 (default None: the command's own)."""
    p.add_argument("--duration", type=positive, default=None, help=text)


def add_out(p: argparse.ArgumentParser) -> None:
    """The ``--out`` option of every command that writes a results folder."""
    p.add_argument("--out", type=Path, default=None, help="results folder (default: a fresh one under results/)")


def add_quiet(p: argparse.ArgumentParser) -> None:
    """The ``--quiet`` option of every command that shows progress."""
    p.add_argument("--quiet", action="store_true", help="no progress output")


def closing_line(ran: str, t0: float, out: Path, where: str = "results", sep: str = ", ") -> str:
    """The line a study prints last: what ``ran``, then (after ``sep``) the wall time since ``t0``
    (a ``time.perf_counter()``) and the path ``out`` of its ``where`` (results, captions ...)."""
    return f"\n{ran}{sep}{time.perf_counter() - t0:.1f} s wall; {where} in {out}"


def add_style(p: argparse.ArgumentParser) -> None:
    """The ``--style`` option of every command that draws figures (``report``, the studies, ``replay``)."""
    p.add_argument(
        "--style",
        choices=("screen", "paper"),
        default="screen",
        help="figures for the screen (PNG, SVG; default) or a two-column paper (PDF, SVG, PNG; 3.5 in, 8 pt)",
    )


def add_no_figures(p: argparse.ArgumentParser) -> None:
    """The ``--no-figures`` option of a command whose figures are a pass that can be skipped: its
    tables only, and matplotlib never imported (:func:`figure_style`)."""
    p.add_argument(
        "--no-figures",
        action="store_true",
        help="write the tables only: no figures (the same numbers; faster, matplotlib not imported)",
    )


def figure_style(args: argparse.Namespace) -> str | None:
    """The style the figures are drawn in (``--style``), None with ``--no-figures``: none drawn."""
    return None if args.no_figures else str(args.style)


def approach_names(known: tuple[str, ...]) -> Callable[[str], tuple[str, ...]]:
    """The parser of ``--approaches``: comma-separated names among ``known`` (any case; returned as
    spelled in ``known``, in the order given), none twice, at least one; else a one-line error."""

    def parse(text: str) -> tuple[str, ...]:
        by = {k.casefold(): k for k in known}
        names: list[str] = []
        for t in (t.strip() for t in text.split(",")):
            if not t:
                continue
            if t.casefold() not in by:
                raise argparse.ArgumentTypeError(f"unknown approach {t!r} (known here: {', '.join(known)})")
            if by[t.casefold()] in names:
                raise argparse.ArgumentTypeError(f"approach {by[t.casefold()]} listed twice")
            names.append(by[t.casefold()])
        if not names:
            raise argparse.ArgumentTypeError("no approach given")
        return tuple(names)

    return parse


def add_approaches(p: argparse.ArgumentParser, known: tuple[str, ...], what: str = "run and drawn") -> None:
    """The ``--approaches`` option of a command that draws figures: a subset of ``known`` (default
    None: all of them, the command's output unchanged)."""
    p.add_argument(
        "--approaches",
        type=approach_names(known),
        default=None,
        help=f"comma-separated approaches {what} (default: all, {','.join(known)})",
    )
