"""Choosing which candidate view points to fly: the paper's screening (Algorithm 1)."""

from __future__ import annotations

import heapq

import numpy as np
import scipy.sparse as sp

__all__ = ["screen_views", "screen_views_literal", "as_coverage_matrix"]


def as_coverage_matrix(S, name: str = "S") -> sp.csr_matrix:
    """Validate a (n_sets, n_elements) coverage matrix and return it as a boolean CSR matrix.

    Raises
    ------
    ValueError
        If it is not 2-D or holds values other than 0 and 1 (or NaN).
    """
    m = sp.csr_matrix(S)
    if m.ndim != 2:
        raise ValueError(f"{name} must be 2-D (n_sets, n_elements); got {m.ndim}-D")
    data = m.data
    if data.size and not np.isin(data, (0, 1)).all():
        bad = data[~np.isin(data, (0, 1))][0]
        raise ValueError(f"{name} must hold only 0/1 (bool) entries; found {bad}")
    m = sp.csr_matrix(m, dtype=bool)
    m.eliminate_zeros()
    m.sort_indices()
    return m


def screen_views(S, min_cover: int) -> np.ndarray:
    """Algorithm 1 of the paper: greedily select view points while one covers more than M faces.

    Returns exactly what a literal transcription returns (:func:`screen_views_literal`): while
    max(t) > M, take k = argmax t (the lowest index on ties), select it, and remove the faces k
    covers from every candidate. Implemented with a lazy max-heap over a sparse matrix: a
    candidate's count only falls, so a popped count that is still current is the maximum.
    O(nnz log n) instead of O(N^2) per step.

    Parameters
    ----------
    S : (n_candidates, n_faces) sparse or dense bool
        s_ij = 1 if candidate i covers face j.
    min_cover : int
        The threshold M (>= 0): a candidate is selected only while it covers more than M faces.

    Returns
    -------
    (k,) int64: selected candidate indices in selection order.
    """
    if isinstance(min_cover, bool) or int(min_cover) != min_cover or min_cover < 0:
        raise ValueError(f"min_cover (M) must be a non-negative integer; got {min_cover!r}")
    m = as_coverage_matrix(S)
    indptr, indices = m.indptr, m.indices
    uncovered = np.ones(m.shape[1], dtype=bool)
    counts = np.diff(indptr)
    heap = [(-int(c), i) for i, c in enumerate(counts) if c > min_cover]
    heapq.heapify(heap)
    selected: list[int] = []
    while heap:
        neg, i = heapq.heappop(heap)
        cols = indices[indptr[i] : indptr[i + 1]]
        current = int(uncovered[cols].sum())
        if current != -neg:
            if current > min_cover:
                heapq.heappush(heap, (-current, i))
            continue
        selected.append(i)
        uncovered[cols] = False
    return np.asarray(selected, dtype=np.int64)


def screen_views_literal(S, min_cover: int) -> np.ndarray:
    """Algorithm 1 transcribed literally on a dense matrix: the reference for :func:`screen_views`.

    O(n_candidates * n_faces) per selection; for tests and benchmarks only.
    """
    s = np.asarray(sp.csr_matrix(S, dtype=bool).toarray(), dtype=np.int64)
    t = s.sum(axis=1)
    selected = []
    while t.size and t.max() > min_cover:
        k = int(np.argmax(t))
        selected.append(k)
        s = (1 - s[k][None, :]) * s
        t = s.sum(axis=1)
    return np.asarray(selected, dtype=np.int64)
