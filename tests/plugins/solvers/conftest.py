"""A synthetic 2D-3D scene shared by the solver tests."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core.types import Camera, Pose


def make_scene(camera: Camera, n: int, outliers: float, seed: int = 0, pose_jitter: float = 0.0):
    """(pixels (n, 2), world points (n, 3), true cam_from_world, inlier mask): points 4-20 m in front of
    the camera, 0.5 px noise, a fraction `outliers` replaced by random pixels; the pose is perturbed by
    `pose_jitter` (quaternion noise) per seed."""
    rng = np.random.default_rng(seed)
    q = np.array([0.98, 0.05, -0.15, 0.1])
    if pose_jitter:
        q = q + rng.normal(scale=pose_jitter, size=4)
    pose = Pose(q, np.array([0.3, -0.2, 1.0]))
    cam_pts = np.stack([rng.uniform(-4, 4, n), rng.uniform(-3, 3, n), rng.uniform(4, 20, n)], 1)
    world = pose.inverse().transform(cam_pts)
    px = camera.project(cam_pts) + rng.normal(scale=0.5, size=(n, 2))
    bad = rng.random(n) < outliers
    px[bad] = rng.uniform([0, 0], [camera.width, camera.height], size=(bad.sum(), 2))
    return px, world, pose, ~bad


@pytest.fixture
def scene():
    return make_scene
