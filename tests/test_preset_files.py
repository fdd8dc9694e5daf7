"""Preset files: round trip, and bad values (negative σ, NaN, unknown or missing keys) as one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from twinbench.cli import main
from twinbench.core.errors import TwinbenchError
from twinbench.system import plants


def test_dump_and_load_round_trip(tmp_path: Path) -> None:
    for name in plants.PRESETS:
        p = tmp_path / f"{name}.toml"
        p.write_text(plants.dump_preset_file(plants.preset(name)), encoding="utf-8")
        assert plants.preset(str(p)) == plants.preset(name)


@pytest.mark.parametrize(
    "old,new,expected",
    [
        ("g_box_w_per_k = 0.015", "g_box_w_per_k = -0.015", "must be >= 0"),
        ("g_box_w_per_k = 0.015", "g_box_w_per_k = nan", "finite"),
        ("t_room_c = 21.0", "t_room_celsius = 21.0", "unknown key"),
        ("t_room_c = 21.0\n", "", "t_room_c: missing"),
        ("c_air_j_per_k = 20.0", 'c_air_j_per_k = "twenty"', "expected a number"),
    ],
)
def test_bad_preset_file_gives_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str, expected: str
) -> None:
    text = plants.dump_preset_file(plants.paper())
    assert old in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(old, new, 1), encoding="utf-8")
    with pytest.raises(TwinbenchError, match=expected):
        plants.preset(str(bad))
    assert (
        main(["reproduce", "paper", "--preset", str(bad), "--runs", "1", "--out", str(tmp_path / "out"), "--quiet"])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and expected in err[0]
    assert not (tmp_path / "out").exists()
