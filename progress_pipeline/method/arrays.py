"""Column-wise minima and maxima of point arrays.

numpy reduces axis 0 of a C-ordered (N, 3) array through an inner loop three long: ``points.min(axis=0)`` over
3 M points takes 80 ms, each column's own minimum 8 ms (measured, docs/performance.md). A minimum is exact, so
the answers are the same to the bit (NaN included).
"""

from __future__ import annotations

import numpy as np


def column_min(a: np.ndarray) -> np.ndarray:
    """``a.min(axis=0)`` of a 2-D array, column by column."""
    a = np.asarray(a)
    if a.ndim != 2:
        return a.min(axis=0)
    return np.array([a[:, j].min() for j in range(a.shape[1])], dtype=a.dtype)


def column_max(a: np.ndarray) -> np.ndarray:
    """``a.max(axis=0)`` of a 2-D array, column by column."""
    a = np.asarray(a)
    if a.ndim != 2:
        return a.max(axis=0)
    return np.array([a[:, j].max() for j in range(a.shape[1])], dtype=a.dtype)
