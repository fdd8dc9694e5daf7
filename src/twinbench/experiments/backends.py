"""Where the tasks of a sweep run: in-process, a local process pool, or a dask.distributed cluster.

A task is one grid point × one block of runs (:class:`Task`); :func:`compute` turns it into the
traces of every approach × detector of that point for those runs. Because run i's numbers depend
only on (seed, i), the results are bit-identical whatever the backend, the block size and the
number of workers.

* ``InProcess``: tasks one after the other (each still uses the cores through the compiled kernels);
* ``ProcessPool(workers)``: ``concurrent.futures`` with spawned workers, each kernel single-threaded;
* ``Dask(address)``: a running ``dask.distributed`` scheduler (``pip install twinbench[distributed]``);
  tasks are submitted with retries, so a task whose worker dies is run again elsewhere.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from twinbench.baselines import sampling, triggered_kf
from twinbench.core.errors import TwinbenchError
from twinbench.detectors import base as detectors
from twinbench.engines import harness, model_loop
from twinbench.engines.harness import Trace
from twinbench.estimators.approaches import approach
from twinbench.experiments.spec import Experiment, ModelSetup, runs_detector


@dataclass(frozen=True)
class Task:
    """Grid point ``point_index`` of the sweep, runs ``run_start`` .. ``run_stop - 1``."""

    point_index: int
    block_index: int
    run_start: int
    run_stop: int
    experiment: Experiment

    @property
    def key(self) -> str:
        return f"p{self.point_index:04d}-b{self.block_index:05d}"


def configs(e: Experiment) -> list[tuple[str, str]]:
    """(approach, detector) pairs of a point: each approach alone, then with each detector it can run
    (:func:`twinbench.experiments.spec.runs_detector`)."""
    out: list[tuple[str, str]] = []
    for name in e.approaches:
        out.append((name, "none"))
        a = approach(name)
        out.extend((name, d) for d in e.detectors if runs_detector(a, d))
    return out


def compute(task: Task) -> list[Trace]:
    """The traces of every (approach, detector) of the task's point for its runs, in :func:`configs` order."""
    e = task.experiment
    runs = np.arange(task.run_start, task.run_stop)
    if isinstance(e.scenario, ModelSetup):
        return _compute_model(e, e.scenario, runs)
    out = []
    for name, d in configs(e):
        det = None if d == "none" else detectors.detector(d)
        if e.triggers is not None and name in triggered_kf.TRIGGERED:  # [triggers]: thresholds of the file
            est = triggered_kf.build(name, e.scenario, e.triggers)
            tr = harness.run_tick(e.scenario, est, runs, e.seed, det)
        elif e.ensemble is not None and name in sampling.SAMPLING:  # [ensemble]: counts of the file
            tr = harness.run_tick(e.scenario, sampling.build(name, e.scenario, e.ensemble), runs, e.seed, det)
        else:
            tr = harness.run_indices(e.scenario, e.approach(name), runs, e.seed, det)
        out.append(tr if tr.detector == d or d == "none" else dataclasses.replace(tr, detector=d))
    return out


def _compute_model(e: Experiment, setup: ModelSetup, runs: np.ndarray) -> list[Trace]:
    """:func:`compute` on a plant model: what :func:`twinbench.engines.model_loop.run` does, for the
    task's runs (run i's numbers depend only on (seed, i): equal to the same rows of ``run``)."""
    sc = setup.build()
    out = []
    for name, d in configs(e):
        a = e.approach(name)
        det = None if d == "none" else detectors.detector(d)
        if a.code is not None:
            tr = model_loop.run_model(sc, a.name, a.code, None, runs, e.seed, det, a.uncertainty_aware)
        else:
            tr = model_loop.run_model(sc, a.name, None, a.make_model_estimator(sc.model), runs, e.seed, det)
        out.append(tr if tr.detector == d or d == "none" else dataclasses.replace(tr, detector=d))
    return out


def tasks_of(exps: list[Experiment], block_runs: int | None) -> list[Task]:
    """Split every point into blocks of ``block_runs`` runs (None: one block per point)."""
    out = []
    for p, e in enumerate(exps):
        size = e.runs if block_runs is None else max(1, int(block_runs))
        for b, start in enumerate(range(0, e.runs, size)):
            out.append(Task(p, b, start, min(start + size, e.runs), e))
    return out


class Backend(Protocol):
    """Runs tasks and yields (task, traces) as each finishes, in any order."""

    name: str

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, list[Trace]]]: ...


@dataclass(frozen=True)
class InProcess:
    name: str = "in-process"

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, list[Trace]]]:
        for t in tasks:
            yield t, compute(t)


def _single_threaded() -> None:
    """Worker initialiser: one numba thread per worker process (the pool supplies the parallelism)."""
    import numba

    numba.set_num_threads(1)


@dataclass(frozen=True)
class ProcessPool:
    workers: int
    name: str = "process-pool"

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise TwinbenchError(f"--workers must be >= 1, got {self.workers}")

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, list[Trace]]]:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_single_threaded) as pool:
            futures = {pool.submit(compute, t): t for t in tasks}
            for f in as_completed(futures):
                yield futures[f], f.result()


@dataclass(frozen=True)
class Dask:
    address: str
    retries: int = 3
    name: str = "dask"

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, list[Trace]]]:
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError:
            raise TwinbenchError("--scheduler needs dask.distributed: pip install 'twinbench[distributed]'") from None
        try:
            client = Client(self.address, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise TwinbenchError(f"cannot reach the dask scheduler at {self.address}: {exc}") from None
        try:
            task_list = list(tasks)
            futures = [
                client.submit(compute, t, key=f"twinbench-{t.key}-{id(t)}", retries=self.retries, pure=False)
                for t in task_list
            ]
            by_key = {f.key: t for f, t in zip(futures, task_list)}
            for f in dask_completed(futures):
                yield by_key[f.key], f.result()
        finally:
            client.close()
