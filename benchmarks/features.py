"""Extraction time per image (median of N runs) at 640x480 and 1024x768 on this machine's CPU threads, for
semloc's extractors and kornia's SIFT in the same run.

    python benchmarks/features.py [--runs 3] [--shared ../shared]

R2D2 uses the official weights in ../shared/reference/official_weights; SuperPoint uses the random
reference weights (same network, so the same time); D2-Net uses randomly initialized weights of the
official layout (time only: no accuracy claim is made for random weights).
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


def kornia_sift(num_features: int):
    import kornia.feature as KF

    sift = KF.SIFTFeature(num_features=num_features, upright=False)

    def run(rgb: np.ndarray) -> int:
        g = torch.from_numpy(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)).float()[None, None] / 255.0
        with torch.no_grad():
            lafs, resp, desc = sift(g)
        return int(desc.shape[1])

    return run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--shared", type=Path, default=Path(__file__).resolve().parents[2] / "shared")
    args = ap.parse_args()
    ref = args.shared / "reference"
    r2d2 = ref / "official_weights" / "naver_r2d2"
    from semloc.plugins.features.d2net import D2NetModel

    d2 = Path(tempfile.mkdtemp()) / "d2_random.pth"
    torch.manual_seed(0)
    torch.save({"model": D2NetModel().state_dict()}, d2)
    extractors = {
        "sift (OpenCV, 4096)": semloc.create("features", "sift", max_keypoints=4096),
        "r2d2 N16 multiscale (official)": semloc.create("features", "r2d2", weights=str(r2d2 / "r2d2_WASF_N16.pt")),
        "r2d2 N8_big multiscale top 20k": semloc.create("features", "r2d2", weights=str(r2d2 / "r2d2_WASF_N8_big.pt"), top_k=20000),
        "r2d2 N16 single scale": semloc.create("features", "r2d2", weights=str(r2d2 / "r2d2_WASF_N16.pt"), min_scale=1.0),
        "superpoint (random weights)": semloc.create("features", "superpoint", weights=str(ref / "superpoint_random.pth")),
        "d2net single (random weights)": semloc.create("features", "d2net", weights=str(d2)),
        "d2net multiscale (random weights)": semloc.create("features", "d2net", weights=str(d2), multiscale=True),
    }
    import copy

    from semloc.plugins.features.r2d2 import extract_multiscale, normalize_rgb

    nchw = copy.deepcopy(extractors["r2d2 N16 multiscale (official)"].net).to(memory_format=torch.contiguous_format)
    peers = {"r2d2 N16 multiscale, NCHW (before)": lambda rgb: len(extract_multiscale(nchw, normalize_rgb(rgb))[0]),
             "kornia SIFTFeature (4096)": kornia_sift(4096)}
    base = cv2.cvtColor(cv2.imread(str(args.shared / "data" / "opencv_doc_samples" / "graf1.png")), cv2.COLOR_BGR2RGB)
    print(f"torch threads: {torch.get_num_threads()}")
    print(f"{'extractor':<36} {'640x480 s':>10} {'kp':>6} {'1024x768 s':>11} {'kp':>6}")
    for name, fn in [*((k, lambda rgb, e=e: len(e.extract(Image('b', rgb)))) for k, e in extractors.items()), *peers.items()]:
        row = [name]
        for size in ((640, 480), (1024, 768)):
            rgb = cv2.resize(base, size)
            times, n = [], 0
            for _ in range(args.runs):
                t = time.perf_counter()
                n = fn(rgb)
                times.append(time.perf_counter() - t)
            row += [f"{np.median(times):>10.2f}", f"{n:>6d}"]
        print(f"{row[0]:<36} {row[1]} {row[2]} {row[3]:>11} {row[4]}")


if __name__ == "__main__":
    main()
