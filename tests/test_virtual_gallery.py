"""Real data end to end: the NAVER Virtual Gallery tutorial (kapture, a 2-camera rig, 4 queries with
ground truth). Import -> map=mvs from the 12 mapping images (SfM points by triangulation with the
known poses, PatchMatch at 1/8 resolution) -> localize with SIFT, then SIFT + R2D2 (official
weights, pyramid levels up to 400 px: 35 s per 1920x1080 image at the official 1024 on 2 cores) on
the same map -> evaluate.

Bound: every query within the benchmark's finest threshold, 25 cm / 2 degrees (SIFT measured 0.1-12.8 cm,
0.0-1.16 degrees over five runs, when COLMAP's triangulation ran on 2 threads and its points differed per
run; map.sfm_threads=1 now gives the same points every run). The depth
maps are 240x135 (1/8 of the images): one depth pixel spans ~1.3 cm per metre of depth in a gallery
2-6 m deep, so 3D points carry errors of a few centimetres; hundreds of inliers average them down."""
from __future__ import annotations

import pytest

import semloc
from semloc import pipeline
from semloc.commands import evaluate_results
from semloc.core.io import importers


@pytest.mark.slow
def test_virtual_gallery_localizes_its_queries(shared, tmp_path, monkeypatch):
    root = shared / "data" / "virtual_gallery_tutorial"
    data = importers.import_kapture(root / "mapping", tmp_path / "data", root / "query", prefix=("mapping/", "query/"))
    monkeypatch.setenv("SEMLOC_R2D2_WEIGHTS", str(shared / "reference" / "official_weights" / "naver_r2d2" / "r2d2_WASF_N16.pt"))
    for features in (["sift"], ["sift", "r2d2"]):
        cfg = semloc.compose("localize", [
            f"dataset.path={data}", f"map_dir={tmp_path / 'map'}", f"out={tmp_path / '_'.join(features)}",
            f"features=[{','.join(features)}]",
            *(["features.r2d2.top_k=2000", "+features.r2d2.max_size=400"] if "r2d2" in features else []),
            "semantic=false", "localize.drop_dynamic_matches=false", "segmentation=none", "map=mvs",   # no labels here
            "map.patchmatch.scale=0.125", "map.patchmatch.levels=2", "map.patchmatch.num_sources=4", "map.sfm=triangulate",
            "map.voxel_size=0.05", "localize.top_k=6", "localize.top_k_by_condition={}"])
        comps = semloc.api.components(cfg)
        pipeline.build_map(cfg, comps)   # the second round reuses the map and adds the R2D2 features only
        loc = pipeline.Localizer(cfg, comps)
        res = loc.run({"run": False})["run"]
        pipeline.write_results(cfg.out, res, {"provenance": loc.provenance(False)})
        errs = evaluate_results(data, cfg.out)["errors"]
        print(f"\n{features}: " + ", ".join(f"{n.split('/')[-1]}: {p:.3f} m {r:.2f} deg" for n, (p, r) in errs.items()))
        assert len(errs) == 4 and all(p <= 0.25 and r <= 2.0 for p, r in errs.values())
