"""hloc's SIFT pipeline on a semloc dataset, timed per stage: run by benchmarks/hloc_peer.py in hloc's own
environment (never imported by semloc; hloc is not a dependency).

    HLOC_PYTHON benchmarks/hloc_driver.py DATASET OUT PAIRS_QUERY --stages map|query [--sift colmap|hloc]

map: database features, database pairs (covisibility in the dataset's sparse model, 20 per image), their
matching, triangulation with the known poses; wall seconds, the libraries' own thread counts. query: query
features, matching of the query pairs (PAIRS_QUERY: semloc's retrieved images), localize_sfm at 12 px; CPU
seconds of this process and of its finished children (hloc's data loaders run in worker processes), at
one torch thread (the caller sets the BLAS/OpenMP threads). Writes OUT/hloc_times_<stage>.json and, for
query, OUT/hloc_poses.txt (visuallocalization.net format: name qw qx qy qz tx ty tz).

--sift colmap (default): hloc's DoG extractor with COLMAP's default SIFT options (first octave -1, peak
threshold 0.02 / 3, at most 8,192 keypoints: the issue's measurement); hloc: hloc's own `sift` conf (first
octave 0, peak threshold 0.01, every keypoint).
"""
from __future__ import annotations

import copy
import json
import resource
import shutil
import sys
import time
from pathlib import Path

import torch
from hloc import extract_features, localize_sfm, match_features, pairs_from_covisibility, triangulation


def cpu_seconds() -> float:
    """CPU seconds of this process and of its children that have finished (data loader workers)."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def timed(times: dict, stage: str, clock, fn, *args, **kw):
    t = clock()
    out = fn(*args, **kw)
    times[stage] = clock() - t
    return out


def main() -> None:
    ds, out, pairs_q = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    stage = sys.argv[sys.argv.index("--stages") + 1]
    sift = sys.argv[sys.argv.index("--sift") + 1] if "--sift" in sys.argv else "colmap"
    if stage not in ("map", "query") or sift not in ("colmap", "hloc"):
        raise SystemExit(f"--stages must be map or query and --sift colmap or hloc, got {stage!r}, {sift!r}")
    images = ds / "images"
    db = sorted(str(p.relative_to(images)) for p in (images / "db").rglob("*") if p.suffix.lower() in (".jpg", ".png"))
    queries = [line.split()[0] for line in (ds / "queries_with_intrinsics.txt").read_text().splitlines() if line.strip()]
    conf_f, conf_m = copy.deepcopy(extract_features.confs["sift"]), match_features.confs["NN-ratio"]
    if sift == "colmap":
        # COLMAP caps the count itself (max_num_features); hloc's own cap (max_keypoints) fails on an image with fewer
        conf_f["model"].update(options={"first_octave": -1, "peak_threshold": 0.02 / 3, "max_num_features": 8192})
    feats, feats_q, sfm, times = out / "feats-sift-db.h5", out / "feats-sift-query.h5", out / "sfm_sift", {}
    if stage == "map":
        if out.exists():
            shutil.rmtree(out)                            # hloc skips what its files already hold: time it all
        out.mkdir(parents=True)
        wall = time.perf_counter
        timed(times, "database features", wall, extract_features.main, conf_f, images, image_list=db, feature_path=feats)
        pairs_db = out / "pairs-db-covis20.txt"
        timed(times, "database pairs", wall, pairs_from_covisibility.main, ds / "sparse", pairs_db, num_matched=20)
        timed(times, "database matching", wall, match_features.main, conf_m, pairs_db, feats, matches=out / "matches-db.h5")
        timed(times, "triangulation", wall, triangulation.main, sfm, ds / "sparse", images, pairs_db, feats,
              out / "matches-db.h5")
    else:
        torch.set_num_threads(1)                          # one thread, as semloc's worker in the same benchmark
        for f in (feats_q, out / "matches-q.h5"):
            f.unlink(missing_ok=True)
        timed(times, "features", cpu_seconds, extract_features.main, conf_f, images, image_list=queries, feature_path=feats_q)
        timed(times, "matching", cpu_seconds, match_features.main, conf_m, pairs_q, feats_q, matches=out / "matches-q.h5",
              features_ref=feats)
        timed(times, "pose (localize_sfm)", cpu_seconds, localize_sfm.main, sfm, ds / "queries_with_intrinsics.txt", pairs_q,
              feats_q, out / "matches-q.h5", out / "hloc_raw_poses.txt", ransac_thresh=12, covisibility_clustering=False,
              prepend_camera_name=True)
        # hloc writes each name's last two parts (Aachen's camera/name); back to the dataset's names
        full = {"/".join(q.split("/")[-2:]): q for q in queries}
        assert len(full) == len(queries), "query names are not unique in their last two parts"
        lines = (out / "hloc_raw_poses.txt").read_text().splitlines()
        (out / "hloc_poses.txt").write_text("".join(f"{full[ln.split()[0]]} {' '.join(ln.split()[1:])}\n" for ln in lines))
    (out / f"hloc_times_{stage}.json").write_text(json.dumps({"times": times, "queries": len(queries), "database": len(db),
                                                              "sift": sift}, indent=1))


if __name__ == "__main__":
    main()
