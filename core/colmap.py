"""The one adapter between semloc and pycolmap. Nothing else imports pycolmap: its API changes between
releases (Rigid3d quaternions are x y z w, poses moved onto frames in 3.12), and this module absorbs that.
"""
from __future__ import annotations

import numpy as np

from .types import Camera, Pose


def _pycolmap():
    import pycolmap

    return pycolmap


def to_pycolmap_camera(camera: Camera):
    return _pycolmap().Camera(model=camera.model, width=camera.width, height=camera.height, params=camera.params.tolist())


def pose_from_rigid3d(rigid) -> Pose:
    """semloc Pose of a pycolmap Rigid3d (whose quaternion is stored x y z w)."""
    return Pose.from_Rt(np.asarray(rigid.rotation.matrix()), np.asarray(rigid.translation).reshape(3))


def estimate_absolute_pose(
    points2d: np.ndarray,
    points3d: np.ndarray,
    camera: Camera,
    max_error: float,
    max_num_trials: int,
    min_num_trials: int,
    confidence: float,
    seed: int,
) -> tuple[Pose, np.ndarray, int] | None:
    """pycolmap's LO-RANSAC P3P + refinement: (cam_from_world, inlier mask, trials) or None."""
    pycolmap = _pycolmap()
    opts = pycolmap.AbsolutePoseEstimationOptions()
    opts.ransac.max_error = float(max_error)
    opts.ransac.max_num_trials = int(max_num_trials)
    opts.ransac.min_num_trials = int(min_num_trials)
    opts.ransac.confidence = float(confidence)
    opts.ransac.random_seed = int(seed)
    opts.ransac.num_threads = 1  # deterministic under a seed
    res = pycolmap.estimate_and_refine_absolute_pose(
        np.ascontiguousarray(points2d, dtype=np.float64),
        np.ascontiguousarray(points3d, dtype=np.float64),
        to_pycolmap_camera(camera),
        opts,
    )
    if res is None:
        return None
    mask = np.asarray(res["inlier_mask"], dtype=bool).reshape(-1)
    return pose_from_rigid3d(res["cam_from_world"]), mask, int(res.get("num_trials", 0) or 0)


def read_reconstruction(path) -> dict[str, tuple[Camera, Pose]]:
    """Cameras and cam_from_world of every registered image of a model folder, as pycolmap reads it.

    Used to check that semloc's own model writer (core.colmap_model) produces what COLMAP reads.
    """
    pycolmap = _pycolmap()
    rec = pycolmap.Reconstruction(str(path))
    out = {}
    for _, im in rec.images.items():
        rigid = im.cam_from_world() if callable(im.cam_from_world) else im.cam_from_world  # method since 3.12
        cam = rec.cameras[im.camera_id]
        out[im.name] = (Camera(cam.model.name, cam.width, cam.height, np.asarray(cam.params)), pose_from_rigid3d(rigid))
    return out
