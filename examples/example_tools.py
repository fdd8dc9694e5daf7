"""What the worked examples share: their command line and a ``twinbench run`` of an experiment text.

Not an example itself: the scripts beside it import it (run as ``python examples/NAME.py``, this
folder is on ``sys.path``).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from twinbench import cli


def arguments(doc: str, runs: int | None = None, prefix: str = "twinbench-example-") -> tuple[argparse.Namespace, Path]:
    """The example's command line (described by the first line of its docstring): ``--out DIR``,
    and ``--runs N`` when ``runs`` (its default) is given. Returns the arguments and the parent
    folder of the results: ``--out`` (made if missing) or a new temporary one named ``prefix...``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    if runs is not None:
        ap.add_argument("--runs", type=int, default=runs)
    ap.add_argument("--out", type=Path, default=None, help="parent folder of the results (default: a temporary one)")
    args = ap.parse_args()
    if args.out is None:
        return args, Path(tempfile.mkdtemp(prefix=prefix))
    args.out.mkdir(parents=True, exist_ok=True)
    return args, args.out


def run_and_compare(text: str, toml: Path, out: Path, heading: str, fmt: str, reference: str = "MDTS") -> None:
    """Write the experiment ``text`` to ``toml`` and ``twinbench run`` it into ``out``; print the
    ``heading``, then ``twinbench compare`` of its labels against ``reference`` in the format ``fmt``."""
    toml.write_text(text, encoding="utf-8")
    assert cli.main(["run", str(toml), "--out", str(out), "--quiet"]) == 0
    print(heading)
    assert cli.main(["compare", str(out), "--reference", reference, "--format", fmt]) == 0
