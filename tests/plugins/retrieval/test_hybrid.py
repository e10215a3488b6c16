import numpy as np
import pytest

import semloc
from semloc.core.errors import ConfigError
from semloc.plugins.retrieval.hybrid import fuse


def test_union_interleaves_without_repeats_and_rrf_ranks():
    a = [("x", 0.9), ("y", 0.8), ("z", 0.7)]
    b = [("y", 0.95), ("w", 0.5), ("x", 0.4)]
    assert [n for n, _ in fuse([a, b], 4, "union")] == ["x", "y", "w", "z"]
    rrf = [n for n, _ in fuse([a, b], 4, "rrf", c=1.0)]
    assert rrf[0] == "y" and set(rrf) == {"x", "y", "z", "w"}  # y: 1/3 + 1/2 beats x: 1/2 + 1/4


@pytest.mark.slow
def test_hybrid_members_state_and_query(tiny_world):
    from semloc.core.io.dataset import Dataset

    ds = Dataset.open(tiny_world)
    images = [ds.image(r.name) for r in ds.database[:8]]
    h = semloc.create("retrieval", "hybrid", first={"name": "densevlad", "clusters": 8},
                      second={"name": "densevlad", "clusters": 16, "seed": 3}, fusion="rrf")
    db = h.fit_describe(images)
    h.index([im.name for im in images], db)
    top = h.query(h.describe(images[2]), 3)
    assert top[0][0] == images[2].name and len(top) == 3
    other = semloc.create("retrieval", "hybrid", first={"name": "densevlad", "clusters": 8},
                          second={"name": "densevlad", "clusters": 16, "seed": 3}, fusion="rrf")
    other.load_state(h.state())
    assert np.allclose(other.describe(images[2]), h.describe(images[2]), atol=1e-5)
    with pytest.raises(ConfigError, match="fusion"):
        semloc.create("retrieval", "hybrid", fusion="max")
