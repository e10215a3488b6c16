"""Vocabulary tree on the tiny world: recall of the nearest database image for day queries, spatial
re-ranking does not lower it, and a save/load round trip gives identical results.

The tiny world has 19 database images, so recall is measured at k=5 (k=20 would include them all)."""
from __future__ import annotations

import json

import numpy as np

import semloc
from semloc.core.io.dataset import Dataset


def test_recall_rerank_and_round_trip(tiny_world):
    ds = Dataset.open(tiny_world)
    meta = json.loads((tiny_world / "synthetic.json").read_text())["queries"]
    db_images = [ds.image(r.name) for r in ds.database]
    tree = semloc.create("retrieval", "vocab_tree", rerank=10)
    descs = tree.fit_describe(db_images)
    assert descs.shape == (19, 1000) and np.allclose(np.linalg.norm(descs, axis=1), 1, atol=1e-5)
    tree.index([r.name for r in ds.database], descs)
    from semloc.core.evaluation.metrics import retrieval_recall

    day = [q for q in ds.queries if q.condition == "day" and not meta[q.name]["reverse"]]
    gt = {q.name: p for q, p in ((q, ds.query_ground_truth()[q.name]) for q in day)}
    poses = {r.name: r.cam_from_world for r in ds.database}
    plain = {q.name: [n for n, _ in tree.query(tree.describe(ds.image(q.name)), 5)] for q in day}
    reranked = [tree.query_image(ds.image(q.name), 5) for q in day]
    rer = {q.name: [n for n, _ in r] for q, r in zip(day, reranked)}
    # a database image counts when it sees the same scene (within 10 m and 45 degrees), as in `evaluate`
    r_plain = retrieval_recall(plain, poses, gt, {}, ks=(1, 5))["all"]
    r_rer = retrieval_recall(rer, poses, gt, {}, ks=(1, 5))["all"]
    print("vocab tree recall (day): plain", r_plain, "re-ranked", r_rer)
    # 4 queries, 25 points each: measured 4/4 at @5 on the point-sampled capture, 3/4 on the supersampled
    # one (the bound sits at today's value; re-ranking never loses)
    assert r_rer["@5"] >= 0.75 and r_rer["@1"] >= r_plain["@1"] and r_rer["@5"] >= r_plain["@5"]
    loaded = semloc.create("retrieval", "vocab_tree", rerank=10)
    loaded.load_state(tree.state())
    loaded.index([r.name for r in ds.database], descs)
    assert [loaded.query_image(ds.image(q.name), 5) for q in day] == reranked
