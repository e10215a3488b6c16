"""Nearest-neighbour matcher against a brute-force numpy reference."""
from __future__ import annotations

import numpy as np
import pytest

import semloc
from semloc.core.types import LocalFeatures


def feats(desc: np.ndarray, kind: str = "sift") -> LocalFeatures:
    return LocalFeatures(kind, np.zeros((len(desc), 2)), np.ones(len(desc)), desc)


def reference(q, d, mutual, ratio):
    dist = np.linalg.norm(q[:, None] - d[None], axis=2)
    nn = dist.argmin(1)
    out = []
    for i, j in enumerate(nn):
        if mutual and dist[:, j].argmin() != i:
            continue
        if ratio is not None:
            two = np.sort(dist[i])[:2]
            if two[0] > ratio * two[1]:
                continue
        out.append((i, j))
    return np.array(out).reshape(-1, 2)


@pytest.mark.parametrize("unit", [False, True])  # unit-norm descriptors take the similarity path
@pytest.mark.parametrize("mutual,ratio,chunk", [(True, None, 7), (False, 0.8, 2048), (True, 0.9, 5)])
def test_matches_equal_brute_force(mutual, ratio, chunk, unit):
    rng = np.random.default_rng(0)
    d = rng.normal(size=(60, 16)).astype(np.float32)
    q = np.concatenate([d[:30] + 0.05 * rng.normal(size=(30, 16)), rng.normal(size=(20, 16))]).astype(np.float32)
    if unit:
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
    m = semloc.create("matcher", "nearest_neighbor", mutual=mutual, ratio_test=ratio, chunk=chunk).match(feats(q), feats(d))
    assert np.array_equal(m.indices, reference(q, d, mutual, ratio))
    assert len(m) >= 30 if not ratio else len(m) >= 25


def test_empty_and_mismatched_inputs():
    nn = semloc.create("matcher", "nearest_neighbor")
    assert len(nn.match(feats(np.zeros((0, 8))), feats(np.ones((3, 8))))) == 0
    with pytest.raises(ValueError, match="match features of the same kind"):
        nn.match(feats(np.ones((2, 8))), feats(np.ones((2, 16)), "r2d2"))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_unit_path_ties_one_db_row_and_dtypes(dtype):
    """Hand-built cases of the similarity path: a db descriptor repeated (the first of equal neighbours
    is the match, and the ratio test of two equal distances fails), one db row (no second neighbour:
    the ratio test passes), and float64 descriptors kept in float64."""
    e = np.eye(4, dtype=dtype)
    def unit(v):
        return v / np.linalg.norm(v)
    q = np.stack([unit(e[0] + 0.1 * e[3]), e[1], unit(e[2] + 0.1 * e[3])]).astype(dtype)
    d = np.stack([e[1], e[0], e[0], e[2]]).astype(dtype)        # e0 twice: rows 1 and 2
    m = semloc.create("matcher", "nearest_neighbor", mutual=False, ratio_test=None).match(feats(q), feats(d))
    assert m.indices.tolist() == [[0, 1], [1, 0], [2, 3]]
    m = semloc.create("matcher", "nearest_neighbor", mutual=False, ratio_test=0.99).match(feats(q), feats(d))
    assert m.indices.tolist() == [[1, 0], [2, 3]]                # q0's two nearest are equally near
    m = semloc.create("matcher", "nearest_neighbor", mutual=True, ratio_test=0.8).match(feats(q[:1]), feats(d[1:2]))
    assert m.indices.tolist() == [[0, 0]] and m.scores[0] == pytest.approx(1 / np.sqrt(1.01), rel=1e-6)   # cosine


def test_sift_sized_unit_matches_equal_float64_brute_force():
    """At the size of a query (1,500 x 2,000 unit 128-D descriptors, half of them noisy copies), the
    blocked similarity path gives the float64 brute-force reference's matches."""
    rng = np.random.default_rng(1)
    d = rng.random((2000, 128))
    q = np.concatenate([d[:1000] + 0.15 * rng.random((1000, 128)), rng.random((500, 128))])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    sim = q @ d.T
    nn = sim.argmax(1)
    two = -np.sort(-sim, axis=1)[:, :2]
    d1, d2 = 2 - 2 * two[:, 0], 2 - 2 * two[:, 1]
    keep = (sim.argmax(0)[nn] == np.arange(len(q))) & (d1 <= 0.8**2 * d2)
    want = np.stack([np.nonzero(keep)[0], nn[keep]], 1)
    m = semloc.create("matcher", "nearest_neighbor", mutual=True, ratio_test=0.8, chunk=512).match(
        feats(q.astype(np.float32)), feats(d.astype(np.float32)))
    assert len(want) > 300
    assert np.array_equal(m.indices, want)
