"""Benchmark: replay of every approach × every built-in detector, compiled, on the January 2021 lid run and a 24 h recording.

Run:  python benchmarks/bench_replay.py [--hours 24] [--repeats 3] [--cli]

No recording of a day is offline (the longest copied one, semi-random-2020, is 2348 samples ≈ 2 h;
the 22 h upstream tempeh-2023 is "upstream only"), so the 24 h one is synthesised from the model:
the ``incubator-2021`` preset's true plant (exact ZOH, :func:`twinbench.system.plants.zoh_matrices`)
under a bang-bang controller on the reading (the preset's band), sample intervals 3.00-3.12 s
(uniform, rounded to 10 ms like the real ones: 3.00-3.16 s on the lid run), room temperature
21 ± 1.5 °C over a day, readings = truth + the mean of two U(±0.5 °C) errors (the averaged DS18S20
pair) and a 3 °C, 60 s drop of the readings every 4 h (a lid-like event, so the re-arm rule runs).

Prints, per recording: the wall time of ``replay.replay`` over every (approach, detector) — the
approaches UADT, MDTS, KF, UKF, UADT-L, MDTS-L, VKF, IKF, PKF, each detector at its default — plus
the alarm-free pass per approach that the results folder's figure uses, best of ``--repeats``
after one warm-up (numba's first compile, ~30 s, is cached on disk and not counted); the
per-sample references on the lid run (``run_kf``: batch_kf per sample; ``run_ukf``: filterpy's UKF)
and the largest difference of the compiled filters from them over every detector.
Targets (issue 15 item 4): 24 h ≤ 10 s, the 467-sample run ≤ 1 s, compiled = reference to 1e-9.
``--cli`` also times the ``twinbench replay`` command on the lid run end to end (imports, kernels
loaded from the cache, figure, folder), wall and CPU of a fresh process.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import benchtools
import numpy as np

from twinbench.core import paths
from twinbench.data import recordings as data
from twinbench.detectors import base as det_mod
from twinbench.studies import replay
from twinbench.system import plants

FIELDS = ("prior_x", "prior_sigma", "innovation_var", "perceived_x", "perceived_sigma")


def synthetic_day(preset: plants.PlantPreset, hours: float, seed: int = 0) -> data.Recording:
    """A recording of ``hours`` synthesised from the preset's truth (module docstring)."""
    rng = np.random.default_rng(seed)
    n = int(hours * 3600 / 3.06) + 1
    dt = np.round(3.0 + rng.uniform(0.0, 0.12, n - 1), 2)
    t = np.r_[0.0, np.cumsum(dt)]
    room = 21.0 + 1.5 * np.sin(2 * np.pi * t / 86400.0)
    mats = {d: plants.zoh_matrices(preset.truth, d) for d in np.unique(dt).tolist()}
    x = np.array([preset.lower_c, preset.lower_c])
    y = np.empty(n)
    heater = np.zeros(n, dtype=np.int8)
    err = rng.uniform(-0.5, 0.5, (n, 2)).mean(axis=1)
    lid = (t % 14400.0 >= 7200.0) & (t % 14400.0 < 7260.0)
    on = 1
    for k in range(n):
        if k > 0:
            ad, bd = mats[float(dt[k - 1])]
            x = ad @ x + bd @ np.array([float(heater[k - 1]), float(room[k - 1])])
        y[k] = x[0] + err[k] - (3.0 if lid[k] else 0.0)
        on = 1 if y[k] < preset.lower_c else (0 if y[k] > preset.upper_c else on)
        heater[k] = on
    return data.Recording(f"synthetic-{hours:g}h", t, y, room, heater, Path("synthetic"), 0, data.LAYOUTS["lid2021"])


def replay_all(rec: data.Recording, preset: plants.PlantPreset, approaches: tuple[str, ...]) -> list[replay.Signals]:
    """What ``twinbench replay`` computes: every (approach, detector) and the alarm-free passes."""
    settings = replay.default_settings(approaches)
    caches = replay.model_caches(preset, approaches)
    out = replay.replay(rec, preset, settings, replay.ReplayConfig(), caches)
    return out + list(replay.alarm_free(rec, preset, approaches, replay.ReplayConfig(), caches).values())


