"""Sweeps through every backend give the same tables; an interrupted sweep resumes to the same tables."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twinbench.cli import main
from twinbench.experiments import backends, runner
from twinbench.experiments import spec as experiments

sys.path.insert(0, str(Path(__file__).parent))
from conftest import experiment_text

SWEEP = experiment_text(
    name="tiny-sweep", runs=4, seed=7, duration_s=90.0, approaches=["UAPT", "MDTS", "BKF"], detectors=["consistency"]
) + experiment_text(sweep={"mdts.reliability_limit_c": [0.2, 0.3]})
TABLES = ("switch_errors.csv", "runs.csv", "uncertainty.csv", "trace_run0.csv", "summary.json")


@pytest.fixture()
def sweep_file(tmp_path: Path) -> Path:
    p = tmp_path / "sweep.toml"
    p.write_text(SWEEP, encoding="utf-8")
    return p


def _tables(folder: Path) -> dict[str, bytes]:
    return {name: (folder / name).read_bytes() for name in TABLES}


def _run(args: list[str]) -> int:
    return main(["run", *args, "--quiet"])


def test_tasks_split_runs_into_blocks(sweep_file: Path) -> None:
    exps = experiments.load(sweep_file)
    tasks = backends.tasks_of(exps, 3)
    assert [(t.point_index, t.run_start, t.run_stop) for t in tasks] == [(0, 0, 3), (0, 3, 4), (1, 0, 3), (1, 3, 4)]
    assert len(backends.tasks_of(exps, None)) == 2


def test_blocking_and_process_pool_give_identical_tables(sweep_file: Path, tmp_path: Path) -> None:
    assert _run([str(sweep_file), "--out", str(tmp_path / "a")]) == 0
    assert _run([str(sweep_file), "--out", str(tmp_path / "b"), "--task-runs", "1"]) == 0
    assert _run([str(sweep_file), "--out", str(tmp_path / "c"), "--workers", "2", "--task-runs", "2"]) == 0
    a = _tables(tmp_path / "a")
    assert a == _tables(tmp_path / "b")
    assert a == _tables(tmp_path / "c")
    assert not (tmp_path / ".a.tasks").exists()


def test_dask_local_cluster_gives_identical_tables(sweep_file: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed")
    assert _run([str(sweep_file), "--out", str(tmp_path / "ref")]) == 0
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        code = _run(
            [
                str(sweep_file),
                "--out",
                str(tmp_path / "dask"),
                "--scheduler",
                cluster.scheduler_address,
                "--task-runs",
                "2",
            ]
        )
    assert code == 0
    assert _tables(tmp_path / "ref") == _tables(tmp_path / "dask")


def test_interrupted_sweep_resumes_to_identical_tables(sweep_file: Path, tmp_path: Path) -> None:
    assert _run([str(sweep_file), "--out", str(tmp_path / "ref"), "--task-runs", "1"]) == 0
    out = tmp_path / "resumed"
    store = tmp_path / ".resumed.tasks"
    cmd = [sys.executable, "-m", "twinbench", "run", str(sweep_file), "--out", str(out), "--task-runs", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(store.glob("p*-b*.pkl"))) < 2 and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = len(list(store.glob("p*-b*.pkl")))
    assert finished >= 2, "the sweep did not store any task before it was killed"
    if finished == 8 and out.exists():
        pytest.skip("the sweep finished before it could be interrupted")
    assert not out.exists(), "an interrupted run must not leave a results folder"
    assert _run([str(sweep_file), "--out", str(out), "--task-runs", "1"]) == 0
    assert _tables(tmp_path / "ref") == _tables(out)


def test_store_of_another_experiment_is_refused(sweep_file: Path, tmp_path: Path) -> None:
    exps = experiments.load(sweep_file)
    store = tmp_path / "store"
    store.mkdir()
    (store / "fingerprint.txt").write_text("something else\n", encoding="utf-8")
    with pytest.raises(Exception, match="different experiment"):
        runner.run_experiments(exps, None, backends.InProcess(), 2, store)


def test_dask_worker_killed_mid_sweep_is_retried(sweep_file: Path, tmp_path: Path) -> None:
    """Kill a dask worker process while the sweep runs: its task is rerun, the tables are unchanged."""
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed")
    import threading

    sweep_file = tmp_path / "longer.toml"  # long enough that the kill lands mid-sweep
    sweep_file.write_text(SWEEP.replace("duration_s = 90.0", "duration_s = 600.0"), encoding="utf-8")
    assert _run([str(sweep_file), "--out", str(tmp_path / "ref"), "--task-runs", "1"]) == 0
    out = tmp_path / "killed"
    store = tmp_path / ".killed.tasks"
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        pids = client.run(os.getpid)
        codes: list[int] = []
        worker = threading.Thread(
            target=lambda: codes.append(
                _run([str(sweep_file), "--out", str(out), "--scheduler", cluster.scheduler_address, "--task-runs", "1"])
            )
        )
        worker.start()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list(store.glob("p*-b*.pkl")) and worker.is_alive():
            time.sleep(0.05)
        done_at_kill = len(list(store.glob("p*-b*.pkl")))
        running_at_kill = worker.is_alive()
        for victim in sorted(pids.values())[:1]:
            os.kill(victim, signal.SIGKILL)
        worker.join(timeout=300)
    assert running_at_kill and 1 <= done_at_kill < 8, (running_at_kill, done_at_kill)
    assert codes == [0]
    assert _tables(tmp_path / "ref") == _tables(out)
