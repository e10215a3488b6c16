"""map.lift_fill=neighbours: the lift-only fill of a filtered depth map's holes, on a scene whose depth is
known in closed form (a wall at z = 10 and a square at z = 5 in front of it, seen by two cameras 1 m apart).
The reference is that ray-cast truth, not the code's own output."""
from __future__ import annotations

import numpy as np

from semloc.core.types import Camera, Pose
from semloc.plugins.mapping.mvs import patchmatch as P
from semloc.plugins.mapping.mvs.builder import fill_neighbours, lift_fill_depth

W, H, F = 96, 64, 100.0
CAM = Camera("SIMPLE_PINHOLE", W, H, [F, W / 2, H / 2])
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
REF = Pose.from_Rt(np.eye(3), np.zeros(3))                    # centre (0, 0, 0), looking along +z
NEIGH = Pose.from_Rt(np.eye(3), np.array([-1.0, 0.0, 0.0]))   # centre (1, 0, 0)
SQUARE = 0.4                                                   # the square: |x|, |y| <= 0.4 at z = 5


def ray_cast(center_x: float) -> np.ndarray:
    """True z-depth of every pixel of a camera at (center_x, 0, 0) with the identity rotation."""
    v, u = np.mgrid[0:H, 0:W]
    x, y = (u + 0.5 - W / 2) / F, (v + 0.5 - H / 2) / F      # ray (x, y, 1) from the centre
    hit = (np.abs(center_x + 5 * x) <= SQUARE) & (np.abs(5 * y) <= SQUARE)
    return np.where(hit, 5.0, 10.0).astype(np.float32)


def test_holes_take_agreeing_raw_depth_then_the_neighbours_nearest_surface():
    truth, truth_n = ray_cast(0.0), ray_cast(1.0)
    hole = np.zeros((H, W), bool)
    hole[12:52, 30:80] = True                                 # the square's image (x 38-58, y 24-40) and wall around it
    filtered = np.where(hole, 0, truth).astype(np.float32)
    raw = truth.copy()
    raw[:, 55:] *= 1.3                                        # right of column 55 the raw depth is wrong by 30 %
    raw_n = (truth_n, K, NEIGH.R, NEIGH.tvec)

    # step 1 alone (no neighbour filtered maps): raw depth where the neighbour's raw agrees, nothing else
    only_raw = lift_fill_depth(filtered, (raw, K, REF.R, REF.tvec), [raw_n], CAM, REF, [], 0.01, 1)
    assert np.array_equal(only_raw[~hole], truth[~hole])      # the filtered depth is never changed
    agree = P.consistent_views(raw, K, REF.R, REF.tvec, [raw_n], 0.01) >= 1
    assert np.array_equal(only_raw[hole], np.where(agree, raw, 0)[hole])
    assert np.all(only_raw[hole & (raw != truth)] == 0)       # no wrong raw depth gets in
    assert (only_raw[hole] > 0).mean() > 0.3
    # the paper's N: with min_views=2 one neighbour can never agree enough
    strict = lift_fill_depth(filtered, (raw, K, REF.R, REF.tvec), [raw_n], CAM, REF, [], 0.01, 2)
    assert np.all(strict[hole] == 0)

    # step 2: the rest from the neighbour's filtered map, lifted and projected, nearest surface first
    out = lift_fill_depth(filtered, (raw, K, REF.R, REF.tvec), [raw_n], CAM, REF, [(truth_n, CAM, NEIGH)], 0.01, 1)
    assert np.array_equal(out[~hole], truth[~hole])
    # what the neighbour sees of each reference pixel's true surface point (ray-cast visibility)
    v, u = np.mgrid[0:H, 0:W]
    u_n = np.floor(u + 0.5 - F / truth).astype(int)           # the neighbour 1 m to the right: shift f / z
    seen = (u_n >= 0) & (truth_n[v, np.clip(u_n, 0, W - 1)] == truth)
    got = hole & (out > 0)
    assert np.array_equal(got, hole & seen)                   # filled exactly where the neighbour sees the surface
    assert np.array_equal(out[got], truth[got])               # with its depth: the square, never the wall behind it
    assert (hole & ~seen).sum() > 100                         # (the wall the square hides from the neighbour)


def test_fill_neighbours_are_the_nearest_cameras_facing_the_same_way():
    centers = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0.5, 0, 0], [3, 0, 0]], float)
    axes = np.array([[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, -1], [0.6, 0, 0.8]], float)
    # camera 3 is nearest but looks the other way; camera 4's axis is 37 degrees off (cos 0.8 > 0.5): kept
    assert fill_neighbours(centers, axes, 0, 3) == [1, 2, 4]
    assert fill_neighbours(centers, axes, 0, 1) == [1]