def cli_cost(lid_path: Path, repeats: int, twinbench: str) -> None:
    """``twinbench replay`` of the lid run end to end (default approaches and detectors, figure, the
    results folder), each run a fresh process: best wall and best CPU (user + sys of the child) of
    ``repeats``, after one warm-up (kernels compiled, files cached)."""
    import resource
    import subprocess
    import tempfile

    events = lid_path.parent / "events.csv"
    walls, cpus = [], []
    for i in range(repeats + 1):
        with tempfile.TemporaryDirectory() as tmp:
            argv = [twinbench, "replay", str(lid_path), "--events", str(events), "--preset", "incubator-2021"]
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run([*argv, "--out", str(Path(tmp) / "out"), "--quiet"], check=True, capture_output=True)
            wall = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if i:
            walls.append(wall)
            cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    print(
        f"twinbench replay {lid_path.name} (CLI, fresh process each, best of {repeats}): "
        f"{min(walls):.2f} s wall, {min(cpus):.2f} s CPU (load average {os.getloadavg()[0]:.2f})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=24.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--cli",
        action="store_true",
        help="also time the twinbench replay command end to end on the lid run (the twinbench beside this Python)",
    )
    args = parser.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.2f}, Python {platform.python_version()}"
    )
    preset = plants.incubator_2021()
    approaches = replay.all_approaches()
    n_det = len(det_mod.DETECTORS)
    lid_path = data.known_path("lid-2021", paths.data_search_dirs()[0][1])
    recs = []
    if lid_path.is_file():
        recs.append(data.load(lid_path))
    else:
        print(f"(lid-2021 not found at {lid_path}: skipped)")
    if args.cli and lid_path.is_file():
        import sys

        cli_cost(lid_path, args.repeats, str(Path(sys.executable).parent / "twinbench"))
    recs.append(synthetic_day(preset, args.hours))
    replay_all(recs[0], preset, approaches)  # warm-up: numba cache load / compile
    for rec in recs:
        wall, sigs = benchtools.best_of(args.repeats, lambda: replay_all(rec, preset, approaches))
        alarms = sum(int(s.alarm.sum()) for s in sigs)
        print(
            f"{rec.name}: {rec.n_samples} samples ({rec.time_s[-1] / 3600:.2f} h), {len(approaches)} approaches x "
            f"{n_det} detectors + {len(approaches)} alarm-free = {len(sigs)} passes: {wall:.3f} s "
            f"({alarms} alarms)"
        )
        per = {}
        for a in approaches:
            c = replay.model_cache(preset, a)
            per[a], _ = benchtools.best_of(
                args.repeats, lambda: replay.run(rec, preset, a, det_mod.detector("nis"), replay.ReplayConfig(), c)
            )
        print("  one pass (nis), s: " + "  ".join(f"{a} {v:.4f}" for a, v in per.items()))
    lid = recs[0]
    cfg = replay.ReplayConfig()
    worst = {"KF": 0.0, "UKF": 0.0}
    ref_wall = {"KF": 0.0, "UKF": 0.0}
    for name in det_mod.DETECTORS:
        det = det_mod.detector(name)
        assert isinstance(det, det_mod.Detector)
        for a, ref_fn, fast_fn in (
            ("KF", replay.run_kf, replay.run_kf_fast),
            ("UKF", replay.run_ukf, replay.run_ukf_fast),
        ):
            c = replay.model_cache(preset, a, cfg)
            t0 = time.perf_counter()
            ref = ref_fn(lid, preset, det, cfg, c)  # type: ignore[operator]
            ref_wall[a] += time.perf_counter() - t0
            fast = fast_fn(lid, preset, det, cfg, c)  # type: ignore[operator]
            if not np.array_equal(ref.alarm, fast.alarm):
                raise SystemExit(f"{a}/{name}: alarms differ from the reference")
            worst[a] = max(worst[a], max(float(np.max(np.abs(getattr(ref, f) - getattr(fast, f)))) for f in FIELDS))
    print(
        f"{lid.name}, per-sample references over the {n_det} detectors: run_kf {ref_wall['KF']:.2f} s, "
        f"run_ukf (filterpy) {ref_wall['UKF']:.2f} s; max |compiled - reference|: KF {worst['KF']:.1e}, "
        f"UKF {worst['UKF']:.1e} (target 1e-9)"
    )


if __name__ == "__main__":
    main()
