"""2D-3D by depth lookup: any keypoint of a database image gets its 3D point from that image's depth map."""
from __future__ import annotations

import numpy as np

from semloc.core.types import Camera, Pose


def sample_depth(depth: np.ndarray, points2d: np.ndarray, tolerance: float = 0.1) -> np.ndarray:
    """Depth at sub-pixel positions (N, 2) (COLMAP convention), 0 where unknown.

    Inverse depth is interpolated bilinearly (exact on planes) over those of the four neighbours that lie
    on the nearest pixel's surface (inverse depth within `tolerance`, relative); neighbours across a
    discontinuity are left out, so foreground and background are never mixed. Unknown nearest depth = 0.
    """
    h, w = depth.shape
    uv = np.asarray(points2d, np.float64) - 0.5  # to array coordinates (pixel centres at integers)
    u0 = np.clip(np.floor(uv[:, 0]).astype(np.int64), 0, w - 2)
    v0 = np.clip(np.floor(uv[:, 1]).astype(np.int64), 0, h - 2)
    fu = np.clip(uv[:, 0] - u0, 0, 1)
    fv = np.clip(uv[:, 1] - v0, 0, 1)
    d = depth.astype(np.float64)
    q = np.stack([d[v0, u0], d[v0, u0 + 1], d[v0 + 1, u0], d[v0 + 1, u0 + 1]], 1)
    wts = np.stack([(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv], 1)
    with np.errstate(divide="ignore"):
        inv = np.where(q > 0, 1.0 / q, 0.0)
    nearest = np.argmax(wts, 1)
    ref = inv[np.arange(len(inv)), nearest]
    keep = (q > 0) & (np.abs(inv - ref[:, None]) <= tolerance * ref[:, None])
    wsum = np.sum(wts * keep, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = wsum / np.sum(wts * keep * inv, 1)
    inside = (uv[:, 0] >= -0.5) & (uv[:, 1] >= -0.5) & (uv[:, 0] <= w - 0.5) & (uv[:, 1] <= h - 0.5)
    return np.where(inside & (ref > 0) & np.isfinite(out), out, 0.0)


def backproject(points2d: np.ndarray, z: np.ndarray, camera: Camera, cam_from_world: Pose) -> np.ndarray:
    """World points (N, 3) of pixels (N, 2) at z-depths (N,)."""
    xy = camera.pixel_rays(points2d)
    cam = np.concatenate([xy, np.ones((len(xy), 1))], 1) * np.asarray(z, np.float64)[:, None]
    return cam_from_world.inverse().transform(cam)


def lift(points2d: np.ndarray, depth: np.ndarray, camera: Camera, cam_from_world: Pose, tolerance: float = 0.1):
    """(points3d (N, 3), valid (N,)) for keypoints of a database image; invalid where depth is unknown."""
    if depth.shape != (camera.height, camera.width):
        raise ValueError(f"depth map is {depth.shape[::-1]} but the camera is {camera.width}x{camera.height}")
    z = sample_depth(depth, points2d, tolerance)
    valid = z > 0
    out = np.zeros((len(z), 3))
    if valid.any():
        out[valid] = backproject(np.asarray(points2d)[valid], z[valid], camera, cam_from_world)
    return out, valid


def snap(points2d: np.ndarray, obs2d: np.ndarray, obs_xyz: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(points3d (N, 3), found (N,)): each keypoint takes the 3D point of the nearest observation (obs2d,
    pixels, with its triangulated obs_xyz) within `radius` pixels (ties: the first); found is False where
    none is that close. localize.lift=sfm_then_depth uses it before the depth lookup."""
    p = np.asarray(points2d, np.float64).reshape(-1, 2)
    out, found = np.zeros((len(p), 3)), np.zeros(len(p), bool)
    if not len(p) or not len(obs2d):
        return out, found
    o = np.asarray(obs2d, np.float64)
    for s in range(0, len(p), 1024):                       # (1024, M) distances at a time
        d2 = ((p[s : s + 1024, None, :] - o[None]) ** 2).sum(-1)
        j = np.argmin(d2, 1)
        ok = d2[np.arange(len(j)), j] <= radius * radius
        found[s : s + 1024] = ok
        out[s : s + 1024][ok] = obs_xyz[j[ok]]
    return out, found
