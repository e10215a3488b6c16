"""map=mvs end to end on the tiny world (coarse settings for speed): depth maps at camera resolution
close to the truth where kept, a semantic point cloud, and a resumable PatchMatch part."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import semloc
from semloc import pipeline
from semloc.core.io.dataset import Dataset
from semloc.core.io.mapdir import MapDir, read_points_ply
from semloc.plugins.mapping.mvs import patchmatch as P

FAST = ["map=mvs", "map.patchmatch.scale=0.5", "map.patchmatch.levels=2", "map.patchmatch.iterations=2",
        "map.patchmatch.fine_iterations=1", "map.patchmatch.num_sources=3", "map.patchmatch.tau=0.02"]


def _filtered_depth_against_truth(md: MapDir, ds: Dataset) -> tuple[float, np.ndarray]:
    """(mean share of pixels with a depth, relative errors of those depths) of the map's depth.h5."""
    kept, errs = [], []
    with md.h5("depth.h5") as f:
        for rec in ds.database:
            d = md.get_array(f, "", rec.name).astype(np.float32)
            assert d.shape == (rec.camera.height, rec.camera.width)
            gt = ds.depth(rec.name)
            ok = (d > 0) & (gt > 0)
            kept.append(ok.mean())
            errs.append(np.abs(d[ok] - gt[ok]) / gt[ok])
    return float(np.mean(kept)), np.concatenate(errs)


@pytest.mark.slow
def test_mvs_map_builds_filters_and_resumes(tiny_world, tmp_path, monkeypatch):
    # one process (executor.workers=1): the recordings below see the calls PatchMatch makes
    cfg = semloc.compose("build_map", [f"dataset.path={tiny_world}", f"map_dir={tmp_path}", *FAST, "executor.workers=1"])
    comps = semloc.api.components(cfg)
    pipeline.build_map(cfg, comps)
    ds = Dataset.open(tiny_world)
    md = MapDir.open_existing(tmp_path)
    assert md.meta["parts"]["map"]["builder"] == "mvs"
    kept, e = _filtered_depth_against_truth(md, ds)
    print(f"\nmap=mvs (half resolution): {100 * kept:.1f}% of pixels kept, median relative error {np.median(e):.4f}")
    # half resolution, forward-moving street cameras, triangulated SfM points: measured 36.3 % kept at 1.89 %
    # error with the exact warp and every candidate in every round (the defaults since issue 16's compiled
    # cost; 25.8 % at 3.2 % before, N = 2 8.0 % at 2.0 %); full resolution is in benchmarks/mvs.py
    assert kept > 0.25 and np.median(e) < 0.03
    assert len(read_points_ply(tmp_path / "points.ply")) > 1000
    # other geometric options redo the geometric rounds only, from the stored photometric maps; back to the
    # first options, the same again
    real, geometric = P.estimate, []

    def recording(*a, **k):
        geometric.append(k.get("src_depths") is not None)
        return real(*a, **k)

    monkeypatch.setattr(P, "estimate", recording)
    for over in (["+map.patchmatch.geom_weight=0.5"], []):
        geometric.clear()
        c2 = semloc.compose("build_map", [f"dataset.path={tiny_world}", f"map_dir={tmp_path}", *FAST, *over,
                                          "executor.workers=1"])
        pipeline.build_map(c2, semloc.api.components(c2))
        assert geometric == [True] * len(ds.database)
    monkeypatch.setattr(P, "estimate", real)
    # a second build with the same config runs no PatchMatch
    calls = []

    class Called(Exception):
        pass

    def estimate(*a, **k):
        calls.append(1)
        raise Called

    monkeypatch.setattr(P, "estimate", estimate)
    md.meta["parts"]["map"]["done"] = False
    md._save()
    pipeline.build_map(cfg, semloc.api.components(cfg))
    assert calls == []
    # a stricter filter (N = 2) reuses the raw depth maps and keeps fewer, more accurate depths
    strict = semloc.compose("build_map", [f"dataset.path={tiny_world}", f"map_dir={tmp_path}", *FAST, "map.patchmatch.min_views=2",
                                          "executor.workers=1"])
    pipeline.build_map(strict, semloc.api.components(strict))
    assert calls == []
    kept2, e2 = _filtered_depth_against_truth(md, ds)
    print(f"N=2: {100 * kept2:.1f}% kept, median relative error {np.median(e2):.4f}")
    assert 0 < kept2 < kept and np.median(e2) < np.median(e)
    # the half-resolution depth interpolated at the camera's pixels (upsample=bilinear) reuses the raw maps too
    # and lies nearer the true depth than the 2-pixel staircase of the nearest PatchMatch pixel
    smooth = semloc.compose("build_map", [f"dataset.path={tiny_world}", f"map_dir={tmp_path}", *FAST,
                                          "map.patchmatch.upsample=bilinear", "executor.workers=1"])
    pipeline.build_map(smooth, semloc.api.components(smooth))
    assert calls == []
    kept3, e3 = _filtered_depth_against_truth(md, ds)
    print(f"upsample=bilinear: {100 * kept3:.1f}% kept, median relative error {np.median(e3):.4f}")
    assert abs(kept3 - kept) < 0.02 and np.median(e3) < np.median(e)
    # other PatchMatch options redo the raw depth maps
    other = semloc.compose("build_map", [f"dataset.path={tiny_world}", f"map_dir={tmp_path}", *FAST, "map.patchmatch.num_sources=2",
                                         "executor.workers=1"])
    with pytest.raises(Called):
        pipeline.build_map(other, semloc.api.components(other))
    assert len(calls) == 1


