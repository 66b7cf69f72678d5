"""Products of stacks of rows whose every row's result is independent of the stack's size.

The closed loop runs ``m`` runs as rows of one array, and a run must give the same result,
bit for bit, whatever runs share its batch (so that a sweep's file does not depend on how it was
cut into batches). ``A @ B`` with ``A`` of shape ``(m, k)`` goes through BLAS's matrix-matrix
product for ``m >= 2`` (row ``i`` then rounds the same whatever ``m`` is) but through its
matrix-vector product for ``m = 1``, which rounds differently; :func:`matmul` gives one row the
``m >= 2`` path.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def matmul(a: Array, b: Array) -> Array:
    """``a @ b`` for rows ``a (m, k)`` and ``b (k, n)``, each row rounded as in any batch."""
    if a.shape[0] == 1:
        return np.asarray((np.concatenate((a, a)) @ b)[:1])
    return np.asarray(a @ b)
