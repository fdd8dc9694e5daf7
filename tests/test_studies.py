"""The study registry: the four built-ins, a toy study as an entry point and as "module:factory"."""

from __future__ import annotations

import importlib
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

from twinbench import cli
from twinbench.core import registry
from twinbench.studies import base

TOY = '''
"""A toy study: prints a count and writes one file."""
import argparse
from pathlib import Path

from twinbench.studies.base import Study, count


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n", type=count("--n"), default=2, help="how many (default 2)")
    p.add_argument("--out", type=Path, required=True)


def run(args: argparse.Namespace, argv: list[str]) -> int:
    args.out.write_text(" ".join(argv) + "\\n", encoding="utf-8")
    print(f"toy: {args.n} items")
    return 0


def study() -> Study:
    return Study("toy", "a toy study", "A toy study for the tests.", add_arguments, run)


def wrong() -> object:
    return 42
'''


def _dist_info(site: Path, groups: dict[str, dict[str, str]]) -> None:
    info = site / "toy_studies-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-studies\nVersion: 0.1.0\n", encoding="utf-8")
    lines = [f"[{g}]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()) for g, eps in groups.items()]
    (info / "entry_points.txt").write_text("".join(lines), encoding="utf-8")


@pytest.fixture
def toy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """``toy_study.py`` importable; returns the site folder for a ``.dist-info``."""
    (tmp_path / "toy_study.py").write_text(textwrap.dedent(TOY), encoding="utf-8")
    site = tmp_path / "site"
    site.mkdir()
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(site))
    registry.refresh_all()
    importlib.invalidate_caches()
    yield site
    registry.refresh_all()


def test_registry_lists_the_built_in_studies() -> None:
    names = list(base.REGISTRY.builtins())
    assert names == ["paper", "failure", "uncertainty", "tradeoff", "plants", "figures", "realdata"]
    for name in names:
        study = base.REGISTRY.get(name)
        assert study.name == name and study.help == base.HELP[name] and study.description


def test_entry_point_study_is_a_reproduce_subcommand(
    toy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _dist_info(toy, {"twinbench.studies": {"toy": "toy_study:study"}})
    assert "toy" in base.REGISTRY.names()
    out = tmp_path / "argv.txt"
    assert cli.main(["reproduce", "toy", "--n", "3", "--out", str(out)]) == 0
    assert "toy: 3 items" in capsys.readouterr().out
    assert out.read_text(encoding="utf-8").startswith("reproduce toy --n 3")
    assert cli.main(["reproduce", "toy", "--n", "0", "--out", str(out)]) == 2
    assert "--n must be a whole number >= 1" in capsys.readouterr().err


def test_module_factory_study(toy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["reproduce", "toy_study:study", "--out", str(tmp_path / "a.txt")]) == 0
    assert "toy: 2 items" in capsys.readouterr().out


def test_broken_study_plugins_fail_only_themselves(toy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _dist_info(toy, {"twinbench.studies": {"gone": "no_such_module_xyz:study", "wrong": "toy_study:wrong"}})
    assert cli.main(["reproduce", "gone"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "study plug-in 'gone'" in err[0] and "no_such_module_xyz" in err[0]
    assert cli.main(["reproduce", "wrong"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expected a twinbench.studies.base.Study, got int" in err[0]
    assert cli.main(["reproduce", "paper", "--runs", "0"]) == 2  # the built-ins still parse
    assert "runs must be a whole number >= 1" in capsys.readouterr().err


def test_study_clashing_with_a_builtin(toy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _dist_info(toy, {"twinbench.studies": {"paper": "toy_study:study"}})
    assert cli.main(["reproduce", "paper", "--runs", "1"]) == 2
    assert "clashes with a built-in study" in capsys.readouterr().err


def test_other_commands_do_not_load_study_plugins(
    toy: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _dist_info(toy, {"twinbench.studies": {"toy": "toy_study:study"}})
    monkeypatch.delitem(sys.modules, "toy_study", raising=False)
    assert cli.main(["data", "list", "--dir", str(toy)]) == 0
    assert "toy_study" not in sys.modules and "error" not in capsys.readouterr().err
    assert cli.main(["reproduce", "toy", "--out", str(toy / "a.txt")]) == 0
    assert "toy_study" in sys.modules


def test_list_shows_the_studies(toy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _dist_info(toy, {"twinbench.studies": {"toy": "toy_study:study"}})
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    studies = out[out.index("studies (twinbench reproduce NAME):") :].splitlines()[1:]
    assert [line.split()[0] for line in studies] == [
        "paper",
        "failure",
        "uncertainty",
        "tradeoff",
        "plants",
        "figures",
        "realdata",
        "toy",
    ]
    assert (
        studies[-1].split(None, 1)[1] == "a toy study  [plug-in: entry point toy = toy_study:study (toy-studies 0.1.0)]"
    )
