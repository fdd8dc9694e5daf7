"""Worked example 3: replay a real recording and read its detections.

    python examples/replay_recording.py [--approaches A,B] [--out DIR]

Replays the January 2021 lid-opening run of the real incubator (recording ``lid-2021`` and its
events ``lid-2021-events``; ``twinbench data list`` shows where they are, ``twinbench data fetch``
downloads them) with the 2020-2021 hardware preset, then reads summary.json: per approach and
detector the latency of each lid opening and the false alarms outside the openings.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from twinbench import cli
from twinbench.data import recordings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--approaches", default="UADT,MDTS,MDTS-R,KF,UKF")
    ap.add_argument("--out", type=Path, default=None, help="parent folder of the results (default: a temporary one)")
    args = ap.parse_args()
    data, events = recordings.known_path("lid-2021"), recordings.known_path("lid-2021-events")
    if not data.is_file():
        raise SystemExit(
            f"{data}: not here; run `twinbench data fetch lid-2021` and `twinbench data fetch lid-2021-events`"
        )
    out = (args.out or Path(tempfile.mkdtemp(prefix="twinbench-example-"))) / "replay"
    code = cli.main(
        [
            "replay",
            str(data),
            "--events",
            str(events),
            "--preset",
            "incubator-2021",
            "--approaches",
            args.approaches,
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    print("\nlatency per lid opening (s; '-' = missed) and false alarms, per approach/detector:")
    for r in summary["results"]:
        lat = ", ".join("-" if o["latency_s"] is None else f"{o['latency_s']:.0f}" for o in r["openings"])
        print(f"  {r['approach'] + '/' + r['detector']:<28} openings: {lat:<10} false alarms: {r['false_alarms']}")
    assert cli.main(["report", str(out)]) == 0


if __name__ == "__main__":
    main()
