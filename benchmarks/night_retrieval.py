"""Per night query, what retrieval gave the rest of the pipeline: two (or more) runs side by side.

    python benchmarks/night_retrieval.py DATASET RESULTS_A [RESULTS_B ...] [condition=night]

For each query of the condition and each RESULTS folder (its results.json and eval.json): the rank of the
first true neighbour among the retrieved database images (camera centres within 10 m, viewing directions
within 45 degrees: core.evaluation.metrics.same_scene) and the inliers of its temporary pose (0: fewer matches than
a temporary pose needs), how many true neighbours were retrieved and the most inliers among their temporary
poses, and whether the final pose is within the condition's finest threshold. Prints a markdown table and the counts.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from semloc.core.evaluation.metrics import same_scene
from semloc.core.io.dataset import Dataset


def rows(ds: Dataset, gt: dict, results: Path, condition: str) -> dict[str, tuple]:
    """{query: (rank of the first true neighbour or None, its temporary pose's inliers, images retrieved,
    within the finest threshold, true neighbours retrieved, the most inliers of their temporary poses)} from RESULTS/results.json
    and RESULTS/eval.json (`semloc evaluate`)."""
    doc = json.loads((results / "results.json").read_text())
    ev = json.loads((results / "eval.json").read_text())
    db = {r.name: r.cam_from_world for r in ds.database}
    out = {}
    for q in doc["queries"]:
        if not (q.get("condition") or "").startswith(condition):
            continue
        true = [(k + 1, r.get("temp_inliers") or 0) for k, r in enumerate(q.get("retrieved", []))
                if same_scene(db[r["name"]], gt[q["name"]])]
        rank, inliers = true[0] if true else (None, None)
        best = max((n for _, n in true), default=None)
        t_pos, t_rot = ev["thresholds"][ev["conditions"][q["condition"]]["thresholds"]][0]
        err = ev["errors"].get(q["name"])
        ok = err is not None and err[0] <= t_pos and err[1] <= t_rot
        out[q["name"]] = (rank, inliers, len(q.get("retrieved", [])), ok, len(true), best)
    return out


def main(argv: list[str]) -> None:
    opts = dict(a.split("=", 1) for a in argv if a.startswith("condition="))
    data, *runs = [a for a in argv if not a.startswith("condition=")]
    ds = Dataset.open(data)
    condition = opts.get("condition", "night")
    gt = ds.query_ground_truth()
    per = [rows(ds, gt, Path(r), condition) for r in runs]
    names = sorted(per[0])
    head = " | ".join(f"{Path(r).parent.name}/{Path(r).name}: first true neighbour's rank and temporary-pose inliers; "
                      "true neighbours retrieved, their most inliers; localized" for r in runs)
    print(f"| query | {head} |")
    print("|---|" + "---|" * len(runs))
    for n in names:
        cells = []
        for p in per:
            rank, inl, k, ok, ntrue, best = p[n]
            cells.append(f"{rank if rank else f'none in {k}'}, {inl if inl is not None else '-'}; {ntrue}, "
                         f"{best if best is not None else '-'}; {'yes' if ok else 'no'}")
        print(f"| {n} | " + " | ".join(cells) + " |")
    for r, p in zip(runs, per):
        ranks = [v[0] for v in p.values()]
        print(f"{r}: {sum(v[3] for v in p.values())}/{len(p)} localized; first true neighbour at rank 1-2 for "
              f"{sum(1 for x in ranks if x and x <= 2)}, rank 3+ for {sum(1 for x in ranks if x and x > 2)}, "
              f"not retrieved for {sum(1 for x in ranks if not x)}")


if __name__ == "__main__":
    main(sys.argv[1:])
