"""2D-3D by depth lookup: any keypoint of a database image gets its 3D point from that image's depth map."""
from __future__ import annotations

import numpy as np

from .types import Camera, Pose


def sample_depth(depth: np.ndarray, points2d: np.ndarray, tolerance: float = 0.03) -> np.ndarray:
    """Depth at sub-pixel positions (N, 2) (COLMAP convention), 0 where unknown.

    Bilinear where the four neighbours agree within `tolerance` (relative); at a discontinuity the
    nearest pixel's depth is used instead, so foreground and background depths are never mixed.
    """
    h, w = depth.shape
    uv = np.asarray(points2d, np.float64) - 0.5  # to array coordinates (pixel centres at integers)
    u0 = np.clip(np.floor(uv[:, 0]).astype(np.int64), 0, w - 2)
    v0 = np.clip(np.floor(uv[:, 1]).astype(np.int64), 0, h - 2)
    fu = np.clip(uv[:, 0] - u0, 0, 1)
    fv = np.clip(uv[:, 1] - v0, 0, 1)
    d = depth.astype(np.float64)
    q = np.stack([d[v0, u0], d[v0, u0 + 1], d[v0 + 1, u0], d[v0 + 1, u0 + 1]], 1)
    bil = q[:, 0] * (1 - fu) * (1 - fv) + q[:, 1] * fu * (1 - fv) + q[:, 2] * (1 - fu) * fv + q[:, 3] * fu * fv
    smooth = (q.min(1) > 0) & (q.max(1) <= q.min(1) * (1 + tolerance))
    un = np.clip(np.rint(uv[:, 0]).astype(np.int64), 0, w - 1)
    vn = np.clip(np.rint(uv[:, 1]).astype(np.int64), 0, h - 1)
    out = np.where(smooth, bil, d[vn, un])
    inside = (uv[:, 0] >= -0.5) & (uv[:, 1] >= -0.5) & (uv[:, 0] <= w - 0.5) & (uv[:, 1] <= h - 0.5)
    return np.where(inside & np.isfinite(out), out, 0.0)


def backproject(points2d: np.ndarray, z: np.ndarray, camera: Camera, cam_from_world: Pose) -> np.ndarray:
    """World points (N, 3) of pixels (N, 2) at z-depths (N,)."""
    xy = camera.pixel_rays(points2d)
    cam = np.concatenate([xy, np.ones((len(xy), 1))], 1) * np.asarray(z, np.float64)[:, None]
    return cam_from_world.inverse().transform(cam)


def lift(points2d: np.ndarray, depth: np.ndarray, camera: Camera, cam_from_world: Pose, tolerance: float = 0.03):
    """(points3d (N, 3), valid (N,)) for keypoints of a database image; invalid where depth is unknown."""
    if depth.shape != (camera.height, camera.width):
        raise ValueError(f"depth map is {depth.shape[::-1]} but the camera is {camera.width}x{camera.height}")
    z = sample_depth(depth, points2d, tolerance)
    valid = z > 0
    out = np.zeros((len(z), 3))
    if valid.any():
        out[valid] = backproject(np.asarray(points2d)[valid], z[valid], camera, cam_from_world)
    return out, valid
