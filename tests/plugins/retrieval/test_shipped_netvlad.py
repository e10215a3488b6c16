"""The NetVLAD model shipped in semloc/models (`retrieval=netvlad_synth`, `weights=synth`), on a world it
was not trained on.

It was trained on the `segtrain` worlds with seeds 1 and 2 and its epoch chosen on seed 3 (README, "Shipped
models"); the tiny world (seed 0) here has other streets, buildings and textures. A random-weight network
of the same layout is the control: the bound is one the trained model passes and the control does not.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

import semloc
from semloc.core.evaluation.metrics import retrieval_recall
from semloc.core.types import Camera, Image
from semloc.plugins.retrieval.netvlad import MobileNetVLADNet
from semloc.plugins.segmentation.deeplab import shipped_model_path


@pytest.fixture(scope="module")
def default_world_subset():
    """A held-out retrieval problem from the demo's world (default preset, seed 0), rendered here: the
    first 4 day and 6 night queries and 24 database images (the 2 nearest of each query, the rest spread
    over the city as distractors)."""
    from semloc.core.synth import world as W

    wd = W.make_world("default", 0)
    queries = [q for q in wd.queries if q.condition == "day"][:4] + [q for q in wd.queries if q.condition == "night"][:6]
    centres = np.array([s.pose.center for s in wd.db])
    near = {int(i) for q in queries for i in np.argsort(np.linalg.norm(centres - q.pose.center, axis=1))[:2]}
    rest = [i for i in np.linspace(0, len(wd.db) - 1, 24).astype(int) if i not in near]
    pick = sorted(near | set(rest[: 24 - len(near)]))
    db = {n: rgb for n, rgb, _ in W.render_session("default", 0, "db", names=[wd.db[i].name for i in pick])}
    qs = {}
    for cond in ("day", "night"):
        qs.update({n: (cond, rgb) for n, rgb, _ in W.render_session("default", 0, cond, names=[q.name for q in queries])})
    poses = {s.name: s.pose for s in wd.db + wd.queries}
    return db, qs, poses


def _recall(retriever, subset) -> dict:
    db, qs, poses = subset
    def cam(rgb):
        return Camera("PINHOLE", rgb.shape[1], rgb.shape[0], np.array([500.0, 500.0, rgb.shape[1] / 2, rgb.shape[0] / 2]))
    names = sorted(db)
    retriever.index(names, np.stack([retriever.describe(Image(n, db[n], cam(db[n]))) for n in names]))
    got = {n: [m for m, _ in retriever.query(retriever.describe(Image(n, rgb, cam(rgb))), 5)] for n, (_, rgb) in qs.items()}
    return retrieval_recall(got, {n: poses[n] for n in names}, {n: poses[n] for n in qs}, {n: c for n, (c, _) in qs.items()},
                            ks=(1, 5))


def test_shipped_file_is_small_and_loads_through_the_config():
    path = shipped_model_path("netvlad_synth")
    assert path.stat().st_size <= 10 * 2**20
    cfg = semloc.compose("localize", ["pipeline=hybrid", "weights=synth", "map_dir=m", "out=o"])
    assert cfg.retrieval.weights == "semloc:netvlad_synth" and cfg.retrieval.resize_max == 320
    r = semloc.build("retrieval", cfg.retrieval)
    assert isinstance(r.net, MobileNetVLADNet) and not r.random_weights
    assert semloc.compose("localize", ["retrieval=netvlad_synth", "map_dir=m", "out=o"]).retrieval.weights == "semloc:netvlad_synth"


@pytest.mark.slow
def test_trained_model_retrieves_and_random_weights_do_not(default_world_subset):
    trained = _recall(semloc.create("retrieval", "netvlad", weights="semloc:netvlad_synth", resize_max=320), default_world_subset)
    randoms = []
    for seed in range(3):                                  # same layout, random weights
        control = semloc.create("retrieval", "netvlad", weights="semloc:netvlad_synth", resize_max=320)
        torch.manual_seed(seed)
        control.net = MobileNetVLADNet(control.net.arch).eval()
        randoms.append(_recall(control, default_world_subset))
    # measured (2026-12-17, 10 queries): trained @1 0.7, @5 1.0; random seeds 0-2 @5 0.3, 0.3, 0.2
    assert trained["all"]["@5"] >= 0.8
    assert max(r["all"]["@5"] for r in randoms) <= 0.5


def test_weights_synth_is_one_switch_for_every_netvlad_and_leaves_the_rest():
    from semloc.core.errors import ConfigError

    base = ["map_dir=m", "out=o"]
    fused = semloc.compose("localize", ["pipeline=hybrid_retrieval", "weights=synth", *base]).retrieval
    assert fused.second.weights == "semloc:netvlad_synth" and fused.first.name == "vocab_tree" and "weights" not in fused.first
    dense = semloc.compose("localize", ["pipeline=default", "weights=synth", *base])
    assert dense.retrieval.name == "densevlad" and "weights" not in dense.retrieval
    assert semloc.compose("localize", ["pipeline=hybrid", *base]).retrieval.weights in (None, "")   # default: untouched
    with pytest.raises(ConfigError, match="weights=synth"):
        semloc.compose("localize", ["weights=pitts", *base])


def test_provenance_names_the_retrieval_weights(tiny_map):
    from semloc.core import provenance
    from semloc.core.io.dataset import Dataset

    cfg = semloc.compose("localize", ["pipeline=hybrid", "weights=synth", "features=[sift]", "map_dir=m", "out=o",
                                      f"dataset.path={tiny_map[0].dataset.path}"])
    comps = semloc.api.components(cfg)
    block = provenance.of_components(cfg, comps, Dataset.open(cfg.dataset.path), True)
    assert block["retrieval"] == {"name": "netvlad", "weights": "semloc:netvlad_synth"} and block["weights"] == "synth"
    assert not any("random" in f for f in provenance.flags(block))
