"""core/blas.py: the OpenBLAS thread count is set for a block and restored after it."""

from __future__ import annotations

import numpy as np
import pytest

from twinbench.core import blas


def test_threads_are_set_inside_and_restored_after(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    np.dot(np.eye(2), np.eye(2))  # numpy's BLAS loaded
    libs = blas._openblas()
    before = [g() for g, _ in libs]
    with blas.threads(1) as n:
        assert n == len(libs)
        assert all(g() == 1 for g, _ in libs)
    assert [g() for g, _ in libs] == before


def test_the_users_setting_wins(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    libs = blas._openblas()
    before = [g() for g, _ in libs]
    with blas.threads(1) as n:
        assert n == 0 and [g() for g, _ in libs] == before
