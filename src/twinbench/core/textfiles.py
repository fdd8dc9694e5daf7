"""Reading the text files users hand to twinbench (CSV recordings, TOML presets and experiments).

Every failure is one line naming the file: a missing file, unreadable bytes, invalid TOML.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from twinbench.core.errors import TwinbenchError


def read_text(path: Path, what: str = "file") -> str:
    """The UTF-8 text of ``path``; ``what`` names the kind of file in the error."""
    try:
        return Path(path).read_text(encoding="utf-8-sig")  # a leading byte-order mark is not data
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
        return tomllib.loads(raw.decode("utf-8-sig"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:  # TOML is UTF-8 by definition
        raise TwinbenchError(f"{path}: not valid TOML ({exc})") from None


def read_csv_rows(path: Path, required: tuple[str, ...], what: str = "results file") -> list[dict[str, str]]:
    """The rows of a CSV with a header, as dicts; one-line errors for a missing or empty file, a
    missing required column, or a row whose field count differs from the header's (a truncated file)."""
    import csv

    lines = read_text(path, what).splitlines()
    reader = csv.reader(lines)
    header = next(reader, None)
    if header is None or not any(h.strip() for h in header):
        raise TwinbenchError(f"{path}: empty file (no header)")
    header = [h.strip() for h in header]
    missing = [c for c in required if c not in header]
    if missing:
        raise TwinbenchError(f"{path}: missing column(s) {','.join(missing)} (header: {','.join(header)})")
    rows = []
    for i, r in enumerate(reader, start=2):
        if not r:
            continue
        if len(r) != len(header):
            raise TwinbenchError(f"{path}: row {i}: {len(r)} fields, the header has {len(header)} (truncated file?)")
        rows.append(dict(zip(header, r)))
    return rows


def cell_number(path: Path, row: int, column: str, text: str) -> float:
    """A numeric cell of a results file (empty: NaN); a one-line error naming file, row and column."""
    if text == "":
        return float("nan")
    try:
        return float(text)
    except ValueError:
        raise TwinbenchError(f"{path}: row {row}, column {column}: {text!r} is not a number") from None


def read_json(path: Path, what: str = "results file") -> object:
    """Parsed JSON of ``path``; one-line errors for a missing, unreadable or truncated file."""
    import json

    text = read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise TwinbenchError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}; truncated file?)") from None
