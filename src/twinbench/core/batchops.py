"""Small linear algebra over a batch, bit-identical whatever the batch size.

BLAS kernels (what ``@`` and ``einsum`` may call) choose blocking and FMA paths by matrix size, so
``x @ F.T`` for 100 runs and for 1 run can differ in the last bit — and then results would depend
on how runs are split into tasks. These helpers spell the products out as element-wise multiply-adds
over the (tiny) inner dimension, in a fixed order, so every run's numbers depend only on that run.
Shapes: batch axis first; ``m`` may be shared (2-D) or per run (3-D).
"""

from __future__ import annotations

import numpy as np


def mv(m: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product: m (j, k) or (n, j, k), x (n, k) -> (n, j)."""
    k = x.shape[-1]
    acc: np.ndarray = m[..., 0] * x[:, None, 0]
    for i in range(1, k):
        acc = acc + m[..., i] * x[:, None, i]
    return acc


def mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched matrix product: a (…, i, k), b (…, k, j) -> (…, i, j); either may be shared (2-D)."""
    k = a.shape[-1]
    acc: np.ndarray = a[..., :, 0, None] * b[..., None, 0, :]
    for t in range(1, k):
        acc = acc + a[..., :, t, None] * b[..., None, t, :]
    return acc


def transpose(a: np.ndarray) -> np.ndarray:
    """Swap the last two axes."""
    return np.swapaxes(a, -1, -2)


def sandwich(a: np.ndarray, p: np.ndarray) -> np.ndarray:
    """a p aᵀ for a batch (a shared or per run)."""
    return mm(mm(a, p), transpose(a))
