"""Resident memory over a long localization run: the tiny world's queries repeated N times against its
map (default pipeline), with the database-image cache smaller than the database so that it evicts.
Prints resident memory (VmRSS) every `every` queries; it must stay flat once the caches are full.

    python benchmarks/long_run.py [--queries 1000] [--every 100] [--cache-images 8] [--work DIR]

The results are kept as `semloc localize` keeps them (one QueryResult per query, written at the end);
their share is printed beside the memory.
"""
from __future__ import annotations

import argparse
import pickle
import tempfile
import time
from pathlib import Path


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=1000)
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--cache-images", type=int, default=8)
    ap.add_argument("--work", default=None, help="folder for the world and the map (default: a temporary one)")
    args = ap.parse_args()

    import semloc
    from semloc import pipeline
    from semloc.core.synth.world import write_world

    work = Path(args.work or tempfile.mkdtemp(prefix="semloc_long_"))
    world = work / "tiny"
    if not (world / "sparse").exists():
        write_world("tiny", 0, world, progress=False)
    cfg = semloc.compose("localize", [f"dataset.path={world}", f"map_dir={work / 'map'}", "out=unused",
                                      f"localize.cache_images={args.cache_images}"])
    comps = semloc.api.components(cfg)
    pipeline.build_map(cfg, comps)
    loc = pipeline.Localizer(cfg, comps)
    queries = loc.ds.queries
    kept, rows, t0 = [], [], time.time()
    print(f"{len(queries)} queries repeated to {args.queries}; {len(loc.ds.database)} database images, "
          f"cache of {args.cache_images}")
    print(f"{'queries':>8} {'RSS MB':>8} {'results MB':>11} {'s/query':>8}")
    with loc.stores():
        for i in range(args.queries):
            kept.append(loc._localize_safe(queries[i % len(queries)], {"run": True})["run"])
            if (i + 1) % args.every == 0 or i == 0:
                res_mb = len(pickle.dumps(kept)) / 2**20
                rows.append((i + 1, rss_mb(), res_mb))
                print(f"{i + 1:>8} {rows[-1][1]:>8.1f} {res_mb:>11.2f} {(time.time() - t0) / (i + 1):>8.2f}", flush=True)
    grow = rows[-1][1] - rows[1][1] if len(rows) > 2 else float("nan")
    print(f"RSS from query {rows[1][0]} to {rows[-1][0]}: {grow:+.1f} MB; results {rows[-1][2] - rows[1][2]:+.2f} MB")


if __name__ == "__main__":
    main()
