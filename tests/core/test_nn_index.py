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
