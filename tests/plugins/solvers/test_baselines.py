"""Unweighted baselines recover a known pose from synthetic correspondences (tolerance 1 cm / 0.1 deg)."""
from __future__ import annotations

import numpy as np
import pytest

import semloc
from semloc.core.types import Camera

CAM = Camera("SIMPLE_RADIAL", 640, 480, [500, 320, 240, 0.0])


@pytest.mark.parametrize("name", ["poselib", "pycolmap"])
def test_recovers_pose_with_outliers(name, scene):
    px, world, pose, good = scene(CAM, 400, 0.5)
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


def test_same_seed_same_pose(scene):
    px, world, _, _ = scene(CAM, 300, 0.7, seed=2)
    a = semloc.create("solver", "poselib", seed=5).solve(px, world, CAM)
    b = semloc.create("solver", "poselib", seed=5).solve(px, world, CAM)
    assert np.array_equal(a.cam_from_world.qvec, b.cam_from_world.qvec)


def test_length_mismatch_is_an_error():
    with pytest.raises(ValueError, match="same length"):
        semloc.create("solver", "poselib").solve(np.zeros((5, 2)), np.zeros((4, 3)), CAM)
