"""Eq. (1)-(2) on hand-built points, statistics against brute force, and the semantic score's ranking."""
from __future__ import annotations

import numpy as np

from semloc.core.geometry import look_at
from semloc.core.mapdir import SemanticPoints
from semloc.core.semantic import semantic_score, visibility_statistics, visible_from
from semloc.core.types import Camera, Pose


def point(xyz, d_min, d_max, view, theta_deg, label=2) -> SemanticPoints:
    v = np.asarray(view, float) / np.linalg.norm(view)
    return SemanticPoints(np.array([xyz], float), np.array([label], np.uint8), np.array([d_min]), np.array([d_max]),
                          v[None], np.radians([theta_deg]), np.array([2]))


def test_visibility_test_is_eq_1_and_2():
    p = point([0, 10, 0], 5.0, 15.0, [0, 1, 0], 20)   # seen from the -y side, 5..15 m, within 20 deg
    assert visible_from(p, [0, 0, 0])[0]                       # 10 m, straight on
    assert not visible_from(p, [0, -6, 0])[0]                  # 16 m > d_max
    assert not visible_from(p, [0, 6, 0])[0]                   # 4 m < d_min
    assert not visible_from(p, [0, 20, 0])[0]                  # behind: opposite direction
    off = 10 * np.array([np.sin(np.radians(25)), -np.cos(np.radians(25)), 0])
    assert not visible_from(p, np.array([0, 10, 0]) + off)[0]  # 25 deg off the cone axis
    assert visible_from(p, np.array([0, 10, 0]) + off, cone_margin=np.radians(6))[0]
    assert visible_from(p, [0, 6, 0], distance_margin=0.25)[0]


def test_statistics_match_brute_force():
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(30, 3)) * 5
    cams = rng.normal(size=(8, 3)) * 20
    obs_pt = rng.integers(0, 30, 120)
    obs_cam = rng.integers(0, 8, 120)
    d_min, d_max, view, theta, n_obs = visibility_statistics(xyz, obs_pt, cams[obs_cam], np.radians(1))
    for i in np.unique(obs_pt):
        c = cams[obs_cam[obs_pt == i]]
        dirs = xyz[i] - c
        dist = np.linalg.norm(dirs, axis=1)
        unit = dirs / dist[:, None]
        mean = unit.sum(0) / np.linalg.norm(unit.sum(0))
        assert np.isclose(d_min[i], dist.min()) and np.isclose(d_max[i], dist.max())
        assert np.allclose(view[i], mean)
        assert np.isclose(theta[i], max(np.radians(1), np.arccos(np.clip(unit @ mean, -1, 1)).max()))
        assert n_obs[i] == len(c)


def test_correct_pose_scores_higher_than_an_off_pose():
    """A wall of labelled points (building above, road below) seen by a camera; the query segmentation
    is what the true pose sees. A pose off by 1 m and 8 degrees agrees less."""
    cam = Camera("PINHOLE", 160, 120, [100, 100, 80, 60])
    gx, gz = np.meshgrid(np.linspace(-6, 6, 60), np.linspace(-3, 5, 40))
    xyz = np.stack([gx.ravel(), np.full(gx.size, 10.0), gz.ravel()], 1)
    labels = np.where(xyz[:, 2] > 1.0, 2, np.where(xyz[:, 0] > 2, 8, 0)).astype(np.uint8)
    n = len(xyz)
    pts = SemanticPoints(xyz, labels, np.full(n, 5.0), np.full(n, 20.0), np.tile([0, 1.0, 0], (n, 1)),
                         np.full(n, np.radians(40)), np.full(n, 3))
    center = np.zeros(3)
    R = look_at(center, [0, 10, 0])
    true = Pose.from_Rt(R, -R @ center)
    # the query's label map: render the labels with the true pose
    uv = cam.project(true.transform(xyz))
    q = np.full((120, 160), 255, np.uint8)
    cols, rows = np.floor(uv).astype(int).T
    inside = (cols >= 0) & (rows >= 0) & (cols < 160) & (rows < 120)
    q[rows[inside], cols[inside]] = labels[inside]
    good = semantic_score(pts, true, cam, q)
    c2 = np.array([1.0, 0.0, 0.3])
    R2 = look_at(c2, c2 + [np.sin(np.radians(8)), 1, 0])
    bad = semantic_score(pts, Pose.from_Rt(R2, -R2 @ c2), cam, q)
    assert good.score > 0 and good.ratio == 1.0
    assert bad.score < 0.8 * good.score, (good, bad)
    behind = semantic_score(pts, Pose.from_Rt(look_at(np.array([0, 20.0, 0]), [0, 30, 0]), -look_at(np.array([0, 20.0, 0]), [0, 30, 0]) @ [0, 20, 0]), cam, q)
    assert behind.score == 0
