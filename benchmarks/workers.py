"""Localization throughput with 1 and N worker processes (executor=local), the same queries in one run,
and a check that the poses are the same; with --build, the map build's per-image parts instead (features and labels
compared array for array; the retrieval descriptors' largest difference, BLAS rounding: one thread per worker).

    semloc build-map dataset.path=worlds/default map_dir=maps/default segmentation=synth
    python benchmarks/workers.py worlds/default maps/default [--workers 1 2] [overrides ...]
    python benchmarks/workers.py worlds/default /tmp/maps --build [--workers 1 2]   # builds /tmp/maps/w1, w2

The shipped segmenter (`segmentation=synth`) is the default here, as in the demo. Prints wall time, queries per second, the
speedup over the first row, the CPU time per query summed
over every process (from each query's own timings) and whether the poses equal the first row's.
"""
from __future__ import annotations

import argparse
import logging
import time

import numpy as np

import semloc
from semloc import pipeline


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("world")
    ap.add_argument("map_dir")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--threads", type=int, default=None,
                    help="torch, OpenCV and faiss threads of the calling process (the 1-worker row; workers use 1)")
    ap.add_argument("--build", action="store_true",
                    help="time build-map's per-image parts (features, retrieval descriptors, segmentation) into MAP_DIR/wN per row")
    ap.add_argument("overrides", nargs="*", help="config overrides (as on the command line), e.g. segmentation=synth")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    cfg = semloc.compose("localize", [f"dataset.path={args.world}", f"map_dir={args.map_dir}", "out=unused",
                                      "segmentation=synth", *args.overrides])
    comps = semloc.api.components(cfg)
    from semloc.plugins.features import matchers
    from semloc.plugins.solvers import kernels

    kernels.warm()          # numba's kernels compiled (or loaded from its cache) before any row is timed
    matchers.warm()
    if args.threads:
        import cv2
        import faiss
        import torch

        torch.set_num_threads(args.threads)
        cv2.setNumThreads(args.threads)
        faiss.omp_set_num_threads(args.threads)
    if args.build:
        return build_rows(args, comps)
    rows, ref, stages = [], None, {}
    for n in args.workers:
        c = cfg.copy()
        c.executor.workers = n
        loc = pipeline.Localizer(c, comps)
        t = time.perf_counter()
        res = loc.run({"semantic": bool(cfg.semantic)})["semantic"]
        wall = time.perf_counter() - t
        poses = [(r.name, None if not r.localized else (tuple(r.cam_from_world.qvec), tuple(r.cam_from_world.tvec)))
                 for r in res]
        ref = ref or (wall, poses)
        total = float(np.median([r.timings.get("total", np.nan) for r in res]))
        for r in res:
            for k, v in r.timings.items():
                stages.setdefault(k, {}).setdefault(n, []).append(v)
        rows.append((n, wall, len(res) / wall, ref[0] / wall, total, poses == ref[1], sum(r.localized for r in res), len(res)))
    print(f"{'workers':>7} {'wall s':>8} {'queries/s':>10} {'speedup':>8} {'median s/query':>15} {'same poses':>11} {'localized':>10}")
    for n, wall, qps, sp, total, same, ok, nq in rows:
        print(f"{n:>7} {wall:>8.1f} {qps:>10.3f} {sp:>8.2f} {total:>15.3f} {str(same):>11} {ok:>5}/{nq}")
    print("\nmedian seconds per query and stage, by workers")
    print(f"{'stage':<20}" + "".join(f"{n:>8}" for n in args.workers))
    for k, by in stages.items():
        print(f"{k:<20}" + "".join(f"{np.median(by.get(n, [np.nan])):>8.3f}" for n in args.workers))


def build_rows(args, comps) -> None:
    """Seconds of each per-image part of build-map (map.json), one fresh map per row, and whether the
    arrays equal the first row's."""
    import json
    from pathlib import Path

    import h5py

    rows = []
    for n in args.workers:
        out = Path(args.map_dir) / f"w{n}"
        cfg = semloc.compose("build_map", [f"dataset.path={args.world}", f"map_dir={out}", "segmentation=synth",
                                           f"executor.workers={n}", *args.overrides])
        pipeline.build_map(cfg, comps)
        parts = json.loads((out / "map.json").read_text())["parts"]
        arrays = {}
        for name in ("features.h5", "semantics.h5"):
            with h5py.File(out / name, "r") as f:
                f.visititems(lambda k, v: arrays.__setitem__(f"{name}/{k}", v[()]) if isinstance(v, h5py.Dataset) else None)
        with np.load(out / "retrieval.npz") as z:
            descriptors = z["descriptors"]
        rows.append((n, {p: v.get("seconds", float("nan")) for p, v in parts.items()}, arrays, descriptors))
    ref, ref_desc = rows[0][2], rows[0][3]
    per_image = [p for p in rows[0][1] if p.startswith("features/") or p in ("retrieval", "semantics")]
    print(f"{'workers':>7}" + "".join(f"{p + ' s':>18}" for p in per_image) + f"{'speedup':>9} {'same arrays':>12}"
          f"{'retrieval max diff':>20}")
    for n, secs, arrays, desc in rows:
        same = arrays.keys() == ref.keys() and all(np.array_equal(arrays[k], ref[k]) for k in ref)
        total = sum(secs[p] for p in per_image)
        base = sum(rows[0][1][p] for p in per_image)
        diff = float(np.max(np.abs(desc - ref_desc))) if desc.shape == ref_desc.shape else float("nan")
        print(f"{n:>7}" + "".join(f"{secs[p]:>18.1f}" for p in per_image) + f"{base / total:>9.2f} {str(same):>12}"
              f"{diff:>20.2e}")


if __name__ == "__main__":
    main()
