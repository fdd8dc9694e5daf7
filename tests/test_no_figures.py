"""``--no-figures``: the tables only, the same numbers, and matplotlib never imported."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from twinbench import cli

COMMANDS = (
    ["reproduce", "failure"],
    ["reproduce", "tradeoff"],
    ["reproduce", "uncertainty"],
    ["reproduce", "plants"],
    ["reproduce", "realdata"],
    ["replay"],
)


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c))
def test_every_command_with_a_figure_pass_can_skip_it(command: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        cli.main([*command, "--help"])
    assert stop.value.code == 0
    assert "--no-figures" in capsys.readouterr().out


def test_failure_without_figures_writes_the_same_tables_and_never_imports_matplotlib(tmp_path: Path) -> None:
    argv = ["reproduce", "failure", "--runs", "2", "--no-sweep", "--approaches", "PT,MDTS", "--quiet"]
    bare, drawn = tmp_path / "bare", tmp_path / "drawn"
    code = (
        "import sys\nfrom twinbench.cli import main\n"
        f"rc = main({[*argv, '--no-figures', '--out', str(bare)]!r})\n"
        "print(rc, 'matplotlib' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.splitlines()[-1] == "0 False"
    assert cli.main([*argv, "--out", str(drawn)]) == 0
    assert sorted(p.name for p in bare.iterdir()) == ["detections.csv", "manifest.json", "summary.json"]
    assert (drawn / "failure.png").is_file()
    assert (bare / "detections.csv").read_bytes() == (drawn / "detections.csv").read_bytes()
    assert _results(bare / "summary.json") == _results(drawn / "summary.json")


def _results(path: Path) -> object:
    """A summary.json without its wall times (this machine's, not results)."""

    def strip(x: object) -> object:
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k != "wall_time_s"}
        return [strip(v) for v in x] if isinstance(x, list) else x

    return strip(json.loads(path.read_text(encoding="utf-8")))
