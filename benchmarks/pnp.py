"""Absolute-pose solvers on the same correspondence sets: semloc's weighted RANSAC vs PoseLib, pycolmap and
OpenCV USAC (MAGSAC++). Prints median time, its ratio to PoseLib's, success rate (within 0.25 m / 2 deg)
and median position error per scenario. Every RANSAC gets the same limits (10,000 iterations at most, 100 at
least, confidence 0.9999, 12 px). `kernel=python` is the weighted RANSAC before its inner loop was compiled
(numpy around one PoseLib P3P call per sample): the before/after of the same algorithm in one run.
`score=weighted` ranks hypotheses by the summed weight of their inliers (a semloc option); the default,
the paper's, counts inliers, which the mixture's repeated facade (160 consistent wrong matches against
about 105 right inliers) wins.

    python benchmarks/pnp.py [--trials 20]

Scenarios: 1000 matches with 50% and 90% random outliers; and a retrieval-like mixture: 20 retrieved
images x 50 matches, 3 right (70% inliers each), 2 showing a repeated facade elsewhere (matches consistent
with one wrong pose) and 15 wrong (random), with weights from semantic-like scores (right > facade > wrong).
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

import semloc
from semloc.core.types import Camera, Pose

CAM = Camera("SIMPLE_PINHOLE", 640, 480, [500, 320, 240])


def _points(rng, pose: Pose, n: int):
    cam_pts = np.stack([rng.uniform(-5, 5, n), rng.uniform(-3, 3, n), rng.uniform(4, 25, n)], 1)
    return CAM.project(cam_pts) + rng.normal(scale=0.7, size=(n, 2)), pose.inverse().transform(cam_pts)


def _pose(rng) -> Pose:
    return Pose(np.array([1.0, 0, 0, 0]) + rng.normal(scale=0.1, size=4), rng.normal(size=3) * 2)


def random_outliers(rng, n: int, ratio: float):
    pose = _pose(rng)
    px, X = _points(rng, pose, n)
    bad = rng.random(n) < ratio
    px[bad] = rng.uniform([0, 0], [640, 480], size=(bad.sum(), 2))
    return px, X, None, pose


def mixture(rng):
    pose = _pose(rng)
    wrong_pose = Pose(pose.qvec, pose.tvec + np.array([6.0, 0, 1.0]))  # the repeated facade, 6 m away
    px, X, w = [], [], []
    for img in range(20):
        if img < 3:
            p, x = _points(rng, pose, 50)
            bad = rng.random(50) < 0.3
            p[bad] = rng.uniform([0, 0], [640, 480], size=(bad.sum(), 2))
            score = rng.uniform(250, 400)
        elif img < 5:
            cam_pts = np.stack([rng.uniform(-5, 5, 80), rng.uniform(-3, 3, 80), rng.uniform(4, 25, 80)], 1)
            p, x = CAM.project(cam_pts) + rng.normal(scale=0.7, size=(80, 2)), wrong_pose.inverse().transform(cam_pts)
            score = rng.uniform(80, 160)
        else:
            p = rng.uniform([0, 0], [640, 480], size=(50, 2))
            x = rng.normal(size=(50, 3)) * 5 + pose.center + [0, 0, 10]
            score = rng.uniform(0, 60)
        px.append(p)
        X.append(x)
        w.append(np.full(len(p), score))
    w = np.concatenate(w)
    return np.concatenate(px), np.concatenate(X), w / w.sum(), pose


def opencv_usac(px, X):
    K = CAM.K.copy()
    K[:2, 2] -= 0.5  # OpenCV's pixel centres are at integers
    params = cv2.UsacParams()
    params.threshold = 12.0
    params.confidence = 0.9999
    params.maxIterations = 10000
    params.sampler = cv2.SAMPLING_UNIFORM
    params.score = cv2.SCORE_METHOD_MAGSAC
    params.loMethod = cv2.LOCAL_OPTIM_SIGMA
    ok, _, rvec, tvec, _ = cv2.solvePnPRansac(X.astype(np.float64), (px - 0.5).astype(np.float64), K, None, params=params)
    if not ok:
        return None
    return Pose.from_Rt(cv2.Rodrigues(rvec)[0], tvec.reshape(3))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    args = ap.parse_args()
    scenarios = {
        "1000 matches, 50% outliers": lambda rng: random_outliers(rng, 1000, 0.5),
        "1000 matches, 90% outliers": lambda rng: random_outliers(rng, 1000, 0.9),
        "mixture 20 images, 3 right": mixture,
    }
    solvers = {
        "semloc weighted (python)": lambda s: semloc.create("solver", "weighted_ransac", seed=s, kernel="python"),
        "semloc weighted_ransac": lambda s: semloc.create("solver", "weighted_ransac", seed=s),
        "semloc score=weighted (py)": lambda s: semloc.create("solver", "weighted_ransac", seed=s, kernel="python",
                                                              score="weighted"),
        "semloc score=weighted": lambda s: semloc.create("solver", "weighted_ransac", seed=s, score="weighted"),
        "poselib (unweighted)": lambda s: semloc.create("solver", "poselib", seed=s),
        "pycolmap (unweighted)": lambda s: semloc.create("solver", "pycolmap", seed=s),
    }
    semloc.create("solver", "weighted_ransac").solve(*random_outliers(np.random.default_rng(99), 100, 0.5)[:2], CAM)  # compile
    print(f"{'scenario':<30} {'solver':<24} {'median ms':>10} {'x poselib':>9} {'success':>8} {'med. pos m':>10}")
    for sname, make in scenarios.items():
        rows = {k: ([], [], []) for k in [*solvers, "opencv USAC MAGSAC++"]}
        for trial in range(args.trials):
            px, X, w, pose = make(np.random.default_rng(trial))
            for name, factory in solvers.items():
                solver = factory(trial)
                t = time.perf_counter()
                est = solver.solve(px, X, CAM, w if name.startswith("semloc") else None)
                rows[name][0].append(time.perf_counter() - t)
                err = np.array(est.cam_from_world.errors_to(pose)) if est is not None else np.array([np.inf, np.inf])
                rows[name][1].append(bool(np.all(err < (0.25, 2.0))))
                rows[name][2].append(err[0])
            t = time.perf_counter()
            est = opencv_usac(px, X)
            rows["opencv USAC MAGSAC++"][0].append(time.perf_counter() - t)
            err = np.array(est.errors_to(pose)) if est is not None else np.array([np.inf, np.inf])
            rows["opencv USAC MAGSAC++"][1].append(bool(np.all(err < (0.25, 2.0))))
            rows["opencv USAC MAGSAC++"][2].append(err[0])
        ref = np.median(rows["poselib (unweighted)"][0])
        for name, (times, ok, pos) in rows.items():
            print(f"{sname:<30} {name:<24} {1000 * np.median(times):>10.2f} {np.median(times) / ref:>9.2f} "
                  f"{100 * np.mean(ok):>7.0f}% {np.median(pos):>10.4f}")


if __name__ == "__main__":
    main()
