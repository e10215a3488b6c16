"""Leave-one-out localization on real photos (docs/real.md): each photo localized against a map built from
the other photos alone, with semloc's pipelines, judged against the dataset's ground truth.

    python benchmarks/real_loo.py sceaux|sacre_coeur [rows=NAME,...] [folds=0,1,...] [max_side=1024]
        [scale=0.5] [work=DIR] [row.NAME="overrides"] [other overrides for every row]

Datasets (../shared/data): `sceaux` = sceaux_castle's 11 photos with its COLMAP model (a pseudo ground truth);
`sacre_coeur` = hloc_sacre_coeur's 10 Flickr photos with the Image Matching Challenge's poses (arbitrary scale).
The photos are first written at `max_side` pixels (the intrinsics scaled; distortion kept), as hloc resizes
before extraction; then, per fold, `semloc import colmap ... holdout=[PHOTO]` gives a dataset whose database
is the other photos at their ground-truth poses (no points: those were triangulated with the held-out photo),
and every row localizes the held-out photo on the fold's map:

    map=mvs (map.sfm=triangulate: SfM points from the database photos with their known poses, then PatchMatch
    at map.patchmatch.scale=S, the paper's filter), retrieval of every database photo (top_k 20 > 10 photos),
    segmentation=espnetv2 (the authors' Cityscapes model) for the semantic rows.

Rows (each run with semantic weighting and without: the same matches and temporary poses, uniform RANSAC):
    sift                    pipeline=sift, database keypoints lifted by the MVS depth maps (the paper)
    sift_triangulated       the same matches lifted to the map's triangulated SfM points only
                            (localize.lift=sfm: hloc's triangulated map, the accuracy reference)
    superpoint              pipeline=superpoint (official:superpoint weights), depth-lifted
    hybrid_superpoint       SIFT + SuperPoint pooled, depth-lifted
    row.NAME="..."          rows of your own (e.g. row.sift_thr4="pipeline=sift solver.max_reproj_error=4"); another
                            map (e.g. scale=1.0) needs its own work=DIR
Errors: position error divided by the median distance between the dataset's camera centres (the scale is
arbitrary), rotation error in degrees; a photo not localized counts as infinitely wrong in the medians.
Fold results are cached in WORK/<dataset>/fold<i>/rows.json by row name (a rerun continues; a row whose
overrides change needs a new name or work=DIR).
"""
from __future__ import annotations

import json
import logging
import shlex
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2] / "shared" / "data"
DATASETS = {
    "sceaux": ("colmap", ROOT / "sceaux_castle" / "reconstructions_sbcv" / "colmap_example_model_txt", ROOT / "sceaux_castle" / "images"),
    "sacre_coeur": ("imc", ROOT / "hloc_sacre_coeur" / "ground_truth", ROOT / "hloc_sacre_coeur" / "mapping"),
}
ROWS = {
    "sift": ["pipeline=sift"],
    "sift_triangulated": ["pipeline=sift", "localize.lift=sfm"],
    "superpoint": ["pipeline=superpoint", "features.superpoint.weights=official:superpoint"],
    "hybrid_superpoint": ["pipeline=hybrid_superpoint", "features.superpoint.weights=official:superpoint"],
}
logger = logging.getLogger("benchmarks.real_loo")


def posed_model(name: str):
    """The dataset's photos at their ground-truth poses, as a COLMAP model without points."""
    from semloc.core.io import colmap_model, importers

    kind, src, images = DATASETS[name]
    if kind == "colmap":
        full = colmap_model.read_model(src)
        return colmap_model.ColmapModel(dict(full.cameras), {k: colmap_model.ColmapImage(im.name, im.camera_id, im.cam_from_world)
                                                              for k, im in full.images.items()}), images
    posed = importers.read_imc(src, images)
    return colmap_model.ColmapModel({k: cam for k, (_, _, cam, _) in enumerate(posed, 1)},
                                    {k: colmap_model.ColmapImage(name, k, pose) for k, (name, _, _, pose) in enumerate(posed, 1)}), images


