"""core/blas.py: the BLAS thread count is set for a block and restored after it."""

from __future__ import annotations

import numpy as np
import pytest

from twinbench.core import blas


def test_threads_are_set_inside_and_restored_after(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    np.dot(np.eye(2), np.eye(2))  # numpy's BLAS loaded
    before = blas.blas_threads()
    assert before, "numpy's wheel bundles a BLAS that threadpoolctl finds"
    with blas.threads(1) as n:
        assert n == len(before)
        assert blas.blas_threads() == [1] * n
    assert blas.blas_threads() == before


def test_the_users_setting_wins(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    before = blas.blas_threads()
    with blas.threads(1) as n:
        assert n == 0 and blas.blas_threads() == before
