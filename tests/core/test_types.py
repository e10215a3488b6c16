"""Types validate their inputs (naming the field and the shape) and the pose algebra is right."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core.geometry import look_at, qvec_to_rotmat, rotmat_to_qvec
from semloc.core.types import Camera, Correspondences2D3D, Image, LabelMap, LocalFeatures, Matches, Pose, PoseEstimate


def random_pose(rng) -> Pose:
    q = rng.normal(size=4)
    return Pose(q, rng.normal(size=3) * 5)


def test_quaternion_roundtrip_and_sign():
    rng = np.random.default_rng(0)
    for _ in range(100):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        R = qvec_to_rotmat(q)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1)
        assert np.allclose(rotmat_to_qvec(R), q, atol=1e-10)


def test_pose_inverse_compose_center():
    rng = np.random.default_rng(1)
    a, b = random_pose(rng), random_pose(rng)
    x = rng.normal(size=(5, 3))
    assert np.allclose((a * b).transform(x), a.transform(b.transform(x)))
    assert np.allclose(a.inverse().transform(a.transform(x)), x)
    assert np.allclose(a.transform(a.center[None]), 0, atol=1e-9)
    dpos, drot = a.errors_to(a)
    assert dpos < 1e-9 and drot < 1e-5


def test_pose_errors_known_values():
    a = Pose.identity()
    R = qvec_to_rotmat(np.array([np.cos(np.radians(5)), 0, 0, np.sin(np.radians(5))]))  # 10 deg about z
    b = Pose.from_Rt(R, np.array([0.0, 0, -1]))
    dpos, drot = a.errors_to(b)
    assert np.isclose(drot, 10.0) and np.isclose(dpos, 1.0)


def test_look_at_axes():
    R = look_at(np.zeros(3), np.array([1.0, 0, 0]))
    assert np.allclose(R @ np.array([1.0, 0, 0]), [0, 0, 1])  # forward is +z
    assert np.allclose(R @ np.array([0, 0, 1.0]), [0, -1, 0])  # world up is image up (-y)


def test_camera_validation_and_projection():
    cam = Camera("PINHOLE", 320, 240, [200, 210, 160, 120])
    assert np.allclose(cam.project(np.array([[0, 0, 2.0], [1, 1, 2]])), [[160, 120], [260, 225]])
    with pytest.raises(ValueError, match="camera model 'FISHEYE'"):
        Camera("FISHEYE", 10, 10, [1, 1, 1])
    with pytest.raises(ValueError, match=r"params must have shape \(3\)"):
        Camera("SIMPLE_PINHOLE", 10, 10, [1, 1, 1, 1])
    with pytest.raises(ValueError, match="focal lengths must be > 0"):
        Camera("SIMPLE_PINHOLE", 10, 10, [0, 5, 5])


def test_distorted_camera_rays_invert_projection():
    cam = Camera("OPENCV", 640, 480, [500, 510, 320, 240, -0.1, 0.02, 0.001, -0.002])
    pts = np.array([[0.1, -0.2, 1.0], [0.3, 0.25, 1.0]])
    assert np.allclose(cam.pixel_rays(cam.project(pts)), pts[:, :2], atol=1e-6)


def test_arrays_are_read_only_and_shapes_checked():
    f = LocalFeatures("sift", np.zeros((3, 2)), np.zeros(3), np.zeros((3, 128)))
    with pytest.raises(ValueError):
        f.keypoints[0, 0] = 1
    with pytest.raises(ValueError, match=r"LocalFeatures.scores must have shape \(3\)"):
        LocalFeatures("sift", np.zeros((3, 2)), np.zeros(4), np.zeros((3, 128)))
    with pytest.raises(ValueError, match=r"descriptors must have shape \(3, D\)"):
        LocalFeatures("sift", np.zeros((3, 2)), np.zeros(3), np.zeros((2, 128)))
    assert len(Matches(np.zeros((0, 2)), np.zeros(0))) == 0
    with pytest.raises(ValueError, match=r"Image 'a.png': pixels must be \(H, W, 3\) uint8"):
        Image("a.png", np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match="fix the intrinsics"):
        Image("a.png", np.zeros((4, 5, 3), np.uint8), Camera("SIMPLE_PINHOLE", 4, 4, [3, 2, 2]))
    assert LabelMap(np.full((2, 3), 255)).labels.dtype == np.uint8
    assert PoseEstimate(Pose.identity(), [1, 0, 1]).num_inliers == 2


def test_correspondences_concatenate_reindexes():
    a = Correspondences2D3D(np.zeros((2, 2)), np.zeros((2, 3)), [1, 2], [0, 0], [0, 1], ("sift",), ("db/1", "db/2"))
    b = Correspondences2D3D(np.ones((1, 2)), np.ones((1, 3)), [3], [0], [0], ("r2d2",), ("db/2",))
    c = Correspondences2D3D.concatenate([a, b])
    assert c.kinds == ("sift", "r2d2") and c.db_names == ("db/1", "db/2")
    assert c.kind_ids.tolist() == [0, 0, 1] and c.db_ids.tolist() == [0, 1, 1]
    assert c.subset(c.weights > 1.5).weights.tolist() == [2, 3]
    with pytest.raises(ValueError, match="weights must be finite and >= 0"):
        Correspondences2D3D(np.zeros((1, 2)), np.zeros((1, 3)), [-1], [0], [0], ("sift",), ("x",))