def resized_source(name: str, max_side: int, work: Path) -> Path:
    """WORK/<name>/source/{sparse,images}: the photos at most max_side pixels, the cameras scaled."""
    import cv2

    from semloc.core.io import colmap_model
    from semloc.core.types import Camera

    out = work / name / "source"
    if (out / "sparse" / "images.txt").exists():
        return out
    model, images = posed_model(name)
    cams = {}
    for cid, c in model.cameras.items():
        s = min(1.0, max_side / max(c.width, c.height))
        n_scaled = 4 if c.model in ("PINHOLE", "OPENCV") else 3            # focal length(s) and principal point
        params = [p * s if i < n_scaled else p for i, p in enumerate(c.params)]
        cams[cid] = (s, Camera(c.model, round(c.width * s), round(c.height * s), params))
    (out / "images").mkdir(parents=True, exist_ok=True)
    for im in model.images.values():
        s, cam = cams[im.camera_id]
        img = cv2.imread(str(images / im.name), cv2.IMREAD_COLOR)
        cv2.imwrite(str(out / "images" / im.name), cv2.resize(img, (cam.width, cam.height), interpolation=cv2.INTER_AREA),
                    [cv2.IMWRITE_JPEG_QUALITY, 95])
    colmap_model.write_text(colmap_model.ColmapModel({k: v[1] for k, v in cams.items()}, model.images), out / "sparse")
    return out


def run_fold(name: str, fold: int, rows: dict, base: list[str], work: Path, max_side: int) -> dict:
    import semloc
    from semloc import pipeline
    from semloc.core.io import importers
    from semloc.core.io.dataset import Dataset
    from semloc.core.provenance import flags

    src = resized_source(name, max_side, work)
    names = sorted(p.name for p in (src / "images").iterdir())
    held = names[fold]
    fdir = work / name / f"fold{fold}"
    cache = fdir / "rows.json"
    done = json.loads(cache.read_text()) if cache.exists() else {}
    data = fdir / "data"
    if not (data / "queries_with_intrinsics.txt").exists():
        importers.import_colmap(src / "sparse", src / "images", data, holdout=[held])
    ds = Dataset.open(data)
    gt = ds.query_ground_truth()[held]
    for row, overrides in rows.items():
        if row in done:
            continue
        cfg = semloc.compose("localize", [f"dataset.path={data}", f"map_dir={fdir / 'map'}", f"out={fdir / 'out'}", *overrides, *base])
        comps = semloc.api.components(cfg)
        t = time.perf_counter()
        pipeline.build_map(cfg, comps)
        t_map = time.perf_counter() - t
        loc = pipeline.Localizer(cfg, comps)
        t = time.perf_counter()
        runs = loc.run({"semantic": True, "no semantic": False})
        out = {"map_s": t_map, "localize_s": time.perf_counter() - t, "flags": flags(loc.provenance(True))}
        from semloc.core.types import Pose

        for variant, res in runs.items():
            r = res[0]
            if variant == "semantic":    # each retrieved image's temporary pose and semantic score (docs/real.md)
                out["retrieved"] = [{"name": e["name"], "score": e.get("semantic_score"), "projected": e.get("projected"),
                                     "temp_inliers": e.get("temp_inliers"),
                                     "temp_error": None if "temp_pose" not in e else [float(x) for x in Pose(
                                         np.array(e["temp_pose"][:4]), np.array(e["temp_pose"][4:])).errors_to(gt)]}
                                    for e in r.retrieved]
            err = r.cam_from_world.errors_to(gt) if r.localized else (float("inf"), float("inf"))
            out[variant] = {"position": float(err[0]), "rotation": float(err[1]), "inliers": int(r.num_inliers),
                            "reason": r.reason}
        done[row] = out
        tmp = cache.with_suffix(".tmp")
        tmp.write_text(json.dumps(done, indent=1))
        tmp.replace(cache)
        logger.info("%s fold %d (%s) %s: %s", name, fold, held, row,
                    {v: (round(out[v]["position"], 3), round(out[v]["rotation"], 2), out[v]["inliers"]) for v in runs})
    return done


