"""Nearest-neighbour search over global descriptors: faiss when installed (exact inner product by default,
HNSW for very large databases), numpy brute force otherwise. Descriptors are L2-normalized, so inner
product = cosine similarity. Exact search ranks in float64 with ties in index order whichever backend
found the candidates: the same seed gives the same retrieved images with or without faiss."""
from __future__ import annotations

import logging

import numpy as np

logger = logging.getLogger(__name__)


def _faiss():
    try:
        import faiss  # noqa: F401

        return faiss
    except ImportError:
        return None


class NNIndex:
    """Top-k by inner product. kind: `exact` (faiss IndexFlatIP, or numpy) or `hnsw` (faiss HNSW, approximate)."""

    def __init__(self, descriptors: np.ndarray, kind: str = "exact", backend: str = "auto") -> None:
        if kind not in ("exact", "hnsw"):
            raise ValueError(f"index kind must be 'exact' or 'hnsw', got {kind!r}")
        x = np.ascontiguousarray(descriptors, dtype=np.float32)
        if x.ndim != 2:
            raise ValueError(f"descriptors must be (N, D), got {x.shape}")
        faiss = _faiss() if backend in ("auto", "faiss") else None
        if backend == "faiss" and faiss is None:
            raise ImportError("backend=faiss asked for but faiss is not installed (pip install faiss-cpu)")
        if kind == "hnsw" and faiss is None:
            raise ImportError("an HNSW index needs faiss (pip install faiss-cpu)")
        self.backend = "faiss" if faiss is not None else "numpy"
        self.kind = kind
        self.size, self.dim = x.shape
        if faiss is None:
            self._x = x
            return
        if kind == "exact":
            self._index = faiss.IndexFlatIP(self.dim)
        else:
            self._index = faiss.IndexHNSWFlat(self.dim, 32, faiss.METRIC_INNER_PRODUCT)
            self._index.hnsw.efSearch = 128
        self._index.add(x)

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(similarities (Q, k), indices (Q, k)), best first; k is capped at the database size."""
        q = np.ascontiguousarray(np.atleast_2d(queries), dtype=np.float32)
        k = max(0, min(int(k), self.size))
        if k == 0:
            return np.zeros((len(q), 0), np.float32), np.zeros((len(q), 0), np.int64)
        if self.backend == "faiss" and self.kind == "hnsw":
            sims, idx = self._index.search(q, k)
            return sims, idx.astype(np.int64)
        # the candidates (faiss, or numpy in float32), then the ranking in float64 with ties by index, so the
        # same database images come back in the same order with or without faiss (float32 sums in another
        # order swap near-equal similarities; 2k + 10 candidates leave room for that)
        c = min(self.size, 2 * k + 10)
        if self.backend == "faiss":
            _, cand = self._index.search(q, c)
            cand = np.where(cand < 0, 0, cand)              # faiss gives -1 for a query it cannot rank (NaN)
            vecs = self._index.reconstruct_batch(cand.ravel()).reshape(*cand.shape, self.dim)   # no second copy
        else:
            rough = q @ self._x.T
            cand = np.argpartition(-rough, c - 1, axis=1)[:, :c] if c < self.size else \
                np.broadcast_to(np.arange(self.size), rough.shape)
            vecs = self._x[cand]
        cand = np.asarray(cand)
        order0 = np.argsort(cand, axis=1)                  # candidates in index order: stable ties below
        cand = np.take_along_axis(cand, order0, 1)
        vecs = np.take_along_axis(vecs, order0[..., None], 1)
        sims = np.einsum("qd,qcd->qc", q.astype(np.float64), vecs.astype(np.float64))
        order = np.argsort(-sims, axis=1, kind="stable")[:, :k]     # stable: ties in index order
        return np.take_along_axis(sims, order, 1).astype(np.float32), np.take_along_axis(cand, order, 1).astype(np.int64)
