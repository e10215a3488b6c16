"""The dense semantic map on the tiny world: labels against the true surfaces, visibility statistics
against a brute-force recomputation, dynamic classes removed, resumable parts."""
from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from semloc.core.io.dataset import Dataset
from semloc.core.io.mapdir import MapDir, read_points_ply
from semloc.core.labels import DEFAULT_DYNAMIC, ids_of
from semloc.core.synth.world import make_world


@pytest.fixture(scope="module")
def built(tiny_map):
    cfg, _ = tiny_map
    md = MapDir.open_existing(cfg.map_dir)
    return cfg, md, read_points_ply(md.path / "points.ply"), Dataset.open(cfg.dataset.path)


def test_labels_agree_with_the_true_surfaces(built):
    """Each point's voted label equals the label of the nearest triangle of the true scene (db session)."""
    _, _, pts, _ = built
    r = make_world("tiny", 0).renderer("db")
    ans = r.rc.compute_closest_points(o3d.core.Tensor(pts.xyz.astype(np.float32)))
    gid, prim = ans["geometry_ids"].numpy().astype(np.int64), ans["primitive_ids"].numpy().astype(np.int64)
    truth = r.labels[r.offsets[gid] + prim]
    dist = np.linalg.norm(ans["points"].numpy() - pts.xyz, axis=1)
    assert np.median(dist) < 0.1  # fused points lie on the surfaces (voxel 0.25 m)
    assert np.mean(truth == pts.labels) > 0.95, np.mean(truth == pts.labels)
    assert not np.isin(pts.labels, ids_of(list(DEFAULT_DYNAMIC))).any() and len(pts) > 10000


def test_visibility_statistics_match_brute_force(built):
    cfg, md, pts, ds = built
    rng = np.random.default_rng(0)
    sample = rng.choice(len(pts), 40, replace=False)
    with md.h5("depth.h5") as fd, md.h5("visibility.h5") as fv:
        seen_by = {rec.name: set(md.get_array(fv, "", rec.name).tolist()) for rec in ds.database}
        depths = {rec.name: md.get_array(fd, "", rec.name).astype(np.float32) for rec in ds.database}
    for i in sample:
        X = pts.xyz[i]
        dists, dirs = [], []
        for rec in ds.database:
            c = rec.cam_from_world.transform(X[None])[0]
            if c[2] <= 0.05:
                continue
            u, v = rec.camera.project(c[None])[0]
            col, row = int(np.floor(u)), int(np.floor(v))
            if not (0 <= col < rec.camera.width and 0 <= row < rec.camera.height):
                continue
            d = depths[rec.name][row, col]
            sees = d > 0 and abs(c[2] - d) <= cfg.map.depth_tolerance * d
            assert sees == (i in seen_by[rec.name]), (i, rec.name)
            if sees:
                C = rec.cam_from_world.center
                dists.append(np.linalg.norm(X - C))
                dirs.append((X - C) / dists[-1])
        mean = np.sum(dirs, 0) / np.linalg.norm(np.sum(dirs, 0))
        theta = max(np.radians(cfg.map.min_cone_deg), np.max(np.arccos(np.clip(np.array(dirs) @ mean, -1, 1))))
        assert pts.n_obs[i] == len(dists)
        assert np.isclose(pts.d_min[i], min(dists), rtol=1e-5) and np.isclose(pts.d_max[i], max(dists), rtol=1e-5)
        assert np.allclose(pts.view[i], mean, atol=1e-5) and np.isclose(pts.theta[i], theta, atol=1e-5)
        cos = np.array(dirs) @ np.array(dirs).T                                     # the paper's extreme pair
        a, b = np.unravel_index(np.argmin(cos), cos.shape)
        assert np.isclose(pts.spread[i], np.arccos(np.clip(cos[a, b], -1, 1)), atol=1e-4)
        if len(dirs) > 1 and pts.spread[i] > 1e-3:
            half = np.array(dirs[a]) + np.array(dirs[b])
            assert np.allclose(pts.bisector[i], half / np.linalg.norm(half), atol=1e-4)


def test_parts_are_cached_by_config_hash(tiny_map, tmp_path):
    import semloc
    from semloc import pipeline

    cfg, comps = tiny_map
    md = MapDir.open_existing(cfg.map_dir)
    before = {p: dict(v) for p, v in md.meta["parts"].items()}
    stamp = (md.path / "points.ply").stat().st_mtime_ns
    pipeline.build_map(cfg, comps)  # nothing changed: nothing rebuilt
    assert (md.path / "points.ply").stat().st_mtime_ns == stamp and MapDir(cfg.map_dir).meta["parts"] == before
    changed = semloc.compose("localize", [f"dataset.path={cfg.dataset.path}", f"map_dir={cfg.map_dir}", "out=x",
                                          "map=depth", "segmentation=label_files", "map.voxel_size=0.5"])
    assert pipeline.part_hashes(changed)["map"] != before["map"]["hash"]
    assert pipeline.part_hashes(changed)["features/rootsift"] == before["features/rootsift"]["hash"]


def test_colmap_dense_workspace_import(tiny_map, tmp_path):
    """Depth maps brought as a COLMAP dense workspace (stereo/depth_maps/<name>.geometric.bin) give the
    same stored depths as the dataset's own, and the .bin format round-trips."""
    import shutil

    import semloc
    from semloc import pipeline
    from semloc.core.io import colmap_model

    cfg, _ = tiny_map
    ds = Dataset.open(cfg.dataset.path)
    ws = tmp_path / "dense"
    for rec in ds.database:
        path = ws / "stereo" / "depth_maps" / f"{rec.name}.geometric.bin"
        path.parent.mkdir(parents=True, exist_ok=True)
        colmap_model.write_array(path, ds.depth(rec.name))
        assert np.array_equal(colmap_model.read_array(path), ds.depth(rec.name))
    rgbish = np.random.default_rng(0).random((5, 7, 3)).astype(np.float32)
    colmap_model.write_array(tmp_path / "n.bin", rgbish)
    assert np.array_equal(colmap_model.read_array(tmp_path / "n.bin"), rgbish)
    shutil.copytree(cfg.map_dir, tmp_path / "map")
    ccfg = semloc.compose("localize", [f"dataset.path={cfg.dataset.path}", f"map_dir={tmp_path / 'map'}", "out=x",
                                       "map=depth", "segmentation=label_files", "map.depth_source=colmap",
                                       f"map.colmap_workspace={ws}"])
    pipeline.build_map(ccfg, semloc.api.components(ccfg))
    a, b = MapDir.open_existing(cfg.map_dir), MapDir.open_existing(tmp_path / "map")
    with a.h5("depth.h5") as fa, b.h5("depth.h5") as fb:
        for rec in ds.database:
            assert np.array_equal(a.get_array(fa, "", rec.name), b.get_array(fb, "", rec.name))
    assert len(read_points_ply(tmp_path / "map" / "points.ply")) == len(read_points_ply(a.path / "points.ply"))