@pytest.mark.slow
def test_localizes_from_a_map_built_from_the_images_alone(tiny_world, tmp_path):
    """map=mvs with triangulated SfM points on a copy of the tiny world whose ground-truth depth folder is
    moved away for the whole run (nothing can read it by mistake): queries are localized, judged against
    the world's true poses, and every output says the depth came from MVS with no ground truth in it."""
    import json
    import shutil

    from semloc.commands import evaluate_results

    world = tmp_path / "world"
    shutil.copytree(tiny_world, world)
    shutil.move(str(world / "depth"), str(tmp_path / "depth_moved_away"))
    cfg = semloc.compose("localize", [f"dataset.path={world}", f"map_dir={tmp_path / 'map'}", f"out={tmp_path / 'out'}",
                                      "map=mvs", "map.sfm=triangulate"])
    comps = semloc.api.components(cfg)
    pipeline.build_map(cfg, comps)
    assert not (world / "depth").exists()
    loc = pipeline.Localizer(cfg, comps)
    res = loc.run({"semantic": True})["semantic"]
    block = pipeline.write_results(tmp_path / "out", res, {"semantic": True, "provenance": loc.provenance(True)})
    assert block["depth"]["source"] == "mvs" and block["depth"]["ground_truth"] == []
    assert block["depth"]["sfm_points"] == "triangulated from the images"
    evaluate_results(str(world), tmp_path / "out")
    ev = json.loads((tmp_path / "out" / "eval.json").read_text())
    hits = {c: [round(r * v["num_queries"]) for r in v["recall"]["benchmark"]] for c, v in ev["conditions"].items()}
    # the depth the map lifts with, against the truth that was out of reach during the build
    errs, kept = [], []
    md = MapDir.open_existing(tmp_path / "map")
    with md.h5("depth.h5") as f:
        for rec in Dataset.open(world).database:
            d = md.get_array(f, "", rec.name).astype(np.float32)
            gt = np.load(tmp_path / "depth_moved_away" / Path(rec.name).with_suffix(".npy"))
            ok = (d > 0) & (gt > 0)
            kept.append(ok.mean())
            errs.append(np.abs(d[ok] - gt[ok]) / gt[ok])
    e = np.concatenate(errs)
    print(f"\nmap=mvs from images alone: queries within (0.25 m, 2) / (0.5 m, 5) / (5 m, 10): {hits}; "
          f"{100 * np.mean(kept):.1f}% of pixels with a depth, median relative error {100 * np.median(e):.2f}%")
    # measured with the defaults since issue 16's compiled cost (exact warp, every candidate in every round):
    # 5 / 5 / 5 of 12 queries, 42.8 % of the pixels with a depth at 0.96 % median error (map=depth on this
    # world: 4 of 12 within (0.25 m, 2)); before, in two runs, 1 / 1 / 3 and 1 / 3 / 4, 30.0 % at 1.50 %.
    # The tiny world's 320x240 forward-moving capture is where MVS is weakest; the accuracy targets are
    # measured on the default world (docs/mvs_log.md). Asked here: localization from images alone happens, on
    # depth close to the truth.
    assert hits["all"][0] >= 2 and hits["all"][2] >= 3
    assert np.median(e) < 0.015 and np.mean(kept) > 0.3
    # localize.lift=sfm_then_depth on the same map: database keypoints on a triangulated observation take its
    # SfM point, and every such point is one of the map's triangulated points
    from semloc.core.io import colmap_model

    c2 = semloc.compose("localize", [f"dataset.path={world}", f"map_dir={tmp_path / 'map'}", f"out={tmp_path / 'out2'}",
                                     "map=mvs", "map.sfm=triangulate", "localize.lift=sfm_then_depth", "localize.max_queries=3"])
    loc2 = pipeline.Localizer(c2, semloc.api.components(c2))
    sfm = colmap_model.read_text(tmp_path / "map" / "sfm" / "triangulated")
    lifted = 0
    with loc2.stores():
        for q in loc2.ds.queries[:3]:
            feats_q, _ = loc2._query_features(q.name, loc2.ds.image(q.name, q.camera))
            for name in list(loc2.db)[:6]:
                entry = {"dynamic_dropped": 0}
                corr = loc2.match_and_lift(feats_q, name, entry)
                n = entry.get("sfm_lifted", 0)
                lifted += n
                if n:   # the snapped 3D points are SfM points, not depth lookups
                    d = np.linalg.norm(corr.points3d[:, None] - sfm.xyz[None], axis=2).min(1)
                    assert np.sum(d < 1e-9) >= n - entry["dynamic_dropped"]
    assert lifted > 0
    res2 = loc2.run({"semantic": True})["semantic"]
    assert len(res2) == 3 and not any(r.error for r in res2)
    from semloc.core.provenance import flags

    assert any(f.startswith("lift=sfm_then_depth (r=1 px)") for f in flags(loc2.provenance(True)))
    # localize.lift=sfm (the triangulated map's reference): every match lifts to an SfM point, none by depth
    c3 = semloc.compose("localize", [f"dataset.path={world}", f"map_dir={tmp_path / 'map'}", f"out={tmp_path / 'out3'}",
                                     "map=mvs", "map.sfm=triangulate", "localize.lift=sfm", "localize.max_queries=3"])
    loc3 = pipeline.Localizer(c3, semloc.api.components(c3))
    total = 0
    with loc3.stores():
        q = loc3.ds.queries[0]
        feats_q, _ = loc3._query_features(q.name, loc3.ds.image(q.name, q.camera))
        for name in list(loc3.db)[:6]:
            corr = loc3.match_and_lift(feats_q, name, {"dynamic_dropped": 0})
            total += len(corr)
            if len(corr):
                assert np.linalg.norm(corr.points3d[:, None] - sfm.xyz[None], axis=2).min(1).max() < 1e-9
    assert total > 0
    assert not any(f.startswith("lift=") for f in flags(loc.provenance(True)))

    # map.lift_fill=neighbours on the same map: the PatchMatch maps are reused, depth.h5 and the fused points
    # (the paper's map) stay as they were, the keypoints lift by the filled depth, and the outputs say so
    def arrays(name):
        with md.h5(name) as f:
            return {rec.name: md.get_array(f, "", rec.name).astype(np.float32) for rec in Dataset.open(world).database}

    paper, points = arrays("depth.h5"), read_points_ply(tmp_path / "map" / "points.ply")
    with loc.stores():
        q = loc.ds.queries[0]
        feats_q, _ = loc._query_features(q.name, loc.ds.image(q.name, q.camera))
        n_paper = sum(len(loc.match_and_lift(feats_q, name)) for name in list(loc.db)[:6])
    c3 = semloc.compose("localize", [f"dataset.path={world}", f"map_dir={tmp_path / 'map'}", f"out={tmp_path / 'out3'}",
                                     "map=mvs", "map.sfm=triangulate", "map.lift_fill=neighbours", "localize.max_queries=3"])
    comps3 = semloc.api.components(c3)
    real = P.estimate
    try:
        P.estimate = None   # calling PatchMatch again would fail here
        pipeline.build_map(c3, comps3)
    finally:
        P.estimate = real
    md.reload()
    assert "lift_depth" in md.meta["parts"]["map"]["parts"]
    after, filled = arrays("depth.h5"), arrays("lift_depth.h5")
    assert all(np.array_equal(after[n], paper[n]) for n in paper)
    assert np.array_equal(read_points_ply(tmp_path / "map" / "points.ply").xyz, points.xyz)
    added, errs = 0, []
    for n, d in paper.items():
        assert np.array_equal(filled[n][d > 0], d[d > 0])
        new = (d == 0) & (filled[n] > 0)
        gt = np.load(tmp_path / "depth_moved_away" / Path(n).with_suffix(".npy"))
        ok = new & (gt > 0)
        added += int(new.sum())
        errs.append(np.abs(filled[n][ok] - gt[ok]) / gt[ok])
    share = added / sum(d.size for d in paper.values())
    e_new = np.concatenate(errs)
    print(f"lift fill: +{100 * share:.1f}% of the pixels, median relative error of those {100 * np.median(e_new):.2f}%")
    # measured: +15.0 % of the pixels at 2.76 % median error (the kept ones: 0.96 %); asked: a real fill, near
    # the truth that was out of reach during the build
    assert share > 0.05 and np.median(e_new) < 0.05
    loc3 = pipeline.Localizer(c3, comps3)
    assert "lift fill=neighbours" in flags(loc3.provenance(True))
    with loc3.stores():
        n_fill = sum(len(loc3.match_and_lift(feats_q, name)) for name in list(loc.db)[:6])
    assert n_fill > n_paper
    res3 = loc3.run({"semantic": True})["semantic"]
    assert len(res3) == 3 and not any(r.error for r in res3)


