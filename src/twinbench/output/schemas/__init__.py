"""JSON Schemas (draft 2020-12) of the files every results folder holds: ``summary.json`` and
``manifest.json``. Shipped with the package; :func:`load` returns one as a dict, and the tests
validate results folders of every kind against them (``jsonschema``, a test dependency only).
"""

from __future__ import annotations

import json
from importlib import resources

NAMES = ("summary", "manifest")
"""The schemas shipped: ``summary.schema.json`` and ``manifest.schema.json``."""


def load(name: str) -> dict[str, object]:
    """The schema ``name`` (one of :data:`NAMES`) as a dict."""
    if name not in NAMES:
        from twinbench.core.errors import TwinbenchError

        raise TwinbenchError(f"unknown schema {name!r} (known: {', '.join(NAMES)})")
    text = resources.files(__name__).joinpath(f"{name}.schema.json").read_text(encoding="utf-8")
    out = json.loads(text)
    assert isinstance(out, dict)
    return out
