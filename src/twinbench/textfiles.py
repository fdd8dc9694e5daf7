"""Reading the text files users hand to twinbench (CSV recordings, TOML presets and experiments).

Every failure is one line naming the file: a missing file, unreadable bytes, invalid TOML.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from twinbench.errors import TwinbenchError


def read_text(path: Path, what: str = "file") -> str:
    """The UTF-8 text of ``path``; ``what`` names the kind of file in the error."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TwinbenchError(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TwinbenchError(f"{path}: cannot read ({exc})") from None


def read_toml(path: Path, what: str) -> dict[str, object]:
    """The parsed TOML of ``path`` (a table)."""
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise TwinbenchError(f"{path}: no such {what}") from None
    except OSError as exc:
        raise TwinbenchError(f"{path}: cannot read ({exc})") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:  # TOML is UTF-8 by definition
        raise TwinbenchError(f"{path}: not valid TOML ({exc})") from None
