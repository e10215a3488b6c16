"""Nearest-neighbour matching of local descriptors: mutual check and Lowe's ratio test. Unit-norm
descriptors (every semloc feature): blocked BLAS similarities and one compiled pass; others: torch."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numba import njit

from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import Matcher
from semloc.core.types import LocalFeatures, Matches


@dataclass(frozen=True)
class NNConf:
    mutual: bool = True                # keep a pair only if each is the other's nearest neighbour
    ratio_test: float | None = None    # Lowe's ratio on L2 distances (e.g. 0.8); None = off
    max_distance: float | None = None  # reject pairs farther than this L2 distance; None = off
    chunk: int = 2048                  # query rows per block (bounds memory: chunk x N_db floats)

    def __post_init__(self) -> None:
        if self.ratio_test is not None and not 0 < self.ratio_test <= 1:
            raise ValueError(f"ratio_test must be in (0, 1], got {self.ratio_test}")
        if self.chunk < 1:
            raise ValueError("chunk must be >= 1")


def _unit_norm(x: torch.Tensor) -> bool:
    n = torch.linalg.vector_norm(x, dim=1)
    return bool(torch.all((n - 1).abs() < 1e-3))


@njit(cache=True)
def _row_col_best(sim, row_best, row_second, row_arg, col_best, start):
    """One pass over a block of similarities (rows start.. of the query): each row's best and second-best
    value and the best's column (the first on a tie), and the running maximum of every column."""
    n, m = sim.shape
    for i in range(n):
        b, s, a = -np.inf, -np.inf, 0
        for j in range(m):
            v = sim[i, j]
            if v > b:
                s, b, a = b, v, j
            elif v > s:
                s = v
            if v > col_best[j]:
                col_best[j] = v
        row_best[start + i], row_second[start + i], row_arg[start + i] = b, s, a


def nearest_neighbours_unit(
    q: np.ndarray, db: np.ndarray, chunk: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For unit-norm descriptors, from similarities (d^2 = 2 - 2 s): per query row the index of the most
    similar db row, its similarity and the second-best similarity (-inf with one db row), and per db row
    its best similarity to any query row (for the mutual check). One BLAS matrix product per block of
    `chunk` query rows (numpy's OpenBLAS: on AMD CPUs torch's MKL sgemm runs at half its speed) and one
    compiled pass over the block."""
    dt = np.float64 if np.float64 in (q.dtype, db.dtype) else np.float32     # float16 is computed in float32
    q, db = np.ascontiguousarray(q, dt), np.ascontiguousarray(db, dt)
    n = len(q)
    best, second, arg = np.empty(n, dt), np.empty(n, dt), np.empty(n, np.int64)
    col_best = np.full(len(db), -np.inf, dt)
    for start in range(0, n, chunk):
        _row_col_best(q[start : start + chunk] @ db.T, best, second, arg, col_best, start)
    return arg, best, second, col_best


def nearest_neighbours(
    q: torch.Tensor, db: torch.Tensor, chunk: int, need_second: bool
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """For each query row: index and squared L2 distance of its nearest db row (and the 2nd distance);
    for each db row: index of its nearest query row. Blocks of `chunk` query rows bound the memory."""
    db_sq = (db * db).sum(1)
    nn_idx, nn_d, nn_d2 = [], [], []
    col_best = torch.full((db.shape[0],), float("inf"), dtype=db.dtype)
    col_arg = torch.zeros(db.shape[0], dtype=torch.long)
    for start in range(0, q.shape[0], chunk):
        qb = q[start : start + chunk]
        d = ((qb * qb).sum(1, keepdim=True) + db_sq[None] - 2.0 * qb @ db.T).clamp_min_(0)
        k = 2 if need_second and db.shape[0] > 1 else 1
        vals, idx = d.topk(k, dim=1, largest=False)
        nn_idx.append(idx[:, 0])
        nn_d.append(vals[:, 0])
        nn_d2.append(vals[:, 1] if k == 2 else torch.full_like(vals[:, 0], float("inf")))
        cmin, carg = d.min(dim=0)
        better = cmin < col_best
        col_best = torch.where(better, cmin, col_best)
        col_arg = torch.where(better, carg + start, col_arg)
    return torch.cat(nn_idx), torch.cat(nn_d), torch.cat(nn_d2) if need_second else None, col_arg


class NearestNeighborMatcher(Matcher):
    """Mutual nearest neighbours with an optional ratio test; scores are 1 - d^2/2 (cosine for unit descriptors)."""

    Conf = NNConf

    def match(self, feats_q: LocalFeatures, feats_db: LocalFeatures) -> Matches:
        if feats_q.dim != feats_db.dim and len(feats_q) and len(feats_db):
            raise ValueError(
                f"cannot match {feats_q.kind} ({feats_q.dim}-D) with {feats_db.kind} ({feats_db.dim}-D): "
                "match features of the same kind"
            )
        if len(feats_q) == 0 or len(feats_db) == 0:
            return Matches(np.zeros((0, 2)), np.zeros(0))
        c = self.conf
        with torch.no_grad():
            q = torch.from_numpy(np.array(feats_q.descriptors))
            db = torch.from_numpy(np.array(feats_db.descriptors))
            if _unit_norm(q) and _unit_norm(db):
                idx, s1, s2, col_best = nearest_neighbours_unit(q.numpy(), db.numpy(), c.chunk)
                mutual = torch.from_numpy(s1 >= col_best[idx])
                idx, d1 = torch.from_numpy(idx), torch.from_numpy(np.maximum(2 - 2 * s1, 0))
                d2 = torch.from_numpy(np.maximum(2 - 2 * s2, 0))
            else:
                idx, d1, d2, back = nearest_neighbours(q, db, c.chunk, c.ratio_test is not None)
                mutual = back[idx] == torch.arange(len(idx))
            keep = torch.ones_like(idx, dtype=torch.bool)
            if c.mutual:
                keep &= mutual
            if c.ratio_test is not None:
                keep &= d1 <= (c.ratio_test**2) * d2  # squared distances: ratio squared
            if c.max_distance is not None:
                keep &= d1 <= c.max_distance**2
            qi = torch.nonzero(keep).reshape(-1)
        pairs = np.stack([qi.numpy(), idx[qi].numpy()], axis=1)
        return Matches(pairs, (1.0 - 0.5 * d1[qi]).numpy())


@hookimpl
def semloc_register_matcher(register):
    register("nearest_neighbor", NearestNeighborMatcher)


def warm() -> None:
    """Compile (or load from numba's cache) the similarity pass for float32 and float64 descriptors."""
    for dt in (np.float32, np.float64):
        x = np.eye(2, dtype=dt)
        nearest_neighbours_unit(x, x, 2)
