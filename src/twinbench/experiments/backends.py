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
import threading
from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, Protocol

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


SCHEDULER_SCHEMES = ("tcp",)
"""Address schemes ``--scheduler`` accepts: ``tcp://HOST:PORT`` (or ``HOST:PORT``). ``inproc://``
names a scheduler inside this very process (none exists in a command-line run), ``tls://`` needs
certificates twinbench does not configure, ``ucx://`` needs UCX, and ``http(s)://`` is the
dashboard's address, not the scheduler's."""
SCHEDULER_TIMEOUT_S = 20.0
"""Default seconds to wait for the scheduler to answer, and again for its first worker."""


def check_scheduler_address(address: str) -> str:
    """``address`` as ``tcp://HOST:PORT`` if it is one twinbench can use (:data:`SCHEDULER_SCHEMES`),
    else a one-line error naming it; checked before anything is computed."""
    text = address.strip()
    if not text:
        raise TwinbenchError("--scheduler: an empty address; give tcp://HOST:PORT of a dask scheduler")
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    scheme = scheme.lower()
    if scheme not in SCHEDULER_SCHEMES:
        why = {
            "inproc": "an in-process scheduler does not exist in a command-line run",
            "tls": "TLS needs certificates twinbench does not configure",
            "ucx": "UCX transport is not supported",
            "http": "that is a web address (the dashboard?), not the scheduler's",
            "https": "that is a web address (the dashboard?), not the scheduler's",
        }
        reason = why[scheme] if scheme in why else "unknown scheme"
        raise TwinbenchError(f"--scheduler {address!r}: {reason}; give tcp://HOST:PORT")
    host, colon, port = rest.rstrip("/").rpartition(":")
    if not colon or not host.strip("[]") or not port.isdigit() or not 0 < int(port) < 65536 or "/" in host:
        raise TwinbenchError(f"--scheduler {address!r}: expected tcp://HOST:PORT (a port 1-65535)")
    return f"tcp://{host}:{int(port)}"


def _connect(client_type: Any, address: str, timeout_s: float) -> Any:
    """A dask ``Client`` of the scheduler at ``address``, or a one-line error after ``timeout_s``.

    dask's own ``timeout`` bounds the TCP connect but not the handshake: a port that accepts and
    never answers (not a dask scheduler) would hang. So the client is made in a daemon thread that
    is given ``timeout_s`` (plus a second) in all; one that is still waiting is abandoned."""
    wait = f"{timeout_s:g} s"
    made: list[Any] = []
    failed: list[BaseException] = []

    def connect() -> None:
        try:
            made.append(client_type(address, timeout=f"{timeout_s}s"))
        except BaseException as exc:  # reported below, in the caller's thread
            failed.append(exc)

    worker = threading.Thread(target=connect, name="twinbench-dask-connect", daemon=True)
    worker.start()
    worker.join(timeout_s + 1.0)
    if made:
        return made[0]
    if failed:
        exc = failed[0]
        detail = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        raise TwinbenchError(f"cannot reach a dask scheduler at {address} within {wait}: {detail}")
    raise TwinbenchError(f"no dask scheduler answered at {address} within {wait} (is it a dask scheduler's port?)")


@dataclass(frozen=True)
class Dask:
    """A running dask.distributed scheduler at ``address`` (checked when built,
    :func:`check_scheduler_address`); connecting and waiting for a first worker each give up after
    ``timeout_s`` with one line naming the address."""

    address: str
    retries: int = 3
    name: str = "dask"
    timeout_s: float = SCHEDULER_TIMEOUT_S

    def __post_init__(self) -> None:
        object.__setattr__(self, "address", check_scheduler_address(self.address))
        if not (0 < self.timeout_s < 86400):
            raise TwinbenchError(f"--scheduler-timeout must be in (0, 86400) s, got {self.timeout_s!r}")

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, list[Trace]]]:
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError:
            raise TwinbenchError("--scheduler needs dask.distributed: pip install 'twinbench[distributed]'") from None
        wait = f"{self.timeout_s:g} s"
        client = _connect(Client, self.address, self.timeout_s)
        try:
            try:
                client.wait_for_workers(1, timeout=self.timeout_s)
            except Exception:
                raise TwinbenchError(
                    f"the dask scheduler at {self.address} has no workers (none joined within {wait})"
                ) from None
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
