"""Benchmark: reading an events file with many annotations, and replaying a recording with it.

Run:  python benchmarks/bench_events_file.py [--annotations 50000] [--samples 2000]

Writes, in a temporary folder, a small recording in the 2021 layout (ns clock, 3 s period) and an
events file ``time,event,code`` with one lid opening and ``--annotations`` set-point annotations
(code ``set_temperature_desired``) spread over it, then times

1. :func:`twinbench.data.recordings.load_events` alone, and
2. ``twinbench replay REC --events EV --approaches KF --quiet`` (in-process, ``cli.main``), whose
   windows, per-window tables and the annotations' figure marks all read the events.

Prints the seconds and the microseconds per annotation. Target (issue 29, item 7): linear — well
under 1 ms per annotation (the quadratic reader took ~16 ms each).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

HEADER = "time,t1,time_t1,t2,time_t2,t3,time_t3,average_temperature,heater_on,fan_on,execution_interval,elapsed"
T0_NS = 1611326938720290000
PERIOD_NS = 3_000_000_000


def write_recording(path: Path, n: int) -> None:
    """A recording of ``n`` samples, the heater switching every 10 samples."""
    lines = [HEADER]
    t_box, on = 25.0, True
    for k in range(n):
        if k % 10 == 0:
            on = t_box < 30.0  # a band around 30 °C
        t_box += 0.4 if on else -0.3
        t = T0_NS + PERIOD_NS * k
        lines.append(f"{t},21.3,{t},{t_box:.3f},{t},{t_box + 0.1:.3f},{t},{t_box + 0.05:.3f},{on},False,3,0.1")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_events(path: Path, n_annotations: int, n_samples: int) -> None:
    """One lid opening and ``n_annotations`` annotations inside the recording's span."""
    span_ns = PERIOD_NS * (n_samples - 1)
    rows = [
        "time,event,code",
        f"{T0_NS + span_ns // 3},Lid Opened,lid_open",
        f"{T0_NS + span_ns // 3 + 30 * 10**9},Lid Closed,lid_close",
    ]
    ann = [T0_NS + (span_ns * (i + 1)) // (n_annotations + 2) for i in range(n_annotations)]
    rows += [f"{t},set point {i},set_temperature_desired" for i, t in enumerate(ann)]
    rows = [rows[0], *sorted(rows[1:], key=lambda r: int(r.split(",")[0]))]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--annotations", type=int, default=50_000)
    ap.add_argument("--samples", type=int, default=2000)
    args = ap.parse_args()

    from twinbench import cli
    from twinbench.data import recordings

    with tempfile.TemporaryDirectory() as tmp:
        rec_path, ev_path = Path(tmp) / "rec.csv", Path(tmp) / "ev.csv"
        write_recording(rec_path, args.samples)
        write_events(ev_path, args.annotations, args.samples)
        rec = recordings.load(rec_path)
        t0 = time.perf_counter()
        ev = recordings.load_events(ev_path, rec)
        t_read = time.perf_counter() - t0
        print(
            f"load_events: {len(ev.kind)} events in {t_read:.3f} s ({1e6 * t_read / args.annotations:.1f} µs per annotation)"
        )
        t0 = time.perf_counter()
        code = cli.main(
            [
                "replay",
                str(rec_path),
                "--events",
                str(ev_path),
                "--approaches",
                "KF",
                "--quiet",
                "--out",
                str(Path(tmp) / "out"),
            ]
        )
        t_replay = time.perf_counter() - t0
        print(
            f"replay --events (exit {code}): {t_replay:.3f} s ({1e6 * t_replay / args.annotations:.1f} µs per annotation, "
            f"{args.samples} samples)"
        )


if __name__ == "__main__":
    main()
