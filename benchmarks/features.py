"""Local features on this CPU: extraction time per 640x480 image (median of N runs) at one torch thread and at
all of them, keypoints, and correct matches on the Oxford graf pairs of ../shared/data (1-2, 1-3, 1-4: 20 to 40
degrees of viewpoint change of a planar wall, true homographies), each feature matched as its config matches it
(`features.X.matcher`, else the `matcher` group: mutual NN), plus LightGlue for DISK and ALIKED.

    python benchmarks/features.py [--runs 3] [--shared ../shared] [--rows sift,disk,...]

A match is correct when the homography maps its first keypoint within 3 px of the second. Official weights:
../shared/reference/official_weights; LightGlue's from the weights cache (`semloc weights get=disk_lightglue`,
`get=aliked_lightglue`). D2-Net has no official file here: its row uses random weights of the official layout
and reports time only.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

import semloc
from semloc.core.types import Image

#: row -> (feature label, overrides, matcher overrides)
ROWS = {
    "sift (OpenCV, 4096)": ("sift", [], []),
    "rootsift (4096)": ("rootsift", [], []),
    "superpoint (official)": ("superpoint", [], []),
    "r2d2 N16 multi-scale top 5k": ("r2d2", [], []),
    "r2d2 N16 single scale": ("r2d2", ["+features.r2d2.min_scale=1.0"], []),
    "r2d2 N8_big multi-scale top 20k (paper)": ("r2d2_paper", [], []),
    "disk (4096)": ("disk", [], []),
    "aliked n16 (4096)": ("aliked", [], []),
    "aliked n32 (4096)": ("aliked_n32", [], []),
    "xfeat (4096)": ("xfeat", [], []),
    "d2net single scale (random weights)": ("d2net", [], []),
    "disk + lightglue": ("disk", [], ["matcher=lightglue"]),
    "aliked n16 + lightglue": ("aliked", [], ["matcher=lightglue", "matcher.features=aliked",
                                               "matcher.weights=official:aliked_lightglue"]),
}


def correct(f1, f2, m, H) -> int:
    p = np.c_[f1.keypoints[m.indices[:, 0]] - 0.5, np.ones(len(m.indices))] @ H.T
    return int((np.linalg.norm(p[:, :2] / p[:, 2:] - (f2.keypoints[m.indices[:, 1]] - 0.5), axis=1) < 3).sum())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--shared", type=Path, default=Path(__file__).resolve().parents[2] / "shared")
    ap.add_argument("--rows", default=None, help="comma-separated row names or prefixes (default: all)")
    args = ap.parse_args()
    w = args.shared / "reference" / "official_weights"
    from semloc.plugins.features.d2net import D2NetModel

    d2 = Path(tempfile.mkdtemp()) / "d2_random.pth"
    torch.manual_seed(0)
    torch.save({"model": D2NetModel().state_dict()}, d2)
    weights = {"superpoint": w / "magicleap_superpoint/superpoint_v1.pth", "r2d2": w / "naver_r2d2/r2d2_WASF_N16.pt",
               "r2d2_paper": w / "naver_r2d2/r2d2_WASF_N8_big.pt", "disk": w / "cvlab_disk/depth-save.pth",
               "aliked": w / "shiaoming_aliked/aliked-n16.pth", "aliked_n32": w / "shiaoming_aliked/aliked-n32.pth",
               "xfeat": w / "verlab_xfeat/xfeat.pt", "d2net": d2}
    graf = args.shared / "data" / "oxford_affine_graf"
    images = {i: Image(f"img{i}", cv2.cvtColor(cv2.imread(str(graf / f"img{i}.ppm")), cv2.COLOR_BGR2RGB)) for i in (1, 2, 3, 4)}
    homographies = {i: np.loadtxt(graf / f"H1to{i}p") for i in (2, 3, 4)}
    bench = Image("b", cv2.resize(images[1].pixels, (640, 480), interpolation=cv2.INTER_AREA))
    threads = torch.get_num_threads()
    rows = [r for r in ROWS if not args.rows or any(r.startswith(p.strip()) for p in args.rows.split(","))]
    print(f"CPU: {threads} torch threads at most; graf: correct matches (3 px) / matches")
    print(f"{'extractor':<40} {'s 1 thr':>8} {f's {threads} thr':>8} {'kp':>6} {'graf 1-2':>11} {'graf 1-3':>11} "
          f"{'graf 1-4':>11} {'match s/pair':>13}")
    for row in rows:
        label, over, mover = ROWS[row]
        cfg = semloc.compose("localize", ["dataset.path=x", "map_dir=y", "out=z", f"features=[{label}]",
                                          f"features.{label}.weights={weights[label]}" if label in weights else "seed=0",
                                          *over, *mover])
        ext = semloc.api.build_features(cfg.features)[label]
        matcher = semloc.api.registry().build("matcher", semloc.api.matcher_options(cfg, label))
        times = {}
        for n in (1, threads):
            torch.set_num_threads(n)
            ts = []
            for _ in range(args.runs):
                t = time.perf_counter()
                kp = len(ext.extract(bench))
                ts.append(time.perf_counter() - t)
            times[n] = float(np.median(ts))
        torch.set_num_threads(threads)
        if label == "d2net":
            print(f"{row:<40} {times[1]:>8.2f} {times[threads]:>8.2f} {kp:>6d} {'-':>11} {'-':>11} {'-':>11} {'-':>13}")
            continue
        f = {i: ext.extract(im) for i, im in images.items()}
        cells, mt = [], []
        for i, H in homographies.items():
            t = time.perf_counter()
            m = matcher.match(f[1], f[i])
            mt.append(time.perf_counter() - t)
            cells.append(f"{correct(f[1], f[i], m, H)}/{len(m.indices)}")
        print(f"{row:<40} {times[1]:>8.2f} {times[threads]:>8.2f} {kp:>6d} {cells[0]:>11} {cells[1]:>11} {cells[2]:>11} "
              f"{np.mean(mt):>13.2f}")


if __name__ == "__main__":
    main()
