import numpy as np
import pytest

from semloc.core.nn_index import NNIndex


@pytest.mark.parametrize("backend", ["faiss", "numpy"])
def test_exact_search_matches_brute_force(backend):
    rng = np.random.default_rng(0)
    db = rng.normal(size=(500, 32)).astype(np.float32)
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    q = db[:5] + 0.01 * rng.normal(size=(5, 32)).astype(np.float32)
    sims, idx = NNIndex(db, backend=backend).search(q, 10)
    ref = np.argsort(-(q @ db.T), axis=1)[:, :10]
    assert np.array_equal(idx, ref) and np.all(idx[:, 0] == np.arange(5))
    assert np.allclose(sims, np.take_along_axis(q @ db.T, ref, 1), atol=1e-5)
    assert NNIndex(db, backend=backend).search(q, 10_000)[1].shape == (5, 500)  # k capped


def test_hnsw_finds_the_true_neighbours_and_kind_is_checked():
    rng = np.random.default_rng(1)
    db = rng.normal(size=(3000, 16)).astype(np.float32)
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    _, idx = NNIndex(db, "hnsw").search(db[:50], 1)
    assert np.mean(idx[:, 0] == np.arange(50)) > 0.95
    with pytest.raises(ValueError, match="'exact' or 'hnsw'"):
        NNIndex(db, "ivf")


def test_faiss_and_numpy_rank_ties_and_near_ties_the_same_way():
    """Duplicated descriptors (exact ties) and near-duplicates 1e-7 apart (below float32's summation
    noise): the same indices in the same order from both backends, ties in index order (by hand: the
    duplicate rows 3, 7, 11 of the query come back as 3, 7, 11)."""
    rng = np.random.default_rng(2)
    x = rng.normal(size=(40, 64)).astype(np.float32)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    x[7] = x[11] = x[3]
    x[20] = x[5] + 1e-7
    q = np.stack([x[3], x[5], rng.normal(size=64).astype(np.float32)])
    a = NNIndex(x, backend="faiss").search(q, 6)
    b = NNIndex(x, backend="numpy").search(q, 6)
    assert np.array_equal(a[1], b[1]) and np.allclose(a[0], b[0])
    assert a[1][0, :3].tolist() == [3, 7, 11]
