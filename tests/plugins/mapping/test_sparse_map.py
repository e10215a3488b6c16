"""map=sparse on the tiny world's SfM points: labels against the true surfaces, and localization with it."""
from __future__ import annotations

import shutil

import numpy as np
import open3d as o3d
import pytest

import semloc
from semloc import pipeline
from semloc.core.errors import DatasetError
from semloc.core.io.dataset import Dataset
from semloc.core.io.mapdir import read_points_ply
from semloc.core.synth.world import make_world


@pytest.fixture(scope="module")
def sparse_map(tiny_map, tmp_path_factory):
    cfg, comps = tiny_map
    map_dir = tmp_path_factory.mktemp("sparse") / "map"
    shutil.copytree(cfg.map_dir, map_dir)  # features, retrieval and semantics parts are reused (same hashes)
    scfg = semloc.compose("localize", [f"dataset.path={cfg.dataset.path}", f"map_dir={map_dir}", "out=x", "map=sparse"])
    scomps = semloc.api.components(scfg)
    pipeline.build_map(scfg, scomps)
    return scfg, scomps


def test_sparse_points_are_the_sfm_points_with_true_labels(sparse_map):
    cfg, _ = sparse_map
    pts = read_points_ply(f"{cfg.map_dir}/points.ply")
    model = Dataset.open(cfg.dataset.path).model
    assert 0.5 * len(model.point_ids) < len(pts) <= len(model.point_ids)
    r = make_world("tiny", 0).renderer("db")
    ans = r.rc.compute_closest_points(o3d.core.Tensor(pts.xyz.astype(np.float32)))
    truth = r.labels[r.offsets[ans["geometry_ids"].numpy().astype(np.int64)] + ans["primitive_ids"].numpy().astype(np.int64)]
    assert np.mean(truth == pts.labels) > 0.95 and np.all(pts.n_obs >= 2)


def test_localizes_day_queries_with_the_sparse_map(sparse_map):
    cfg, comps = sparse_map
    res = pipeline.Localizer(cfg, comps).run({"run": True})["run"]
    day = [r for r in res if r.condition == "day"]
    assert sum(r.localized for r in day) >= 3


def test_needs_points(tmp_path, tiny_world):
    data = tmp_path / "d"
    shutil.copytree(tiny_world, data)
    (data / "sparse" / "points3D.txt").write_text("")
    ds = Dataset.open(data)
    ds.model.point_ids = np.zeros(0, np.int64)
    with pytest.raises(DatasetError, match="has no 3D points"):
        semloc.create("map", "sparse").build(ds, tmp_path / "m")