def main(argv: list[str]) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    name, *extra = argv
    if name not in DATASETS:
        sys.exit(f"dataset must be one of {sorted(DATASETS)}\n{__doc__}")
    opts = {k: v for k, v in (a.split("=", 1) for a in extra if a.split("=", 1)[0] in ("rows", "folds", "max_side", "scale", "work"))}
    own = {a.split("=", 1)[0][4:]: shlex.split(a.split("=", 1)[1]) for a in extra if a.startswith("row.")}
    extra = [a for a in extra if a.split("=", 1)[0] not in ("rows", "folds", "max_side", "scale", "work") and not a.startswith("row.")]
    ROWS.update(own)
    base_opts = {"max_side": "1024", "scale": "0.5"}
    base_opts.update({k: v for k, v in opts.items() if k in base_opts})
    work = Path(opts.get("work", "/tmp/real_loo"))
    rows = {k: v for k, v in ROWS.items() if k in opts.get("rows", ",".join(ROWS)).split(",")}
    base = ["retrieval=densevlad", "localize.top_k=20", "map=mvs", "map.sfm=triangulate",
            f"map.patchmatch.scale={base_opts['scale']}", "segmentation=espnetv2", "executor.workers=1", *extra]
    model, _ = posed_model(name)
    centres = np.array([im.cam_from_world.center for im in model.images.values()])
    unit = float(np.median(np.linalg.norm(centres[:, None] - centres[None], axis=-1)[np.triu_indices(len(centres), 1)]))
    folds = [int(f) for f in opts["folds"].split(",")] if "folds" in opts else list(range(len(model.images)))
    results = {f: run_fold(name, f, rows, base, work, int(base_opts["max_side"])) for f in folds}
    print(f"{name}: leave-one-out, {len(folds)} folds; photos at {base_opts['max_side']} px, PatchMatch scale "
          f"{base_opts['scale']}; position error / median camera distance ({unit:.3g} units); {shlex.join(extra)}")
    print("| row | semantic | localized | median position error (rel.) | median rotation (deg) | per fold rel. error | "
          "map s (fold mean) | flags |")
    print("|---|---|---|---|---|---|---|---|")
    for row in rows:
        for variant in ("semantic", "no semantic"):
            pos = np.array([results[f][row][variant]["position"] for f in folds]) / unit
            rot = np.array([results[f][row][variant]["rotation"] for f in folds])
            per = " ".join("-" if not np.isfinite(p) else f"{p:.3f}" for p in pos)
            print(f"| {row} | {'yes' if variant == 'semantic' else 'no'} | {int(np.isfinite(pos).sum())}/{len(folds)} | "
                  f"{np.median(pos):.4f} | {np.median(rot):.3f} | {per} | "
                  f"{np.mean([results[f][row]['map_s'] for f in folds]):.0f} | {', '.join(results[folds[0]][row]['flags'])} |")
    for row in rows:                  # does the semantic score separate right from wrong temporary poses?
        temp = [(e["temp_error"][0] / unit, e["temp_error"][1], e["score"] / max(e["projected"], 1))
                for f in folds for e in results[f][row].get("retrieved", []) if e["temp_error"] is not None and e["projected"]]
        if len(temp) < 3:
            continue
        err, rot, frac = (np.array(v) for v in zip(*temp))
        right, wrong = (err < 0.01) & (rot < 1), (err > 0.05) | (rot > 5)
        rank = lambda v: np.argsort(np.argsort(v))      # noqa: E731
        rho = np.corrcoef(rank(frac), rank(err))[0, 1]
        print(f"{row}: {len(temp)} temporary poses; agreeing share of the projected points: right poses (< 0.01, < 1 deg) "
              f"{np.mean(frac[right]) if right.any() else float('nan'):.3f} (n={right.sum()}), wrong (> 0.05 or > 5 deg) "
              f"{np.mean(frac[wrong]) if wrong.any() else float('nan'):.3f} (n={wrong.sum()}); Spearman(share, error) {rho:.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
