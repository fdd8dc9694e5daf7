"""The BLAS thread count of the OpenBLAS libraries numpy and scipy bundle, set for a block of work.

Replay's and calibration's BLAS calls are 2×2 and 4×4 (the Kalman models' matrix exponentials and
Fréchet derivatives, scipy ``expm_frechet``): too small for threads to share, and OpenBLAS's
waiting threads then compete with the work for the cores. Measured on the 2-core machine under a
load of ~3 (``twinbench replay`` of the January 2021 lid run, CPU time): 5.2 s with the default two
threads against 3.2 s with one; the numbers are the same (the per-element order of a BLAS product
does not depend on the thread count, and these products run single-threaded anyway).

Only the scipy-openblas builds of the numpy/scipy wheels are handled (found among the loaded
libraries by name, ``/proc/self/maps``); elsewhere (MKL, a system BLAS, no ``/proc``) this does
nothing. ``OPENBLAS_NUM_THREADS`` set by the user wins: then nothing is changed either.
"""

from __future__ import annotations

import ctypes
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager

_SYMBOLS = (
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("openblas_get_num_threads", "openblas_set_num_threads"),
)


def _openblas() -> list[tuple[ctypes._CFuncPtr, ctypes._CFuncPtr]]:  # type: ignore[name-defined]
    """(get, set) of every OpenBLAS library loaded in this process."""
    try:
        with open("/proc/self/maps", encoding="utf-8") as f:
            paths = sorted(set(re.findall(r"(/\S*openblas\S*\.so\S*)", f.read())))
    except OSError:
        return []
    out = []
    for p in paths:
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for get, set_ in _SYMBOLS:
            if hasattr(lib, get) and hasattr(lib, set_):
                g, s = getattr(lib, get), getattr(lib, set_)
                g.restype = ctypes.c_int
                s.argtypes = [ctypes.c_int]
                out.append((g, s))
                break
    return out


@contextmanager
def threads(n: int) -> Iterator[int]:
    """Run the block with ``n`` OpenBLAS threads and restore the previous counts after it; yields
    how many libraries were set (0: none found, or ``OPENBLAS_NUM_THREADS`` is set)."""
    if "OPENBLAS_NUM_THREADS" in os.environ:
        yield 0
        return
    libs = _openblas()
    before = [int(g()) for g, _ in libs]
    for _, s in libs:
        s(int(n))
    try:
        yield len(libs)
    finally:
        for (_, s), b in zip(libs, before):
            s(b)
