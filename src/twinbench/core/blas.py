"""The BLAS thread count, set for a block of work (through threadpoolctl).

Replay's and calibration's BLAS calls are 2×2 and 4×4 (the Kalman models' matrix exponentials and
Fréchet derivatives, scipy ``expm_frechet``): too small for threads to share, and OpenBLAS's
waiting threads then compete with the work for the cores. Measured on the 2-core machine under a
load of ~3 (``twinbench replay`` of the January 2021 lid run, CPU time): 5.2 s with the default two
threads against 3.2 s with one; the numbers are the same (the per-element order of a BLAS product
does not depend on the thread count, and these products run single-threaded anyway).

threadpoolctl (scikit-learn's package) finds every BLAS library loaded in the process (OpenBLAS,
MKL, BLIS) on every platform; a user's ``OPENBLAS_NUM_THREADS`` wins: then nothing is changed.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import threadpool_info, threadpool_limits


def blas_threads() -> list[int]:
    """The thread count of every BLAS library loaded in this process."""
    return [int(d["num_threads"]) for d in threadpool_info() if d["user_api"] == "blas"]


@contextmanager
def threads(n: int) -> Iterator[int]:
    """Run the block with ``n`` BLAS threads and restore the previous counts after it; yields how
    many libraries were set (0: none loaded, or ``OPENBLAS_NUM_THREADS`` is set)."""
    if "OPENBLAS_NUM_THREADS" in os.environ:
        yield 0
        return
    with threadpool_limits(limits=int(n), user_api="blas"):
        yield len(blas_threads())
