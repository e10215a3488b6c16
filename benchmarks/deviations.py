"""The paper's method against each of semloc's deviations from it, one switch at a time (docs/paper.md).

    python benchmarks/deviations.py DATASET MAP_DIR [pipeline=default] [segmentation=synth] [other overrides]

Builds the map once (or reuses MAP_DIR), then localizes every query with the paper's settings and
with each switch flipped, and prints recall per condition at the finest threshold of the condition's
benchmark set, plus seconds per query (median) and the uniform-sampling fallbacks. Each row is one
localization run; the semantic variant and the no-semantic ablation share its matching. Results are
written under MAP_DIR/../deviations/<row>/ for a closer look.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import semloc
from semloc.commands import _meta, evaluate_results
from semloc.core import pipeline

#: row name -> the overrides that flip it (empty: the paper's settings)
ROWS = {
    "paper": [],
    "visibility=mean_cone": ["localize.visibility=mean_cone"],
    "projected_points=retrieved_image": ["localize.projected_points=retrieved_image"],
    "solver.score=weighted": ["solver.score=weighted"],
    "drop_dynamic_matches=false": ["localize.drop_dynamic_matches=false"],
    "solver.local_optimization=true": ["solver.local_optimization=true"],
    "min_temp_inliers=0": ["localize.min_temp_inliers=0"],
    "semloc before (all five)": ["localize.visibility=mean_cone", "localize.projected_points=retrieved_image",
                                 "solver.score=weighted", "localize.drop_dynamic_matches=false",
                                 "solver.local_optimization=true"],
}


def main(argv: list[str]) -> None:
    data, map_dir, *extra = argv
    only = [a.split("=", 1)[1].split(",") for a in extra if a.startswith("rows=")]
    extra = [a for a in extra if not a.startswith("rows=")]
    rows = {k: v for k, v in ROWS.items() if not only or k in only[0]}
    base = [f"dataset.path={data}", f"map_dir={map_dir}", "out=unused", *extra]
    cfg = semloc.compose("localize", base)
    pipeline.build_map(cfg, semloc.api.components(cfg))
    table = []
    for row, overrides in rows.items():
        cfg = semloc.compose("localize", [*base, *overrides])
        loc = pipeline.Localizer(cfg, semloc.api.components(cfg))
        runs = loc.run({"semantic": True, "no_semantic": False})
        for variant, res in runs.items():
            if variant == "no_semantic" and row != "paper" and not any(k in o for o in overrides
                                                                        for k in ("drop_dynamic", "local_optimization")):
                continue   # without semantics only the dynamic-class filter and the solver change anything
            out = Path(map_dir).parent / "deviations" / row.replace(" ", "_") / variant
            block = pipeline.write_results(out, res, _meta(cfg, variant == "semantic", loc))
            ev = evaluate_results(data, out)
            secs = float(np.median([r.timings["total"] for r in res]))
            table.append((f"{row}, {variant}", ev["conditions"], secs, block["uniform_fallback"].get("all", 0),
                          block["flags"]))
    conds = list(table[0][1])
    print(f"recall % at the finest threshold per condition; {data}; overrides {extra}")
    print("| row | " + " | ".join(conds) + " | s/query | uniform fallback | flags |")
    print("|---|" + "---|" * (len(conds) + 3))
    for name, c, secs, fb, flags in table:
        print(f"| {name} | " + " | ".join(f"{100 * c[k]['official'][0]:.1f}" for k in conds)
              + f" | {secs:.2f} | {fb} | {', '.join(flags)} |")


if __name__ == "__main__":
    main(sys.argv[1:])
