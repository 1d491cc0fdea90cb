"""CSR matrices from the three arrays scipy would store, without scipy's checks.

A body's measures and feedback steps build ~190 small sparse matrices (a
gauge's landmark rows, a section's crossing points, a loop's adjacency),
and scipy's constructor spends ~30 us on each checking and casting index
arrays that were built right here: ~5 ms of a ~60 ms body.  :func:`csr`
makes the same object from the same three arrays in under a microsecond.
Callers pass int32 indices (as scipy stores them), float64 data and
``indptr`` of length rows + 1; ``tests/test_csr.py`` checks the result
against scipy's own constructor, so a scipy that stores its matrices
differently fails there, not in a measurement.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse._base import MAXPRINT


def csr(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, shape: tuple[int, int]) -> sparse.csr_matrix:
    """The ``sparse.csr_matrix((data, indices, indptr), shape=shape)`` of data (nnz,) float64,
    indices (nnz,) int32 and indptr (rows + 1,) int32 (kept, not copied; as scipy's constructor
    with these dtypes, indices are neither sorted nor summed)."""
    m = sparse.csr_matrix.__new__(sparse.csr_matrix)
    m._shape = (int(shape[0]), int(shape[1]))
    m.maxprint = MAXPRINT
    m.data, m.indices, m.indptr = data, indices, indptr
    return m