def test_raw_maps_made_before_depth_near_stay_valid_with_depth_near_0():
    """The raw PatchMatch maps' key: depth_near=0 (COLMAP's range, what every map had before the option)
    keys as those maps did, so opting out reuses them; the default keys anew."""
    from semloc.plugins.mapping.mvs.builder import raw_options

    assert "depth_near" not in raw_options(P.PatchMatchConf(depth_near=0.0))
    assert raw_options(P.PatchMatchConf())["depth_near"] == 0.5


def test_patchmatch_scale_is_capped_by_max_image_size_by_hand():
    from semloc.core.types import Camera, ImageRecord
    from semloc.plugins.mapping.mvs.builder import capped_scale

    photos = [ImageRecord("a.jpg", Camera("SIMPLE_PINHOLE", 2832, 2128, [2900, 1416, 1064])),
              ImageRecord("b.jpg", Camera("SIMPLE_PINHOLE", 2128, 2832, [2900, 1064, 1416]))]
    assert capped_scale(P.PatchMatchConf(), photos) == pytest.approx(1600 / 2832)       # the default cap, 1600 px
    assert capped_scale(P.PatchMatchConf(scale=0.125), photos) == 0.125                  # already under it
    assert capped_scale(P.PatchMatchConf(max_image_size=None), photos) == 1.0            # no cap
    assert capped_scale(P.PatchMatchConf(), photos[:0]) == 1.0
    with pytest.raises(ValueError, match="max_image_size"):
        P.PatchMatchConf(max_image_size=8)


@pytest.mark.slow
def test_a_capped_build_runs_patchmatch_at_the_capped_size_and_says_so(tiny_world, tmp_path, caplog):
    """The tiny world's 320 x 240 images with max_image_size=160: PatchMatch's depth maps are 160 x 120 and the
    log names the scale and the option."""
    import logging

    over = [o for o in FAST if not o.startswith("map.patchmatch.scale")] + ["map.patchmatch.max_image_size=160",
                                                                            "segmentation=synth", "executor.workers=1"]
    cfg = semloc.compose("build_map", [f"dataset.path={tiny_world}", f"map_dir={tmp_path}", *over])
    with caplog.at_level(logging.INFO, logger="semloc.plugins.mapping.mvs.builder"):
        pipeline.build_map(cfg, semloc.api.components(cfg))
    assert "PatchMatch at scale 0.5: the database images' longest side is 320 px and map.patchmatch.max_image_size=160" \
        in caplog.text
    raw = sorted(p for p in (tmp_path / "mvs_raw").rglob("*.npz") if "geometric" not in p.parts)
    with np.load(raw[0]) as z:
        assert z["depth"].shape == (120, 160)
