"""Matching under real day-night change: the WxBS v1.1 lighting pairs of ../shared/data/wxbs_lighting
(12 real pairs, 9 of them day vs night, hand-labelled correspondences), per feature and matcher as semloc's
configs match them (and the hybrids SIFT + X: the union of each kind's matches, as the localizer pools them).

    python benchmarks/wxbs.py [--seeds 4] [--shared ../shared] [--rows a,b] [--cache DIR]

Per row: a fundamental matrix is estimated from the matches (OpenCV's MAGSAC++, 1 px, confidence 0.9999,
10,000 iterations; one run per seed, the seed as USAC's random state); a pair is *solved* when the median symmetric epipolar distance of its
labelled correspondences under that F is below 3 px, and *labelled within 3 px* is the share of them below
3 px. *Inlier ratio*: the share of the matches within 3 px of the epipolar lines of the F that the labelled
correspondences alone give (8-point on all of them), as night_calibration.py measures synthetic pairs. Both averaged over the
seeds (a single pair can flip between seeds), over all 12 pairs and over the 9
day-night pairs. Images at their own size (at most 1024 px). Official weights: ../shared/reference for the
features; LightGlue's from the weights cache (`semloc weights get=disk_lightglue`, `aliked_lightglue`).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

import semloc
from semloc.core.types import Image, LocalFeatures

NIGHT = {"WGLBS/berlin", "WGLBS/charlottenburg", "WGLBS/church", "WGLBS/him", "WGLBS/maidan", "WGLBS/ministry",
         "WGLBS/silasveta2", "WGLBS/warsaw", "WLABS/dh"}

#: row -> (features list, extra overrides): every row is what `semloc localize features=... ...` would match
ROWS = {
    "sift": ("[sift]", []),
    "rootsift": ("[rootsift]", []),
    "superpoint": ("[superpoint]", []),
    "r2d2 (N16, multi-scale)": ("[r2d2]", []),
    "disk": ("[disk]", []),
    "aliked n16": ("[aliked]", []),
    "xfeat": ("[xfeat]", []),
    "disk + lightglue": ("[disk]", ["matcher=lightglue"]),
    "aliked + lightglue": ("[aliked]", ["matcher=lightglue", "matcher.features=aliked",
                                        "matcher.weights=official:aliked_lightglue"]),
    "sift + r2d2 (the paper's union)": ("[sift,r2d2]", []),
    "sift + disk": ("[sift,disk]", []),
    "sift + xfeat": ("[sift,xfeat]", []),
    "sift + disk (lightglue)": ("[sift,disk]",
                                ["+features.disk.matcher={name: lightglue, features: disk, weights: 'official:disk_lightglue'}"]),
    "sift + aliked (lightglue)": ("[sift,aliked]",
                                  ["+features.aliked.matcher={name: lightglue, features: aliked, weights: 'official:aliked_lightglue'}"]),
}


def pairs(root: Path) -> list[tuple[str, Image, Image, np.ndarray]]:
    out = []
    for d in sorted(p.parent for p in root.glob("*/*/corrs.txt")):
        ims = [Image(f"{d.name}/{i}", cv2.cvtColor(cv2.imread(str(d / i)), cv2.COLOR_BGR2RGB)) for i in ("01.png", "02.png")]
        out.append((f"{d.parent.name}/{d.name}", *ims, np.loadtxt(d / "corrs.txt")))
    return out


def symmetric_epipolar(F: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Per correspondence, the mean of its two point-to-epipolar-line distances (pixels)."""
    h1, h2 = np.c_[x1, np.ones(len(x1))], np.c_[x2, np.ones(len(x2))]
    l2, l1 = h1 @ F.T, h2 @ F
    d2 = np.abs(np.sum(l2 * h2, 1)) / np.maximum(np.hypot(l2[:, 0], l2[:, 1]), 1e-12)
    d1 = np.abs(np.sum(l1 * h1, 1)) / np.maximum(np.hypot(l1[:, 0], l1[:, 1]), 1e-12)
    return 0.5 * (d1 + d2)


def magsac(seed: int) -> "cv2.UsacParams":
    """OpenCV's USAC_MAGSAC preset (MAGSAC++ score, sigma local optimization, MAGSAC polisher) with its random
    state set: cv2.setRNGSeed does not reach USAC, whose preset always starts from state 0."""
    u = cv2.UsacParams()
    u.randomGeneratorState, u.threshold, u.confidence, u.maxIterations = seed, 1.0, 0.9999, 10000
    u.score, u.sampler, u.loMethod, u.loIterations, u.loSampleSize = (cv2.SCORE_METHOD_MAGSAC, cv2.SAMPLING_UNIFORM,
                                                                      cv2.LOCAL_OPTIM_SIGMA, 10, 50)
    u.final_polisher, u.final_polisher_iterations = cv2.MAGSAC, 10
    return u


