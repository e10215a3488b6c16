"""The learned features with their official weights in localization on the tiny world: a hybrid of SIFT,
ALIKED matched by LightGlue and XFeat matched by mutual NN (a matcher per kind) through build-map and
localize, judged against the world's ground-truth poses."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

import semloc
from semloc import pipeline
from semloc.core.io.dataset import Dataset


def test_a_matcher_per_feature_kind_in_the_config():
    cfg = semloc.compose("localize", ["dataset.path=x", "map_dir=y", "out=z", "pipeline=hybrid_disk_lightglue"])
    sift = semloc.api.matcher_options(cfg, "sift")        # the group's node (every option of its Conf) under sift's keys
    assert sift.items() >= {"name": "nearest_neighbor", "mutual": True, "ratio_test": 0.8}.items()
    assert semloc.api.matcher_options(cfg, "disk") == {"name": "lightglue", "features": "disk", "weights": "official:disk_lightglue"}
    # a kind's own options for the run's matcher still merge over the matcher group
    cfg = semloc.compose("localize", ["dataset.path=x", "map_dir=y", "out=z", "features=[xfeat]", "+features.xfeat.matcher.ratio_test=0.9"])
    assert semloc.api.matcher_options(cfg, "xfeat").items() >= {"name": "nearest_neighbor", "mutual": True, "ratio_test": 0.9}.items()
    for name in ("disk", "aliked", "xfeat", "disk_lightglue", "aliked_lightglue"):   # a pipeline per new feature
        cfg = semloc.compose("localize", ["dataset.path=x", "map_dir=y", "out=z", f"pipeline={name}"])
        assert cfg.method.name == name and len(cfg.features) == 1


@pytest.mark.slow
def test_hybrid_of_learned_features_localizes_the_tiny_world(shared, tiny_world, tiny_map, official_file, tmp_path):
    w = shared / "reference" / "official_weights"
    shutil.copytree(tiny_map[0].map_dir, tmp_path / "map")    # SIFT, retrieval, semantics and map parts reused
    lg = official_file("aliked_lightglue")
    cfg = semloc.compose("localize", [
        f"dataset.path={tiny_world}", f"map_dir={tmp_path / 'map'}", "out=x", "features=[sift,aliked,xfeat]",
        f"features.aliked.weights={w / 'shiaoming_aliked/aliked-n16.pth'}", f"features.xfeat.weights={w / 'verlab_xfeat/xfeat.pt'}",
        f"+features.aliked.matcher={{name: lightglue, features: aliked, weights: '{lg}'}}",
        "localize.top_k=5", "localize.top_k_by_condition={}", "localize.conditions=[day,night]"])
    comps = semloc.api.components(cfg)
    assert type(comps.matchers["aliked"]).__name__ == "LightGlue" and type(comps.matchers["xfeat"]).__name__ == "NearestNeighborMatcher"
    pipeline.build_map(cfg, comps)
    res = pipeline.Localizer(cfg, comps).run({"run": True})["run"]
    gt = Dataset.open(tiny_world).query_ground_truth()
    good = [r for r in res if r.localized and all(np.array(r.cam_from_world.errors_to(gt[r.name])) < (0.5, 5.0))]
    # the tiny world's day and night queries: every kind contributes inliers, and most queries are right
    # (ground truth; the SIFT-only run of this world localizes its day queries, test_pipeline)
    assert len(res) >= 4 and len(good) >= len(res) // 2, [(r.name, r.localized, r.reason) for r in res]
    for kind in ("sift", "aliked", "xfeat"):
        assert sum(r.inliers_by_kind.get(kind, 0) for r in good) > 0, kind


def test_a_kinds_own_matcher_without_weights_names_its_own_key(shared, tmp_path, monkeypatch):
    from semloc.core.errors import MissingWeightsError

    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(tmp_path))
    disk = shared / "reference" / "official_weights" / "cvlab_disk" / "depth-save.pth"
    cfg = semloc.compose("localize", [f"dataset.path={tmp_path}", "map_dir=y", "out=z", "pipeline=hybrid_disk_lightglue",
                                      f"features.disk.weights={disk}", "retrieval=densevlad"])
    with pytest.raises(MissingWeightsError, match=r"features\.disk\.matcher\.weights=official:disk_lightglue"):
        semloc.api.components(cfg)
    # a kind's own matcher node without a weights key: LightGlue's own default, still named by the kind's key
    cfg = semloc.compose("localize", [f"dataset.path={tmp_path}", "map_dir=y", "out=z", "features=[sift,disk]",
                                      f"features.disk.weights={disk}",
                                      "+features.disk.matcher={name: lightglue, features: disk}"])
    with pytest.raises(MissingWeightsError, match=r"needs its weights: set features\.disk\.matcher\.weights=official:disk_lightglue"):
        semloc.api.components(cfg)
