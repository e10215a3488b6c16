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
