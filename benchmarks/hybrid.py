"""A hybrid against its members over several RANSAC seeds (docs/features.md, "A hybrid against its best
member, over four RANSAC seeds").

    python benchmarks/hybrid.py DATASET MAP_DIR pipeline=hybrid_superpoint [seeds=0,1,2,3]
        [rows=NAME,NAME] [row.NAME="override override"] [ablate=true] [other overrides for every row]

Builds MAP_DIR for the pipeline once (or reuses it), then localizes every query once per row and seed
and prints recall % at the finest threshold of each condition's benchmark set: the mean over the seeds
and, in brackets, the lowest and highest. The rows are the pipeline itself (first), each of its feature
kinds alone (the same map, the same matcher), and `row.NAME=` rows of your own (e.g.
`row.full="solver=weighted_ransac_full"`; `kinds=sift` in a row keeps only those kinds).

A seed is the seed of both RANSACs (the temporary poses and the final one); retrieval, segmentation and
matching do not depend on it, so each query's retrieval, segmentation and per-image matches are computed
once and shared by every row and seed with the same matcher and lift options (memoized in this process
only; a row with another retrieval or segmentation config is refused by the map's part hashes). So only
the first run computes every stage: the clock printed is its median per-query total; the other runs'
results.json say which stages were memoized. Results of every run go to MAP_DIR/../hybrid/<row>/seed<S>/
(results.json, poses.txt). `ablate=true` adds a row without semantic weighting per row (the same matches
and temporary poses, the final RANSAC uniform; in MAP_DIR/../hybrid/<row>/no_semantic/seed<S>/).
"""
from __future__ import annotations

import dataclasses
import json
import logging
import shlex
import sys
from pathlib import Path

import numpy as np
from omegaconf import open_dict

import semloc
from semloc import pipeline
from semloc.commands import _meta
from semloc.core.evaluation.metrics import evaluate, threshold_sets
from semloc.core.io.dataset import Dataset
from semloc.core.types import Correspondences2D3D

logger = logging.getLogger("benchmarks.hybrid")
_MATCHES: dict[tuple, tuple] = {}     # (query, database image, kind, its matcher, lift options) -> (corr, entry updates)
_SHARED: dict[tuple, object] = {}     # (stage, query) -> retrieval / segmentation output
_HITS: set[str] = set()               # the stages a run took from the memo


def _memoize(loc: pipeline.Localizer) -> None:
    """Share retrieval, segmentation and matching between Localizers of one dataset (module doc)."""
    current = {}
    lift = json.dumps({k: getattr(loc.lc, k) for k in ("depth_tolerance", "drop_dynamic_matches", "lift", "lift_radius")},
                      sort_keys=True, default=str)
    localize, retrieve, match = loc._localize, loc.retrieve, loc.match_and_lift
    segment = loc.c.segmentation.segment

    def _localize(q, variants):
        current["q"] = q.name
        return localize(q, variants)

    def _retrieve(image, condition):
        key = ("retrieval", current["q"], loc.top_k(condition))
        if key not in _SHARED:
            _SHARED[key] = retrieve(image, condition)
        else:
            _HITS.add("retrieval")
        return _SHARED[key]

    def _segment(image):
        key = ("segmentation", current["q"])
        if key not in _SHARED:
            _SHARED[key] = segment(image)
        else:
            _HITS.add("segmentation")
        return _SHARED[key]

    def _match(feats_q, db_name, entry=None):
        parts = []
        for kind, fq in feats_q.items():       # per kind: a hybrid's pooled matches are its members' matches
            key = (current["q"], db_name, kind, repr(loc.c.matchers[kind].conf), lift)
            if key not in _MATCHES:
                scratch = {"dynamic_dropped": 0}
                _MATCHES[key] = (match({kind: fq}, db_name, scratch), scratch)
            else:
                _HITS.add("matching")
            corr, scratch = _MATCHES[key]
            parts.append(corr)
            if entry is not None:
                for k, v in scratch.items():
                    entry[k] = entry.get(k, 0) + v
        return Correspondences2D3D.concatenate(parts)       # the kinds in order, as match_and_lift pools them

    loc._localize, loc.retrieve, loc.match_and_lift = _localize, _retrieve, _match
    loc.c.segmentation.segment = _segment


def _seeded(comps, seed: int) -> None:
    for stage in ("solver", "temp_solver"):
        comp = getattr(comps, stage)
        comp.conf = dataclasses.replace(comp.conf, seed=seed)


