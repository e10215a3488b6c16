"""Weighted RANSAC PnP: recovery, the value of weights at 90% outliers, determinism, degeneracy."""
from __future__ import annotations

import numpy as np
import pytest

import semloc
from semloc.core.types import Camera

CAM = Camera("SIMPLE_PINHOLE", 640, 480, [500, 320, 240])


def test_recovers_pose_within_1cm_and_0_1deg(scene):
    px, world, pose, good = scene(CAM, 1000, 0.5, pose_jitter=0.05)
    est = semloc.create("solver", "weighted_ransac", seed=0).solve(px, world, CAM)
    dpos, drot = est.cam_from_world.errors_to(pose)
    assert dpos < 0.01 and drot < 0.1 and est.solver == "weighted_ransac"
    assert (est.inlier_mask == good).mean() > 0.98


def test_weights_beat_uniform_sampling_at_90_percent_outliers(scene):
    """Same iteration budget (64 samples); inliers carry 5x the weight of outliers."""
    ok = {"weighted": 0, "uniform": 0}
    for seed in range(12):
        px, world, pose, good = scene(CAM, 500, 0.9, seed, pose_jitter=0.05)
        solver = semloc.create("solver", "weighted_ransac", seed=seed, min_iterations=64, max_iterations=64, batch=32)
        for mode, w in (("weighted", np.where(good, 5.0, 1.0)), ("uniform", None)):
            est = solver.solve(px, world, CAM, w)
            if est is not None and est.cam_from_world.errors_to(pose)[0] < 0.05:
                ok[mode] += 1
    assert ok["weighted"] >= 11 and ok["weighted"] >= ok["uniform"] + 5, ok


def test_same_seed_same_pose_other_seed_runs(scene):
    px, world, _, _ = scene(CAM, 400, 0.6, seed=3, pose_jitter=0.05)
    a = semloc.create("solver", "weighted_ransac", seed=5).solve(px, world, CAM)
    b = semloc.create("solver", "weighted_ransac", seed=5).solve(px, world, CAM)
    assert np.array_equal(a.cam_from_world.qvec, b.cam_from_world.qvec) and np.array_equal(a.inlier_mask, b.inlier_mask)


def test_degenerate_and_bad_input(scene):
    solver = semloc.create("solver", "weighted_ransac")
    t = np.linspace(0, 1, 30)
    line = np.stack([t, 2 * t, 10 + t], 1)  # collinear world points
    px = CAM.project(line) + 0.1
    assert solver.solve(px, line, CAM) is None
    assert solver.solve(np.zeros((3, 2)), np.zeros((3, 3)), CAM) is None
    with pytest.raises(ValueError, match="finite and >= 0"):
        solver.solve(px, line, CAM, -np.ones(30))
    p2, X, pose, _ = scene(CAM, 100, 0.0, pose_jitter=0.05)
    assert solver.solve(p2, X, CAM, np.zeros(100)) is not None  # all-zero weights fall back to uniform
