"""Per-query time by stage, map build time per part and map size, from a localization run.

    semloc demo out=semloc_demo                       # or semloc build-map + localize
    python benchmarks/localization.py semloc_demo/semantic semloc_demo/map

Reads RESULTS/results.json (per-query stage timings) and MAP/map.json (seconds per part); prints tables.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def main(results: str, map_dir: str) -> None:
    doc = json.loads((Path(results) / "results.json").read_text())
    stages: dict[str, list[float]] = {}
    for q in doc["queries"]:
        for k, v in q["timings"].items():
            stages.setdefault(k, []).append(v)
    print(f"per-query time by stage ({len(doc['queries'])} queries, {results})")
    print(f"{'stage':<20} {'median s':>9} {'mean s':>9}")
    for k, v in stages.items():
        print(f"{k:<20} {np.median(v):>9.3f} {np.mean(v):>9.3f}")
    meta = json.loads((Path(map_dir) / "map.json").read_text())
    print(f"\nmap build ({map_dir})")
    print(f"{'part':<20} {'seconds':>9}")
    for part, info in meta["parts"].items():
        print(f"{part:<20} {info.get('seconds', float('nan')):>9.1f}")
    print(f"\n{'file':<20} {'MiB':>9}")
    total = 0
    for f in sorted(Path(map_dir).iterdir()):
        if f.is_file():
            total += f.stat().st_size
            print(f"{f.name:<20} {f.stat().st_size / 2**20:>9.2f}")
    print(f"{'total':<20} {total / 2**20:>9.2f}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
