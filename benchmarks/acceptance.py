"""Calibrate the acceptance rule (localize.accept) on localization results of a world the report does not use.

    python benchmarks/acceptance.py DATASET RESULTS [RESULTS ...]

Each RESULTS folder holds results.json and poses.txt (semloc localize). A query's pose is "right"
within the finest threshold of its condition's benchmark set (core.evaluation.metrics.acceptance). Every rule of the grid
(min_inliers x min_hull_fraction x min_image_score) is scored by Youden's J (share of right poses
accepted + share of wrong ones rejected - 1); the table prints the best rules and their precision
(right among accepted) and rejected-wrong (wrong among rejected).
"""
from __future__ import annotations

import itertools
import json
import sys
from pathlib import Path

from semloc.core.evaluation.metrics import acceptance
from semloc.core.io.dataset import Dataset, read_poses
from semloc.core.localization.conf import AcceptConf
from semloc.core.localization.localizer import accepted


def main(argv: list[str]) -> None:
    data, *runs = argv
    ds = Dataset.open(data)
    gt, conds = ds.query_ground_truth(), {q.name: q.condition or "all" for q in ds.queries}
    confidences, estimates = {}, {}
    for k, run in enumerate(runs):   # queries of several runs are pooled under distinct keys
        for q in json.loads((Path(run) / "results.json").read_text())["queries"]:
            confidences[(k, q["name"])] = q["confidence"]
        estimates.update({(k, n): p for n, p in read_poses(Path(run) / "poses.txt").items()})
    keys = [key for key in confidences if key[1] in gt]
    gt_k, conds_k = {key: gt[key[1]] for key in keys}, {key: conds.get(key[1], "all") for key in keys}
    grid = itertools.product((6, 10, 12, 15, 20, 25, 30, 40, 60), (0.0, 0.01, 0.02, 0.03, 0.05, 0.08, 0.1, 0.15), (0, 1))
    rows = []
    for n, hull, score in grid:
        rule = {"min_inliers": n, "min_hull_fraction": hull, "min_image_score": score}
        a = acceptance({key: accepted(confidences[key], AcceptConf(**rule)) for key in keys}, estimates, gt_k, conds_k, ds.benchmark)["all"]
        tp = round(a["precision"] * a["accepted"]) if a["accepted"] else 0
        tn = round(a["rejected_wrong"] * (a["queries"] - a["accepted"])) if a["queries"] > a["accepted"] else 0
        wrong = a["queries"] - a["right"]
        j = (tp / a["right"] if a["right"] else 0) + (tn / wrong if wrong else 0) - 1
        rows.append((j, rule, a))
    rows.sort(key=lambda r: -r[0])
    print(f"{len(keys)} queries, {rows[0][2]['right']} right; best rules by Youden's J")
    print("| J | min_inliers | min_hull_fraction | min_image_score | accepted | precision | rejected wrong | recall |")
    print("|---|---|---|---|---|---|---|---|")
    for j, rule, a in rows[:10]:
        print(f"| {j:.3f} | {rule['min_inliers']} | {rule['min_hull_fraction']} | {rule['min_image_score']} | {a['accepted']} | "
              f"{100 * a['precision']:.1f} | {100 * a['rejected_wrong']:.1f} | {100 * a['recall']:.1f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
