"""How the cost of a query and of the map grows with the database: the stages that depend on its size,
timed at 121 / 1k / 5k / 20k database images, and the map's size on disk per image.

    python benchmarks/scaling.py WORLD MAP [--sizes 121 1000 5000 20000]

WORLD/MAP: a built map (the default world's: 121 database images). Only retrieval's search and the
semantic scoring read the whole map; matching, lifting and the temporary poses read the k retrieved
images (constant in the map's size) and the query's features, global descriptor and segmentation do
not read the map at all. The large databases are the map's own arrays repeated (every repetition of the
global descriptors with 1 % noise; every repetition of the points moved 10 km away, so none is visible
and each costs what a point out of view costs): these rows time the stages, they do not localize.
`score all`: the paper's semantic score testing every map point; `score index`: the same score from the
points within reach of the camera (core.semantic.PointIndex, the default; equal scores). The copies are
10 km apart, so the index's candidates are one copy's points: a real large map has more points within
reach where it is denser, never more than d_max allows.
Resident memory is measured after each size's arrays are built (current RSS, this process).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from semloc.core import semantic
from semloc.core.io.dataset import Dataset
from semloc.core.io.mapdir import read_points_ply
from semloc.core.nn_index import NNIndex


def rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def tiled_points(pts, times: int):
    """The map's points `times` over, each copy 10 km further east (out of every query's view)."""
    import dataclasses

    fields = {f.name: getattr(pts, f.name) for f in dataclasses.fields(pts)}
    out = {}
    for name, v in fields.items():
        if isinstance(v, np.ndarray) and len(v) == len(pts):
            out[name] = np.concatenate([v] * times)
        else:
            out[name] = v
    shift = np.repeat(np.arange(times), len(pts))[:, None] * np.array([10000.0, 0.0, 0.0])
    out["xyz"] = out["xyz"] + shift
    return type(pts)(**out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("world")
    ap.add_argument("map_dir")
    ap.add_argument("--sizes", type=int, nargs="+", default=[121, 1000, 5000, 20000])
    ap.add_argument("--queries", type=int, default=20)
    args = ap.parse_args()
    md = Path(args.map_dir)
    ds = Dataset.open(args.world)
    with np.load(md / "retrieval.npz") as z:
        desc = z["descriptors"].astype(np.float32)
    pts = read_points_ply(md / "points.ply")
    n0 = len(desc)
    db = list(ds.database)
    rng = np.random.default_rng(0)
    queries = desc[rng.choice(n0, args.queries, replace=False)]
    poses = [db[i].cam_from_world for i in rng.choice(len(db), 8, replace=False)]
    cam = db[0].camera
    labels = np.full((cam.height, cam.width), 0, np.uint8)
    print(f"map {md}: {n0} database images, {len(pts)} points, global descriptor {desc.shape[1]}-D")
    print(f"{'db images':>9} {'exact ms':>9} {'hnsw ms':>8} {'hnsw build s':>12} {'score all ms':>13} "
          f"{'score index ms':>15} {'index build s':>14} {'points':>10} {'RSS MiB':>8}")
    rows = []
    for n in args.sizes:
        reps = int(np.ceil(n / n0))
        d = np.concatenate([desc] * reps)[:n]
        d = d + 0.01 * np.abs(d).mean() * rng.standard_normal(d.shape).astype(np.float32)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        times = {}
        for kind in ("exact", "hnsw"):
            t = time.perf_counter()
            index = NNIndex(d, kind)
            build = time.perf_counter() - t
            index.search(queries[:1], 20)
            t = time.perf_counter()
            for q in queries:
                index.search(q[None], 20)
            times[kind] = (time.perf_counter() - t) / len(queries) * 1000
            times[f"{kind}_build"] = build
        big = tiled_points(pts, max(1, round(n / n0)))
        semantic.semantic_score(big, poses[0], cam, labels)
        t = time.perf_counter()
        for p in poses:
            semantic.semantic_score(big, p, cam, labels)
        score_ms = (time.perf_counter() - t) / len(poses) * 1000
        t = time.perf_counter()
        index = semantic.PointIndex(big)
        index_build = time.perf_counter() - t
        scores, t = [], time.perf_counter()
        for p in poses:
            cand = index.candidates(p.center, 0.0)
            scores.append(semantic.semantic_score(big if cand is None else big.subset(cand), p, cam, labels))
        index_ms = (time.perf_counter() - t) / len(poses) * 1000
        if n <= 5000:           # the same scores as testing every point
            assert scores == [semantic.semantic_score(big, p, cam, labels) for p in poses]
        rows.append({"db_images": n, "exact_ms": times["exact"], "hnsw_ms": times["hnsw"],
                     "hnsw_build_s": times["hnsw_build"], "score_all_ms": score_ms, "score_index_ms": index_ms,
                     "index_build_s": index_build, "points": len(big), "rss_mib": rss_mib()})
        r = rows[-1]
        print(f"{n:>9} {r['exact_ms']:>9.2f} {r['hnsw_ms']:>8.2f} {r['hnsw_build_s']:>12.2f} {score_ms:>13.1f} "
              f"{index_ms:>15.1f} {index_build:>14.2f} {len(big):>10} {r['rss_mib']:>8.0f}")
        del big, index, d
    print(f"\nmap on disk ({md}), per database image")
    total = 0
    for f in sorted(md.iterdir()):
        if f.is_file():
            total += f.stat().st_size
            print(f"{f.name:<16} {f.stat().st_size / n0 / 2**20:>8.3f} MiB")
    print(f"{'total':<16} {total / n0 / 2**20:>8.3f} MiB   ({total / 2**30:.2f} GiB for {n0}; "
          + ", ".join(f"{total / n0 * n / 2**30:.1f} GiB for {n}" for n in args.sizes if n != n0) + ")")
    meta = json.loads((md / "map.json").read_text())
    print("\nmap build, seconds per database image (map.json)")
    for part, info in meta["parts"].items():
        if "seconds" in info:
            print(f"{part:<16} {info['seconds'] / n0:>8.3f}")


if __name__ == "__main__":
    main()
