"""The paper's method against each of semloc's deviations from it, one switch at a time (docs/paper.md).

    python benchmarks/deviations.py DATASET MAP_DIR [pipeline=default] [segmentation=synth] [other overrides]

Builds the map once (or reuses MAP_DIR), then localizes every query with the paper's settings and
with each switch flipped, and prints recall per condition at the finest threshold of the condition's
benchmark set, plus seconds per query (median) and the uniform-sampling fallbacks. Each row is one
localization run; the semantic variant and the no-semantic ablation share its matching. A row that changes
what the map holds (features, retrieval, labels, map options) runs on its own copy of MAP_DIR brought up to
date (MAP_DIR__<row>: only the changed parts are rebuilt); `map.patchmatch.*` rows run only on a map=mvs
map. `rows=paper,visibility=mean_cone` picks rows (by name or its first word). Results are written under
MAP_DIR/../deviations/<MAP_DIR name>/<row>/ for a closer look.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

import semloc
from semloc import pipeline
from semloc.commands import _meta, evaluate_results

#: row name -> the overrides that flip it (empty: the paper's settings)
ROWS = {
    "paper": [],
    "features=[sift] (plain SIFT, not RootSIFT)": ["features=[sift]"],
    "solver=weighted_ransac_preemptive (semloc's earlier solver)": ["solver=weighted_ransac_preemptive"],
    "solver.preemptive=100": ["solver.preemptive=100"],
    "solver.refinement_accept=support": ["solver.refinement_accept=support"],
    "map.void_vote=ignore": ["map.void_vote=ignore"],
    "map.patchmatch.max_cost=0.7 (map=mvs)": ["map.patchmatch.max_cost=0.7"],
    "RootSIFT matched by mutual NN alone (no ratio test)": ["features.rootsift.matcher.ratio_test=null"],
    "RootSIFT contrast_threshold=0.04 (OpenCV's)": ["features.rootsift.contrast_threshold=0.04"],
    "RootSIFT max_keypoints=8192": ["features.rootsift.max_keypoints=8192"],
    "retrieval=netvlad weights=synth": ["retrieval=netvlad", "weights=synth"],
    "visibility=mean_cone": ["localize.visibility=mean_cone"],
    "projected_points=retrieved_image": ["localize.projected_points=retrieved_image"],
    "solver.score=weighted": ["solver.score=weighted"],
    "drop_dynamic_matches=false": ["localize.drop_dynamic_matches=false"],
    "solver.local_optimization=true": ["solver.local_optimization=true"],
    "min_temp_inliers=0": ["localize.min_temp_inliers=0"],
    "semloc before issue 38 (plain SIFT, earlier solver, void ignored, cost cut)": [
        "features=[sift]", "solver=weighted_ransac_preemptive", "map.void_vote=ignore", "map.patchmatch.max_cost=0.7"],
}
#: override keys that change what the map holds: such a row gets its own map, a copy of MAP_DIR brought up to
#: date (build-map rebuilds only the parts whose config changed)
MAP_KEYS = ("features", "retrieval", "weights", "segmentation", "map")
#: override keys whose rows change nothing without semantics (their no-semantic run is not repeated)
SEMANTIC_ONLY = ("localize.visibility", "localize.projected_points", "localize.min_temp_inliers", "solver.score")


def _key(override: str) -> str:
    return override.lstrip("+~").split("=", 1)[0]


def _changes_map(overrides: list[str]) -> bool:
    keys = [_key(o) for o in overrides]
    return any(k.split(".", 1)[0] in MAP_KEYS and ".matcher" not in k for k in keys)


def main(argv: list[str]) -> None:
    data, map_dir, *extra = argv
    only = [a.split("=", 1)[1].split(",") for a in extra if a.startswith("rows=")]
    extra = [a for a in extra if not a.startswith("rows=")]
    rows = {k: v for k, v in ROWS.items() if not only or k in only[0] or k.split(" ", 1)[0] in only[0]}
    base = [f"dataset.path={data}", f"map_dir={map_dir}", "out=unused", *extra]
    cfg = semloc.compose("localize", base)
    mvs = str(cfg.map.name) == "mvs"
    pipeline.build_map(cfg, semloc.api.components(cfg))
    table = []
    for row, overrides in rows.items():
        if not mvs:    # a map from depth files has no MVS stage: its options are not overrides there
            overrides = [o for o in overrides if not _key(o).startswith("map.patchmatch")]
            if not overrides and row != "paper":
                continue
        row_map = map_dir
        if _changes_map(overrides):
            row_map = f"{map_dir}__{''.join(c if c.isalnum() else '_' for c in row.split(' (')[0])}"
            if not Path(row_map).exists():
                shutil.copytree(map_dir, row_map)
            row_cfg = semloc.compose("localize", [*base, f"map_dir={row_map}", *overrides])
            pipeline.build_map(row_cfg, semloc.api.components(row_cfg))
        cfg = semloc.compose("localize", [*base, f"map_dir={row_map}", *overrides])
        loc = pipeline.Localizer(cfg, semloc.api.components(cfg))
        runs = loc.run({"semantic": True, "no_semantic": False})
        for variant, res in runs.items():
            if variant == "no_semantic" and row != "paper" and all(_key(o).startswith(SEMANTIC_ONLY) for o in overrides):
                continue   # without semantics these switches change nothing
            out = Path(map_dir).parent / "deviations" / Path(map_dir).name / row.split(" (")[0].replace(" ", "_") / variant
            block = pipeline.write_results(out, res, _meta(cfg, variant == "semantic", loc))
            ev = evaluate_results(data, out)
            secs = float(np.median([r.timings["total"] for r in res]))
            table.append((f"{row}, {variant}", ev["conditions"], secs, block["uniform_fallback"].get("all", 0),
                          block["flags"]))
            print(_line(table[-1]), flush=True)     # each row as it is measured (a long run shows progress)
    conds = list(table[0][1])
    print(f"recall % at the finest threshold per condition; {data}; overrides {extra}")
    print("| row | " + " | ".join(conds) + " | s/query | uniform fallback | flags |")
    print("|---|" + "---|" * (len(conds) + 3))
    for entry in table:
        print(_line(entry))


def _line(entry) -> str:
    name, c, secs, fb, flags = entry
    return (f"| {name} | " + " | ".join(f"{100 * c[k]['official'][0]:.1f}" for k in c)
            + f" | {secs:.2f} | {fb} | {', '.join(flags)} |")


if __name__ == "__main__":
    main(sys.argv[1:])