def score(p1: np.ndarray, p2: np.ndarray, corrs: np.ndarray, seed: int) -> tuple[bool, float]:
    if len(p1) < 8:
        return False, 0.0
    F, _ = cv2.findFundamentalMat(p1, p2, magsac(seed))
    if F is None or F.shape != (3, 3):
        return False, 0.0
    d = symmetric_epipolar(F, corrs[:, :2], corrs[:, 2:])
    return bool(np.median(d) < 3.0), float(np.mean(d < 3.0))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--shared", type=Path, default=Path(__file__).resolve().parents[2] / "shared")
    ap.add_argument("--rows", default=None, help="comma-separated row names (default: all)")
    ap.add_argument("--cache", type=Path, default=None, help="keep extracted features here (DIR/<kind>/<pair>_<image>.npz) "
                    "for the next run; delete it when a feature's options change")
    args = ap.parse_args()
    w = args.shared / "reference" / "official_weights"
    weights = [f"features.superpoint.weights={w / 'magicleap_superpoint/superpoint_v1.pth'}",
               f"features.r2d2.weights={w / 'naver_r2d2/r2d2_WASF_N16.pt'}",
               f"features.disk.weights={w / 'cvlab_disk/depth-save.pth'}",
               f"features.aliked.weights={w / 'shiaoming_aliked/aliked-n16.pth'}",
               f"features.xfeat.weights={w / 'verlab_xfeat/xfeat.pt'}"]
    data = pairs(args.shared / "data" / "wxbs_lighting")
    feats: dict[tuple[str, str], object] = {}
    extract_s: dict[str, list[float]] = {}
    rows = [r.strip() for r in args.rows.split(",")] if args.rows else list(ROWS)
    print(f"WxBS lighting: {len(data)} pairs ({sum(n in NIGHT for n, *_ in data)} day-night), {args.seeds} RANSAC seeds")
    print(f"{'features / matcher':<34} {'solved /12':>10} {'night /9':>9} {'labelled <3px':>14} {'night':>6} "
          f"{'inl. ratio':>10} {'night':>6} {'matches':>8} {'match s/pair':>13}")
    for row in rows:
        flist, extra = ROWS[row]
        kinds = flist.strip("[]").split(",")
        used = [o for o in weights if o.split("=")[0].split(".")[1] in kinds]
        cfg = semloc.compose("localize", ["dataset.path=x", "map_dir=y", "out=z", f"features={flist}", *used, *extra])
        matchers = {k: semloc.api.registry().build("matcher", semloc.api.matcher_options(cfg, k)) for k in kinds}
        extractors = {}
        solved, solved_n, share, share_n, nmatch, mtime, inl, inl_n = [], [], [], [], [], [], [], []
        for name, a, b, corrs in data:
            p1, p2 = [], []
            for k in kinds:
                for im in (a, b):
                    cached = args.cache / k / f"{im.name.replace('/', '_')}.npz" if args.cache else None
                    if (k, im.name) not in feats and cached is not None and cached.is_file():
                        with np.load(cached) as z:
                            feats[k, im.name] = LocalFeatures(k, z["kp"], z["s"], z["d"], tuple(z["size"]))
                    if (k, im.name) not in feats:
                        if k not in extractors:
                            extractors[k] = semloc.api.build_features({k: cfg.features[k]})[k]
                        t = time.perf_counter()
                        feats[k, im.name] = extractors[k].extract(im)
                        extract_s.setdefault(k, []).append(time.perf_counter() - t)
                        if cached is not None:
                            cached.parent.mkdir(parents=True, exist_ok=True)
                            f = feats[k, im.name]
                            np.savez(cached, kp=f.keypoints, s=f.scores, d=f.descriptors, size=np.array(f.image_size or im.size))
                fa, fb = feats[k, a.name], feats[k, b.name]
                t = time.perf_counter()
                m = matchers[k].match(fa, fb)
                mtime.append(time.perf_counter() - t)
                p1.append(fa.keypoints[m.indices[:, 0]] - 0.5)     # COLMAP -> the labels' pixel-centre convention
                p2.append(fb.keypoints[m.indices[:, 1]] - 0.5)
            p1, p2 = np.concatenate(p1).astype(np.float64), np.concatenate(p2).astype(np.float64)
            nmatch.append(len(p1))
            # the matches' inlier ratio against the labels: within 3 px of the epipolar lines of the F that the
            # labelled correspondences alone give (8-point, all of them)
            F_gt, _ = cv2.findFundamentalMat(corrs[:, :2], corrs[:, 2:], cv2.FM_8POINT)
            inl.append(float(np.mean(symmetric_epipolar(F_gt, p1, p2) < 3.0)) if len(p1) else 0.0)
            if name in NIGHT:
                inl_n.append(inl[-1])
            res = [score(p1, p2, corrs, s) for s in range(args.seeds)]
            s_ok, s_share = float(np.mean([r[0] for r in res])), float(np.mean([r[1] for r in res]))
            solved.append(s_ok)
            share.append(s_share)
            if name in NIGHT:
                solved_n.append(s_ok)
                share_n.append(s_share)
        print(f"{row:<34} {sum(solved):>10.2f} {sum(solved_n):>9.2f} {np.mean(share):>14.3f} {np.mean(share_n):>6.3f} "
              f"{np.mean(inl):>10.3f} {np.mean(inl_n):>6.3f} {np.mean(nmatch):>8.0f} {np.sum(mtime) / len(data):>13.2f}")
    print("\nextraction, s per image (mean over the WxBS images, this CPU):",
          ", ".join(f"{k} {np.mean(v):.2f}" for k, v in extract_s.items()))


if __name__ == "__main__":
    main()