def main(argv: list[str]) -> None:
    data, map_dir, *extra = argv
    opts = {k: v for k, v in (a.split("=", 1) for a in extra if a.split("=", 1)[0] in ("seeds", "rows", "ablate"))}
    own = {a.split("=", 1)[0][4:]: shlex.split(a.split("=", 1)[1]) for a in extra if a.startswith("row.")}
    extra = [a for a in extra if a.split("=", 1)[0] not in ("seeds", "rows", "ablate") and not a.startswith("row.")]
    seeds = [int(s) for s in opts.get("seeds", "0,1,2,3").split(",")]
    ablate = opts.get("ablate", "false").lower() in ("1", "true", "yes")
    base = [f"dataset.path={data}", f"map_dir={map_dir}", "out=unused", "executor.workers=1", *extra]
    cfg = semloc.compose("localize", base)
    pipeline.build_map(cfg, semloc.api.components(cfg))
    kinds = list(cfg.features)
    rows = {f"{cfg.method.name} (the pipeline)": []}    # first: its first run computes every stage
    rows.update({k: [] for k in kinds} if len(kinds) > 1 else {})
    rows.update(own)
    if "rows" in opts:
        rows = {k: v for k, v in rows.items() if k.split(" ")[0] in opts["rows"].split(",")}
    if "rows" in opts and next(iter(rows), "").split(" ")[0] != cfg.method.name:
        logger.warning("the pipeline's own row is not among rows=: the clock printed is that of the first row")
    ds = Dataset.open(data)
    gt, conds = ds.query_ground_truth(), {q.name: q.condition or "all" for q in ds.queries}
    table: dict[str, list[dict]] = {}
    clock = None
    fallback: dict[str, list[int]] = {}
    flags: dict[str, list[str]] = {}
    for row, overrides in rows.items():
        only = [o.split("=", 1)[1].split(",") for o in overrides if o.startswith("kinds=")]
        overrides = [o for o in overrides if not o.startswith("kinds=")]
        rcfg = semloc.compose("localize", [*base, *overrides])
        only = only[0] if only else [row] if row in kinds else None
        if only:                          # members: the pipeline's own config of those kinds, the others left out
            with open_dict(rcfg):
                rcfg.features = {k: rcfg.features[k] for k in only}
                rcfg.method.name = row.split(" ")[0]
                rcfg.method.description = f"{cfg.method.name} with only {', '.join(only)} (benchmarks/hybrid.py)"
        comps = semloc.api.components(rcfg)
        loc = pipeline.Localizer(rcfg, comps)
        _memoize(loc)
        for seed in seeds:
            _seeded(comps, seed)
            variants = {row: bool(rcfg.semantic)}
            if ablate and rcfg.semantic:
                variants[f"{row}, no semantic"] = False     # the same matches and temporary poses, uniform RANSAC
            _HITS.clear()
            runs = loc.run(variants)
            if clock is None:             # the first run: nothing memoized yet (query features: their cache's clock)
                clock = float(np.median([r.timings["total"] for r in runs[row]]))
            for name, res in runs.items():
                out = Path(map_dir).parent / "hybrid" / name.split(" ")[0].rstrip(",") / \
                    ("no_semantic" if not variants[name] else "") / f"seed{seed}"
                meta = _meta(rcfg, variants[name], loc)
                for node in (meta["config"], meta["config"]["solver"], meta["config"]["temp_solver"]):
                    node["seed"] = seed
                meta["memoized_stages"] = sorted(_HITS)     # their timings are ~0 here: not this row's clock
                block = pipeline.write_results(out, res, meta)
                fallback.setdefault(name, []).append(block["uniform_fallback"].get("all", 0))
                flags[name] = block["flags"]
                ev = evaluate({r.name: r.cam_from_world for r in res if r.localized}, gt, conds, ds.benchmark,
                              threshold_sets(ds.thresholds, rcfg.get("evaluate")))
                table.setdefault(name, []).append({c: 100 * v["official"][0] for c, v in ev["conditions"].items()})
    names = list(next(iter(table.values()))[0])
    print(f"recall % at the finest threshold per condition, mean [min-max] over seeds {seeds}; {data}; {extra}")
    print(f"the first row's clock, its first run (nothing memoized): {clock:.2f} s/query (median; "
          f"{cfg.executor.get('workers')} worker)")
    print("| row | " + " | ".join(names) + " | uniform fallback (mean) | flags |")
    print("|---|" + "---|" * (len(names) + 2))
    for row, runs in table.items():
        cells = []
        for c in names:
            v = np.array([r[c] for r in runs])
            cells.append(f"{v.mean():.2f} [{v.min():.1f}-{v.max():.1f}]" if len(v) > 1 else f"{v[0]:.1f}")
        print(f"| {row} | " + " | ".join(cells) + f" | {np.mean(fallback[row]):.1f}/{len(res)} | {', '.join(flags[row])} |")


if __name__ == "__main__":
    main(sys.argv[1:])
