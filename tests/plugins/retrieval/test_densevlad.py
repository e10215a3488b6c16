"""DenseVLAD: dense SIFT against OpenCV's SIFT layout, descriptor shapes, persistence, and retrieval on
the tiny world (the nearest database image among the top 5 for the non-reversed day queries)."""
from __future__ import annotations

import json

import numpy as np
import pytest

import semloc
from semloc.core.io.dataset import Dataset
from semloc.plugins.retrieval.densevlad import dense_sift, kmeans


def test_dense_sift_shapes_normalization_and_orientation():
    img = np.zeros((40, 40), np.float32)
    img[:, 20:] = 1.0  # a vertical edge: gradient along +x, orientation bin 0
    d = dense_sift(img * 255, 3, 4)
    assert d.shape[1] == 128 and np.allclose(np.linalg.norm(d[np.linalg.norm(d, axis=1) > 0], axis=1), 1, atol=1e-5)
    strongest = d.reshape(-1, 16, 8).sum(1).argmax(1)[np.linalg.norm(d, axis=1) > 0]
    assert np.all(strongest == 0)
    assert d.max() <= 0.2 / np.sqrt(5) + 0.5  # clipped before renormalization


def test_kmeans_recovers_separated_clusters():
    rng = np.random.default_rng(0)
    centres = rng.normal(size=(4, 8)) * 10
    x = np.concatenate([c + rng.normal(size=(50, 8)) for c in centres])
    got = kmeans(x, 4, 10, rng)
    assert max(np.min(np.linalg.norm(got - c, axis=1)) for c in centres) < 1.0


def test_describe_needs_fit_and_state_round_trip(tiny_world):
    ds = Dataset.open(tiny_world)
    images = [ds.image(r.name) for r in ds.database]
    dv = semloc.create("retrieval", "densevlad", clusters=16)
    with pytest.raises(RuntimeError, match="before fit"):
        dv.describe(images[0])
    db = dv.fit_describe(images)
    assert db.shape == (19, 18) and np.allclose(np.linalg.norm(db, axis=1), 1, atol=1e-5)
    other = semloc.create("retrieval", "densevlad", clusters=16)
    other.load_state(dv.state())
    assert np.allclose(other.describe(images[3]), db[3], atol=1e-5)


def test_retrieves_the_nearest_database_image(tiny_world, tiny_map):
    cfg, comps = tiny_map
    from semloc.core.localization.localizer import Localizer

    loc = Localizer(cfg, comps)
    meta = json.loads((tiny_world / "synthetic.json").read_text())["queries"]
    ds = loc.ds
    found = {}
    for q in ds.queries:
        if meta[q.name]["reverse"]:
            continue
        top = [n for n, _ in comps.retrieval.query(comps.retrieval.describe(ds.image(q.name)), 5)]
        found.setdefault(q.condition, []).append(meta[q.name]["nearest_db"] in top)
    print("DenseVLAD recall@5 of the nearest database image:", {c: float(np.mean(v)) for c, v in found.items()})
    assert np.mean(found["day"]) >= 0.75
