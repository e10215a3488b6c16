"""A feature study like the paper's Table 1: recall per condition for SIFT, R2D2 (official weights),
SuperPoint and D2-Net (random weights, flagged), and SIFT + R2D2, on one dense semantic map.

    python benchmarks/feature_study.py [--preset tiny] [--work /tmp/feature_study]

One map holds every feature kind (the retrieval, segmentation and map parts are shared), then each
configuration localizes the same queries. Random-weight rows measure the pipeline, not the feature.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import torch

import semloc
from semloc import pipeline
from semloc.core.evaluation import metrics as evaluation
from semloc.core.io.dataset import Dataset
from semloc.core.io.results import run_provenance
from semloc.core.synth.world import write_world


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--work", type=Path, default=Path("/tmp/semloc_feature_study"))
    ap.add_argument("--shared", type=Path, default=Path(__file__).resolve().parents[2] / "shared")
    args = ap.parse_args()
    ref = args.shared / "reference"
    world = args.work / f"world_{args.preset}"
    if not (world / "synthetic.json").exists():
        write_world(args.preset, 0, world, overwrite=True)
    from semloc.plugins.features.d2net import D2NetModel

    d2 = args.work / "d2net_random.pth"
    torch.manual_seed(0)
    torch.save({"model": D2NetModel().state_dict()}, d2)
    weights = [f"features.r2d2.weights={ref / 'official_weights' / 'naver_r2d2' / 'r2d2_WASF_N16.pt'}",
               f"features.superpoint.weights={ref / 'superpoint_random.pth'}", f"features.d2net.weights={d2}"]
    base = [f"dataset.path={world}", f"map_dir={args.work / 'map'}", "out=unused"]
    rows = {"SIFT": "[sift]", "R2D2 (official N16)": "[r2d2]", "SuperPoint (RANDOM weights)": "[superpoint]",
            "D2-Net (RANDOM weights)": "[d2net]", "SIFT + R2D2": "[sift,r2d2]"}
    every = semloc.compose("localize", [*base, "features=[sift,r2d2,superpoint,d2net]", *weights])
    pipeline.build_map(every, semloc.api.components(every))
    ds = Dataset.open(world)
    gt = ds.query_ground_truth()
    conds = {q.name: q.condition for q in ds.queries}
    order = sorted({c for c in conds.values()})
    print(f"feature study on the {args.preset} synthetic world; recall % at 0.25m,2 / 0.5m,5 / 5m,10 deg")
    print(f"{'features':<28} " + " ".join(f"{c:>17}" for c in order))
    for name, feats in rows.items():
        kinds = feats.strip("[]").split(",")
        ov = [w for w in weights if w.split(".")[1] in kinds]
        cfg = semloc.compose("localize", [*base, f"features={feats}", *ov])
        loc = pipeline.Localizer(cfg, semloc.api.components(cfg))
        res = loc.run({"run": True})["run"]
        ev = evaluation.evaluate({r.name: r.cam_from_world for r in res if r.localized}, gt, conds, ds.benchmark)
        cells = [" / ".join(f"{100 * x:4.0f}" for x in ev["conditions"][c]["official"]) for c in order]
        flags = run_provenance(res, loc.provenance(True))["flags"]
        print(f"{name:<28} " + " ".join(f"{c:>17}" for c in cells) + (f"  [{', '.join(flags)}]" if flags else ""))


if __name__ == "__main__":
    main()
