"""Unweighted baselines recover a known pose from synthetic correspondences (tolerance 1 cm / 0.1 deg)."""
from __future__ import annotations

import numpy as np
import pytest

import semloc
from semloc.core.types import Camera, Pose

CAM = Camera("SIMPLE_RADIAL", 640, 480, [500, 320, 240, 0.0])


def scene(n: int, outliers: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    pose = Pose(np.array([0.98, 0.05, -0.15, 0.1]), np.array([0.3, -0.2, 1.0]))
    cam_pts = np.stack([rng.uniform(-4, 4, n), rng.uniform(-3, 3, n), rng.uniform(4, 20, n)], 1)
    world = pose.inverse().transform(cam_pts)
    px = CAM.project(cam_pts) + rng.normal(scale=0.5, size=(n, 2))
    bad = rng.random(n) < outliers
    px[bad] = rng.uniform([0, 0], [640, 480], size=(bad.sum(), 2))
    return px, world, pose, ~bad


@pytest.mark.parametrize("name", ["poselib", "pycolmap"])
def test_recovers_pose_with_outliers(name):
    px, world, pose, good = scene(400, 0.5)
    est = semloc.create("solver", name, seed=3).solve(px, world, CAM)
    assert est is not None and est.solver == name
    dpos, drot = est.cam_from_world.errors_to(pose)
    assert dpos < 0.01 and drot < 0.1, (dpos, drot)
    assert (est.inlier_mask & good).sum() >= 0.95 * good.sum()
    assert est.inlier_mask.shape == (400,)


@pytest.mark.parametrize("name", ["poselib", "pycolmap"])
def test_too_few_or_degenerate_gives_none(name):
    solver = semloc.create("solver", name, max_reproj_error=1.0)
    assert solver.solve(np.zeros((3, 2)), np.zeros((3, 3)), CAM) is None
    rng = np.random.default_rng(0)
    px = rng.uniform(0, 400, size=(30, 2))
    assert solver.solve(px, rng.normal(size=(30, 3)) + [0, 0, 10], CAM) is None  # pure noise: < 6 inliers


def test_same_seed_same_pose():
    px, world, _, _ = scene(300, 0.7, seed=2)
    a = semloc.create("solver", "poselib", seed=5).solve(px, world, CAM)
    b = semloc.create("solver", "poselib", seed=5).solve(px, world, CAM)
    assert np.array_equal(a.cam_from_world.qvec, b.cam_from_world.qvec)


def test_length_mismatch_is_an_error():
    with pytest.raises(ValueError, match="same length"):
        semloc.create("solver", "poselib").solve(np.zeros((5, 2)), np.zeros((4, 3)), CAM)
