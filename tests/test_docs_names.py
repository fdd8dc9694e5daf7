"""The names the README and the docs tell a user to type exist; `--debug`; `list`; where recordings are found.

Every ``twinbench SUB ... --option`` in a code span or block of README.md, CONTRIBUTING.md and
docs/*.md (and every ``COMMAND --option`` span starting with a command name) must parse as that
subcommand and option of :func:`twinbench.cli.build_parser`; every entry-point group named near
the word "group" (docs and docstrings) must be one of :data:`twinbench.core.registry.GROUPS`.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import pytest

from twinbench import cli
from twinbench.core import paths, registry
from twinbench.system import plants

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted((ROOT / "docs").glob("*.md"))]
PLACEHOLDERS = {"NAME", "COMMAND", "...", "…", "toy"}  # "toy": the README's example of a plug-in study name


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def _options(p: argparse.ArgumentParser) -> set[str]:
    return {o for a in p._actions for o in a.option_strings}


def _code_lines(text: str) -> list[str]:
    blocks = re.findall(r"```[a-z]*\n(.*?)```", text, re.S)
    return [*re.findall(r"`([^`\n]+)`", text), *(line for b in blocks for line in b.splitlines())]


def _command_uses(text: str, commands: set[str]) -> list[list[str]]:
    """Token lists after ``twinbench`` (or of a span starting with a command name and an option)."""
    uses: list[list[str]] = []
    for line in _code_lines(text):
        for m in re.finditer(r"(?:^|[\s(])twinbench((?: +[^\s#|;&`)]+)+)", line):
            toks = m.group(1).split()
            if toks[0] != "import":
                uses.append(toks)
        toks = line.split()
        if toks and toks[0] in commands and any(t.startswith("--") for t in toks) and "twinbench" not in toks:
            uses.append(toks)
    return uses


def _check(toks: list[str], parser: argparse.ArgumentParser) -> list[str]:
    p, path, i, bad = parser, [], 0, []
    while i < len(toks) and _subparsers(p) and not toks[i].startswith("-"):
        t = toks[i]
        if t in _subparsers(p):
            p = _subparsers(p)[t]
            path.append(t)
            i += 1
            continue
        if ":" not in t and t not in PLACEHOLDERS and not t.isupper():
            bad.append(f"no subcommand {' '.join(['twinbench', *path, t])!r}")
        break
    for t in toks[i:]:
        if t.startswith("--"):
            option = re.sub(r"[^\w-].*$", "", t.split("=")[0])
            if option not in _options(p) and option not in _options(parser):
                bad.append(f"no option {option!r} of {' '.join(['twinbench', *path])!r}")
    return bad


def test_every_command_and_option_the_docs_name_exists() -> None:
    parser = cli.build_parser()
    commands = set(_subparsers(parser))
    bad, checked = [], 0
    for f in DOCS:
        for toks in _command_uses(f.read_text(encoding="utf-8"), commands):
            checked += 1
            bad += [f"{f.name}: {b} in {' '.join(toks)!r}" for b in _check(toks, parser)]
    assert checked > 50  # the scan sees the docs' commands (it would pass vacuously otherwise)
    assert not bad, "\n".join(bad)


def test_the_checker_catches_a_wrong_name() -> None:
    parser = cli.build_parser()
    assert _check(["reproduce", "papers"], parser) == ["no subcommand 'twinbench reproduce papers'"]
    assert _check(["replay", "X.csv", "--presets", "paper"], parser) == ["no option '--presets' of 'twinbench replay'"]
    assert _check(["--debug", "list"], parser) == [] and _check(["reproduce", "paper", "--runs", "5"], parser) == []


GROUP_NEAR = re.compile(
    r"(?:group|entry points? of)\W{0,8}(?:of\s+)?(?:the group\s+)?``?(twinbench(?:\.\w+)+)`?`?"
    r"|entry-points\.\"(twinbench(?:\.\w+)+)\""
)


def test_every_entry_point_group_named_exists() -> None:
    sources = [*DOCS, *sorted((ROOT / "src" / "twinbench").rglob("*.py")), *sorted((ROOT / "examples").rglob("*.toml"))]
    named = {
        (f.name, g)
        for f in sources
        for m in GROUP_NEAR.finditer(f.read_text(encoding="utf-8"))
        for g in m.groups()
        if g
    }
    assert len({g for _, g in named}) >= 3
    wrong = sorted((f, g) for f, g in named if g not in registry.GROUPS.values())
    assert not wrong, wrong


def test_replay_preset_help_lists_every_preset() -> None:
    replay = _subparsers(cli.build_parser())["replay"]
    (action,) = [a for a in replay._actions if "--preset" in a.option_strings]
    assert action.help is not None
    missing = [name for name in plants.PRESETS if name not in action.help]
    assert not missing


def test_list_names_each_plant_model_fault(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    for name in plants.MODELS:
        model = plants.plant_model(name)
        assert model.faults
        for f in model.faults:
            assert f"fault {f.name}: {f.description}" in out


# --- --debug ----------------------------------------------------------------------------------


def test_debug_shows_the_plugins_own_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "broken_plugin_mod.py").write_text(
        "def deep_helper():\n    return {}['missing key']\n\ndef make(scenario):\n    return deep_helper()\n",
        encoding="utf-8",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    argv = ["reproduce", "paper", "--runs", "1", "--approaches", "broken_plugin_mod:make", "--out", str(tmp_path / "o")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "KeyError" in err  # one line by default
    assert cli.main(["--debug", *argv]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "deep_helper" in err and "broken_plugin_mod.py" in err
    assert err.rstrip().splitlines()[-1].startswith("error: ")  # the one-line message still ends it
    assert not (tmp_path / "o").exists()


def test_debug_on_a_bad_flag_is_still_one_error_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["--debug", "list", "--no-such-flag"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.rstrip().splitlines()[-1].startswith("error: ")


# --- recordings from a source checkout, whatever the install ----------------------------------


def _checkout(tmp_path: Path, name: str = "twinbench") -> Path:
    root = tmp_path / "checkout"
    (root / "sub" / "deeper").mkdir(parents=True)
    (root / "pyproject.toml").write_text(f'[project]\nname = "{name}"\nversion = "0"\n', encoding="utf-8")
    return root


def test_the_working_folders_checkout_is_searched(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = _checkout(tmp_path)
    want = tmp_path / "shared" / "data" / "incubator"
    assert paths.working_checkout_data_dir(root) == want
    assert paths.working_checkout_data_dir(root / "sub" / "deeper") == want
    assert paths.working_checkout_data_dir(tmp_path) is None
    other = _checkout(tmp_path / "x", name="not-twinbench")
    assert paths.working_checkout_data_dir(other / "sub") is None
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "pyproject.toml").write_text("[project\n", encoding="utf-8")
    assert paths.working_checkout_data_dir(tmp_path / "broken") is None
    # an installed (non-editable) copy has no source checkout of its own: the working one is searched
    monkeypatch.setattr(paths, "source_checkout_data_dir", lambda: None)
    monkeypatch.delenv(paths.DATA_ENV, raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    order = paths.data_search_dirs(root / "sub")
    assert order == (("working checkout", want), ("user data dir", tmp_path / "xdg" / "twinbench" / "incubator"))


def test_data_list_from_a_checkout_finds_its_recordings_when_installed_elsewhere(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from twinbench.data import recordings as data

    root = _checkout(tmp_path)
    r = data.RECORDINGS["lid-2021-events"]
    folder = tmp_path / "shared" / "data" / "incubator" / r.folder
    folder.mkdir(parents=True)
    (folder / r.file).write_text("time,event\n", encoding="utf-8")
    monkeypatch.setattr(paths, "source_checkout_data_dir", lambda: None)
    monkeypatch.delenv(paths.DATA_ENV, raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    monkeypatch.chdir(root / "sub")
    assert data.known_path(r.name) == folder / r.file
    assert cli.main(["data", "list"]) == 0
    out = capsys.readouterr().out
    assert f"working checkout {tmp_path / 'shared' / 'data' / 'incubator'}" in " ".join(out.split())
    (line,) = [x for x in out.splitlines() if x.strip().startswith(r.name + " ")]
    assert "present (working checkout), HASH DIFFERS" in line  # found there (a stand-in file, so not the pinned bytes)


@pytest.mark.skipif(sys.platform == "win32", reason="paths")
def test_the_suites_own_checkout_is_not_listed_twice() -> None:
    order = paths.data_search_dirs(ROOT)
    folders = [f for _, f in order]
    assert len(folders) == len(set(folders))


# --- the README's plug-in ----------------------------------------------------------------------


def test_the_readme_plugin_is_the_examples_ewma(monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's 20-line estimator runs and gives the numbers of examples/custom_estimator's EWMA."""
    import numpy as np

    from twinbench.estimators import KnownInputs
    from twinbench.system import plants as plant_presets
    from twinbench.system.scenario import paper_scenario

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "TickEstimate" in b]
    ns: dict[str, object] = {}
    exec(compile(block, "README.md", "exec"), ns)
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "custom_estimator"))
    from custom_estimator.ewma import make_ewma

    scenario = paper_scenario(plant_presets.PRESETS["paper"]())
    mine, theirs = ns["make_ewma"](scenario), make_ewma(scenario)  # type: ignore[operator]
    rng = np.random.default_rng(0)
    sa, sb = mine.init(5), theirs.init(5)
    inputs = KnownInputs(heater=np.ones(5), room_c=np.full(5, 21.0))
    for k in range(6):
        y = 35.0 + 0.1 * k + 0.2 * rng.standard_normal(5)
        sa, ea = mine.step(sa, y, inputs, 3.0 if k else 0.0)
        sb, eb = theirs.step(sb, y, inputs, 3.0 if k else 0.0)
        for field in ea._fields:
            np.testing.assert_allclose(getattr(ea, field), getattr(eb, field), rtol=1e-12, equal_nan=True)
    assert mine.name == "EWMA" and mine.uncertainty_aware
