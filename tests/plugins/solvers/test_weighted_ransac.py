"""Weighted RANSAC PnP: recovery, the value of weights at 90% outliers, determinism, degeneracy."""
from __future__ import annotations

import numpy as np
import pytest

import semloc
from semloc.core.types import Camera, Pose

CAM = Camera("SIMPLE_PINHOLE", 640, 480, [500, 320, 240])


def scene(n: int, outliers: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    pose = Pose(np.array([0.98, 0.05, -0.15, 0.1]) + rng.normal(scale=0.05, size=4), np.array([0.3, -0.2, 1.0]))
    cam_pts = np.stack([rng.uniform(-4, 4, n), rng.uniform(-3, 3, n), rng.uniform(4, 20, n)], 1)
    world = pose.inverse().transform(cam_pts)
    px = CAM.project(cam_pts) + rng.normal(scale=0.5, size=(n, 2))
    bad = rng.random(n) < outliers
    px[bad] = rng.uniform([0, 0], [640, 480], size=(bad.sum(), 2))
    return px, world, pose, ~bad


def test_recovers_pose_within_1cm_and_0_1deg():
    px, world, pose, good = scene(1000, 0.5)
    est = semloc.create("solver", "weighted_ransac", seed=0).solve(px, world, CAM)
    dpos, drot = est.cam_from_world.errors_to(pose)
    assert dpos < 0.01 and drot < 0.1 and est.solver == "weighted_ransac"
    assert (est.inlier_mask == good).mean() > 0.98


def test_weights_beat_uniform_sampling_at_90_percent_outliers():
    """Same iteration budget (64 samples); inliers carry 5x the weight of outliers."""
    ok = {"weighted": 0, "uniform": 0}
    for seed in range(12):
        px, world, pose, good = scene(500, 0.9, seed)
        solver = semloc.create("solver", "weighted_ransac", seed=seed, min_iterations=64, max_iterations=64, batch=32)
        for mode, w in (("weighted", np.where(good, 5.0, 1.0)), ("uniform", None)):
            est = solver.solve(px, world, CAM, w)
            if est is not None and est.cam_from_world.errors_to(pose)[0] < 0.05:
                ok[mode] += 1
    assert ok["weighted"] >= 11 and ok["weighted"] >= ok["uniform"] + 5, ok


def test_same_seed_same_pose_other_seed_runs():
    px, world, _, _ = scene(400, 0.6, seed=3)
    a = semloc.create("solver", "weighted_ransac", seed=5).solve(px, world, CAM)
    b = semloc.create("solver", "weighted_ransac", seed=5).solve(px, world, CAM)
    assert np.array_equal(a.cam_from_world.qvec, b.cam_from_world.qvec) and np.array_equal(a.inlier_mask, b.inlier_mask)


def test_degenerate_and_bad_input():
    solver = semloc.create("solver", "weighted_ransac")
    t = np.linspace(0, 1, 30)
    line = np.stack([t, 2 * t, 10 + t], 1)  # collinear world points
    px = CAM.project(line) + 0.1
    assert solver.solve(px, line, CAM) is None
    assert solver.solve(np.zeros((3, 2)), np.zeros((3, 3)), CAM) is None
    with pytest.raises(ValueError, match="finite and >= 0"):
        solver.solve(px, line, CAM, -np.ones(30))
    p2, X, pose, _ = scene(100, 0.0)
    assert solver.solve(p2, X, CAM, np.zeros(100)) is not None  # all-zero weights fall back to uniform
