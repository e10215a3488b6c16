"""semloc against hloc on the same dataset, the same queries and the same retrieved images, in one run:
CPU seconds per query (one thread each), and with --map the map's wall time (both on this machine's cores).

hloc runs in its own environment (it is not a semloc dependency and none of its code is in semloc):

    python -m venv ~/hlocenv && ~/hlocenv/bin/pip install torch==2.13.0
    ~/hlocenv/bin/pip install numpy opencv-python-headless tqdm h5py 'pycolmap==3.13.0' kornia scipy matplotlib packaging pillow
    # (pycolmap 3.13.0: with 4.2.1 hloc's triangulation writes no point)
    git clone https://github.com/cvg/Hierarchical-Localization ~/hloc   # measured: commit c13273b
    ~/hlocenv/bin/pip install --no-deps -e ~/hloc      # its LightGlue requirement is a git URL, not needed for SIFT

    python benchmarks/hloc_peer.py DATASET MAP_DIR --hloc-python ~/hlocenv/bin/python [--map] [--out DIR]
        [--hloc-sift colmap,hloc] [key=value ...]

semloc: `semloc localize` of DATASET against MAP_DIR (built by `semloc build-map`; its pipeline as recorded,
key=value overrides as on the command line) with its full method (retrieval, segmentation, semantic
scoring), in this process at one thread (executor.workers=1, BLAS and torch at one thread): process CPU
time over the queries, and the per-stage split the results record. hloc: its SIFT pipeline (DoG SIFT
with COLMAP's default options or hloc's own `sift` conf, mutual NN + ratio 0.8, localize_sfm at 12 px) given
semloc's retrieved images as its pairs, at one thread, CPU seconds of its process and its data-loader
workers; on a map it triangulates from the dataset's known poses (built when missing; --map: rebuilt and
timed, wall seconds at the libraries' own thread counts, with semloc's `build-map` of the same dataset and
overrides timed beside it into OUT/semloc_map, 2 worker processes, and localized against instead of
MAP_DIR). Both are scored by semloc's evaluation against the ground truth.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

from semloc.core.io import dataset as D

HERE = Path(__file__).resolve().parent


def semloc_queries(dataset: str, map_dir: str, out: Path, overrides: list[str]) -> tuple[float, list, int]:
    """(process CPU seconds, results, queries) of localizing every query at one thread in this process."""
    import torch
    from threadpoolctl import threadpool_limits

    import semloc
    from semloc import pipeline

    torch.set_num_threads(1)
    cfg = semloc.api.command_config("localize", [f"dataset.path={dataset}", f"map_dir={map_dir}", f"out={out}",
                                                "executor.workers=1",
                                      *overrides])
    loc = pipeline.Localizer(cfg, semloc.api.components(cfg))
    with threadpool_limits(1):
        n = len(loc.ds.queries)
        t = time.process_time()
        res = loc.run({"semantic": True})["semantic"]
        cpu = time.process_time() - t
    return cpu, res, n


def write_pairs(results, path: Path) -> None:
    path.write_text("".join(f"{r.name} {d['name']}\n" for r in results for d in r.retrieved))


def recall(dataset: str, poses: dict) -> dict:
    from semloc.core.evaluation import metrics
    from semloc.core.io.dataset import Dataset

    ds = Dataset.open(dataset)
    conds = {q.name: q.condition for q in ds.queries}
    ev = metrics.evaluate(poses, ds.query_ground_truth(), conds, ds.benchmark)
    return {c: v["official"] for c, v in ev["conditions"].items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("map_dir")
    ap.add_argument("--hloc-python", required=True, help="the python of hloc's own environment")
    ap.add_argument("--map", action="store_true", help="also build and time both maps (semloc: build-map into OUT/semloc_map)")
    ap.add_argument("--out", default="bench_hloc")
    ap.add_argument("--hloc-sift", default="colmap", help="comma-separated: colmap (COLMAP's default SIFT options), hloc "
                    "(hloc's sift conf); each is run and printed")
    args, overrides = ap.parse_known_args()
    if any("=" not in o or o.startswith("-") for o in overrides):
        ap.error(f"unrecognized arguments: {' '.join(o for o in overrides if '=' not in o or o.startswith('-'))}")
    args.overrides = overrides
    logging.basicConfig(level=logging.WARNING)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    semloc_map_s = None
    if args.map:
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "semloc.cli", "build-map", f"dataset.path={args.dataset}",
                        f"map_dir={out / 'semloc_map'}", *args.overrides], check=True)
        semloc_map_s = time.perf_counter() - t
    map_dir = out / "semloc_map" if args.map else args.map_dir      # with --map: the map just built and timed
    cpu, res, n = semloc_queries(args.dataset, map_dir, out / "semloc", args.overrides)
    pairs = out / "pairs_query.txt"
    write_pairs(res, pairs)
    stages: dict[str, float] = {}
    for r in res:
        for k, v in r.timings.items():
            if k != "total":
                stages[k] = stages.get(k, 0.0) + v
    print(f"{n} queries, {sum(len(r.retrieved) for r in res)} query-database pairs (semloc's retrieval, given to hloc)")
    print(f"semloc CPU s per query {cpu / n:.3f} (one thread, full method):",
          ", ".join(f"{k} {v / n:.3f}" for k, v in sorted(stages.items(), key=lambda kv: -kv[1]) if v / n >= 0.0005))
    print(f"recall semloc (official thresholds, %): {_recall_line(args.dataset, {r.name: r.cam_from_world for r in res if r.localized})}")
    for sift in args.hloc_sift.split(","):
        hout = out / f"hloc_{sift}"
        driver = [args.hloc_python, str(HERE / "hloc_driver.py"), str(Path(args.dataset).resolve()), str(hout), str(pairs),
                  "--sift", sift]
        if args.map or not (hout / "sfm_sift").is_dir():
            subprocess.run([*driver, "--stages", "map"], check=True, cwd=str(out))     # its own thread counts
            h = json.loads((hout / "hloc_times_map.json").read_text())["times"]
            print(f"hloc ({sift} SIFT) map, wall s: " + ", ".join(f"{k} {v:.1f}" for k, v in h.items())
                  + f"; {sum(h.values()):.1f} in all")
            if semloc_map_s is not None:
                print(f"map, wall s: semloc {semloc_map_s:.1f}, hloc {sum(h.values()):.1f}, "
                      f"semloc / hloc = {semloc_map_s / sum(h.values()):.2f}")
        subprocess.run([*driver, "--stages", "query"], check=True, env=env, cwd=str(out))
        hq = json.loads((hout / "hloc_times_query.json").read_text())["times"]
        print(f"hloc ({sift} SIFT) CPU s per query {sum(hq.values()) / n:.3f}:",
              ", ".join(f"{k} {v / n:.3f}" for k, v in hq.items()), f"-> semloc / hloc = {cpu / sum(hq.values()):.2f}")
        print(f"recall hloc ({sift} SIFT) (official thresholds, %): {_recall_line(args.dataset, D.read_poses(hout / 'hloc_poses.txt'))}")


def _recall_line(dataset: str, poses: dict) -> str:
    return ", ".join(f"{c} {100 * v[0]:.1f}/{100 * v[1]:.1f}/{100 * v[2]:.1f}" for c, v in recall(dataset, poses).items())


if __name__ == "__main__":
    main()
