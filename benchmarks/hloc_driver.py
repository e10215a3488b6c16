"""hloc's SIFT pipeline on a semloc dataset, timed per stage (CPU seconds of this process): run by
benchmarks/hloc_peer.py in hloc's own environment (never imported by semloc; hloc is not a dependency).

    HLOC_PYTHON benchmarks/hloc_driver.py DATASET OUT PAIRS_QUERY [--map] [--sift colmap|hloc]

--sift colmap (default): hloc's DoG extractor with COLMAP's default SIFT options (first octave -1, peak
threshold 0.02 / 3, at most 8,192 keypoints: as the issue's measurement); hloc: hloc's own `sift` conf
(first octave 0, peak threshold 0.01, every keypoint).

--map (or no OUT/sfm_sift yet): database features, database pairs (covisibility in the dataset's sparse model, 20 per image), their
matching, triangulation with the known poses. Always: query features, matching of the query pairs (PAIRS_QUERY:
semloc's retrieved images), localize_sfm at 12 px. Writes OUT/hloc_times.json and OUT/hloc_poses.txt
(visuallocalization.net format: name qw qx qy qz tx ty tz).
"""
from __future__ import annotations

import copy
import json
import shutil
import sys
import time
from pathlib import Path

import torch
from hloc import extract_features, localize_sfm, match_features, pairs_from_covisibility, triangulation

torch.set_num_threads(1)     # one thread, as semloc's worker in the same benchmark


def timed(times: dict, stage: str, fn, *args, **kw):
    t = time.process_time()
    out = fn(*args, **kw)
    times[stage] = time.process_time() - t
    return out


def main() -> None:
    ds, out, pairs_q = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    build = "--map" in sys.argv or not (out / "sfm_sift").is_dir()
    if build and out.exists():
        shutil.rmtree(out)                                # hloc skips what its files already hold: time it all
    out.mkdir(parents=True, exist_ok=True)
    images = ds / "images"
    db = sorted(str(p.relative_to(images)) for p in (images / "db").rglob("*") if p.suffix.lower() in (".jpg", ".png"))
    queries = [line.split()[0] for line in (ds / "queries_with_intrinsics.txt").read_text().splitlines() if line.strip()]
    sift = sys.argv[sys.argv.index("--sift") + 1] if "--sift" in sys.argv else "colmap"
    conf_f, conf_m = copy.deepcopy(extract_features.confs["sift"]), match_features.confs["NN-ratio"]
    if sift == "colmap":
        # COLMAP caps the count itself (max_num_features); hloc's own cap (max_keypoints) fails on an image with fewer
        conf_f["model"].update(options={"first_octave": -1, "peak_threshold": 0.02 / 3, "max_num_features": 8192})
    elif sift != "hloc":
        raise SystemExit(f"--sift must be colmap or hloc, got {sift!r}")
    feats, feats_q, times = out / "feats-sift-db.h5", out / "feats-sift-query.h5", {}
    for f in (feats_q, out / "matches-q.h5"):
        f.unlink(missing_ok=True)
    sfm = out / "sfm_sift"
    if build:
        timed(times, "map: database features", extract_features.main, conf_f, images, image_list=db, feature_path=feats)
        pairs_db = out / "pairs-db-covis20.txt"
        pairs_from_covisibility.main(ds / "sparse", pairs_db, num_matched=20)
        timed(times, "map: database matching", match_features.main, conf_m, pairs_db, feats, matches=out / "matches-db.h5")
        timed(times, "map: triangulation", triangulation.main, sfm, ds / "sparse", images, pairs_db, feats,
              out / "matches-db.h5")
    timed(times, "query: features", extract_features.main, conf_f, images, image_list=queries, feature_path=feats_q)
    timed(times, "query: matching", match_features.main, conf_m, pairs_q, feats_q, matches=out / "matches-q.h5",
          features_ref=feats)
    timed(times, "query: pose (localize_sfm)", localize_sfm.main, sfm, ds / "queries_with_intrinsics.txt", pairs_q, feats_q,
          out / "matches-q.h5", out / "hloc_raw_poses.txt", ransac_thresh=12, covisibility_clustering=False,
          prepend_camera_name=True)
    # hloc writes each name's last two parts (Aachen's camera/name); back to the dataset's names
    full = {"/".join(q.split("/")[-2:]): q for q in queries}
    assert len(full) == len(queries), "query names are not unique in their last two parts"
    lines = (out / "hloc_raw_poses.txt").read_text().splitlines()
    (out / "hloc_poses.txt").write_text("".join(f"{full[ln.split()[0]]} {' '.join(ln.split()[1:])}\n" for ln in lines))
    (out / "hloc_times.json").write_text(json.dumps({"times": times, "queries": len(queries), "database": len(db),
                                                     "map_built": build, "sift": sift}, indent=1))


if __name__ == "__main__":
    main()
