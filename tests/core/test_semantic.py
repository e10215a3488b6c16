"""Eq. (1)-(2) on hand-built points, statistics against brute force, and the semantic score's ranking."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core.geometry import look_at
from semloc.core.io.mapdir import SemanticPoints
from semloc.core.semantic import semantic_score, visibility_statistics, visible_from
from semloc.core.types import Camera, Pose


def point(xyz, d_min, d_max, view, theta_deg, label=2) -> SemanticPoints:
    """One point whose two cones (paper and mean) are the same: axis `view`, half-angle theta."""
    v = np.asarray(view, float) / np.linalg.norm(view)
    return SemanticPoints(np.array([xyz], float), np.array([label], np.uint8), np.array([d_min]), np.array([d_max]),
                          v[None], np.radians([theta_deg]), np.array([2]), v[None], np.radians([theta_deg]))


def test_visibility_test_is_eq_1_and_2():
    p = point([0, 10, 0], 5.0, 15.0, [0, 1, 0], 20)   # seen from the -y side, 5..15 m, within 20 deg
    for mode in ("paper", "mean_cone"):
        assert visible_from(p, [0, 0, 0], visibility=mode)[0]                       # 10 m, straight on
        assert not visible_from(p, [0, -6, 0], visibility=mode)[0]                  # 16 m > d_max
        assert not visible_from(p, [0, 6, 0], visibility=mode)[0]                   # 4 m < d_min
        assert not visible_from(p, [0, 20, 0], visibility=mode)[0]                  # behind: opposite direction
    off = 10 * np.array([np.sin(np.radians(25)), -np.cos(np.radians(25)), 0])
    assert not visible_from(p, np.array([0, 10, 0]) + off)[0]  # 25 deg off the cone axis
    assert visible_from(p, np.array([0, 10, 0]) + off, cone_margin=np.radians(6))[0]
    assert visible_from(p, [0, 6, 0], distance_margin=0.25)[0]


def _sight(X, angle_deg, dist):
    """Camera centre whose line of sight to X (camera -> point) is +y turned by angle_deg about +z."""
    a = np.radians(angle_deg)
    return np.asarray(X, float) - dist * np.array([-np.sin(a), np.cos(a), 0.0])


def _points_from(X, sights):
    cams = np.array([_sight(X, a, d) for a, d in sights])
    stats = visibility_statistics(np.array([X], float), np.zeros(len(cams), int), cams, np.radians(5))
    return SemanticPoints(np.array([X], float), np.array([2], np.uint8), *stats)


def test_paper_cone_of_a_point_seen_by_two_cameras():
    """Eq. (2) by hand: lines of sight at -30 and +30 deg about +y (8 m and 12 m away). The paper's v_m is
    +y (their bisector) and theta = 60 deg (the angle between them); the mean cone has the same axis but a
    half-angle of 30 deg."""
    X = [0.0, 10.0, 0.0]
    p = _points_from(X, [(-30, 8.0), (30, 12.0)])
    assert np.allclose(p.bisector[0], [0, 1, 0]) and np.isclose(np.degrees(p.spread[0]), 60)
    assert np.isclose(p.d_min[0], 8) and np.isclose(p.d_max[0], 12)
    at = lambda angle, dist=10.0: _sight(X, angle, dist)  # noqa: E731
    assert visible_from(p, at(50))[0] and visible_from(p, at(-59))[0]          # inside 60 deg of +y
    assert not visible_from(p, at(61))[0]                                       # outside
    assert not visible_from(p, at(0, 13.0))[0] and not visible_from(p, at(0, 7.0))[0]   # eq. (1)
    assert not visible_from(p, at(50), visibility="mean_cone")[0]               # the mean cone: 30 deg
    assert visible_from(p, at(25), visibility="mean_cone")[0]


def test_paper_cone_of_a_point_seen_by_three_cameras():
    """Lines of sight at -10, 20 and 40 deg: the extreme pair is (-10, 40), so v_m points at 15 deg and
    theta = 50 deg; the middle view does not move it. A query at 60 deg (45 from v_m) sees the point,
    one at -40 deg (55 from v_m) does not. The mean cone (axis at 16.8 deg, half-angle 26.8 deg) misses the
    60-deg query."""
    X = [1.0, 2.0, 3.0]
    p = _points_from(X, [(-10, 9.0), (20, 10.0), (40, 11.0)])
    a = np.radians(15)
    assert np.allclose(p.bisector[0], [-np.sin(a), np.cos(a), 0]) and np.isclose(np.degrees(p.spread[0]), 50)
    mean_dir = np.degrees(np.arctan2(-p.view[0, 0], p.view[0, 1]))
    assert np.isclose(mean_dir, 16.78, atol=0.01) and np.isclose(np.degrees(p.theta[0]), 26.78, atol=0.01)
    assert visible_from(p, _sight(X, 60, 10.0))[0]
    assert not visible_from(p, _sight(X, -40, 10.0))[0]
    assert not visible_from(p, _sight(X, 60, 10.0), visibility="mean_cone")[0]


def test_a_point_seen_once_has_no_paper_cone():
    """theta = 0 in the paper's form: a single line of sight is visible from nowhere (strict <), while
    the mean cone keeps the map's 5-degree floor."""
    X = [0.0, 10.0, 0.0]
    p = _points_from(X, [(0, 10.0)])
    assert p.spread[0] == 0 and not visible_from(p, _sight(X, 0, 10.0))[0]
    assert visible_from(p, _sight(X, 0, 10.0), distance_margin=0.1, visibility="mean_cone")[0]


def test_a_point_seen_from_opposite_directions_is_visible_from_both():
    """Lines of sight at 0 and 180 deg, 8 m and 12 m away (a wall seen from both sides): no bisector exists,
    theta is 180 deg, and a query at 10 m sees the point along either camera's own line of sight and from
    the side. Before, the axis was one line of sight and the other camera's own direction failed."""
    X = [0.0, 10.0, 0.0]
    p = _points_from(X, [(0, 8.0), (180, 12.0)])
    assert np.isclose(np.degrees(p.spread[0]), 180)
    for angle in (0, 180, 90, -90):
        assert visible_from(p, _sight(X, angle, 10.0))[0], angle
    assert not visible_from(p, _sight(X, 180, 13.0))[0]                        # eq. (1) still holds


def test_statistics_match_brute_force():
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(30, 3)) * 5
    cams = rng.normal(size=(8, 3)) * 20
    obs_pt = rng.integers(0, 30, 120)
    obs_cam = rng.integers(0, 8, 120)
    d_min, d_max, view, theta, n_obs, bisector, spread = visibility_statistics(xyz, obs_pt, cams[obs_cam], np.radians(1))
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
        pair = max(((a, b) for a in range(len(c)) for b in range(len(c))), key=lambda ab: -unit[ab[0]] @ unit[ab[1]])
        half = unit[pair[0]] + unit[pair[1]]
        assert np.isclose(spread[i], np.arccos(np.clip(unit[pair[0]] @ unit[pair[1]], -1, 1)))
        if len(c) > 1:
            assert np.allclose(bisector[i], half / np.linalg.norm(half))


def test_correct_pose_scores_higher_than_an_off_pose():
    """A wall of labelled points (building above, road below) seen by a camera; the query segmentation
    is what the true pose sees. A pose off by 1 m and 8 degrees agrees less."""
    cam = Camera("PINHOLE", 160, 120, [100, 100, 80, 60])
    gx, gz = np.meshgrid(np.linspace(-6, 6, 60), np.linspace(-3, 5, 40))
    xyz = np.stack([gx.ravel(), np.full(gx.size, 10.0), gz.ravel()], 1)
    labels = np.where(xyz[:, 2] > 1.0, 2, np.where(xyz[:, 0] > 2, 8, 0)).astype(np.uint8)
    n = len(xyz)
    axis, cone = np.tile([0, 1.0, 0], (n, 1)), np.full(n, np.radians(40))
    pts = SemanticPoints(xyz, labels, np.full(n, 5.0), np.full(n, 20.0), axis, cone, np.full(n, 3), axis, cone)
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
    R = look_at(np.array([0, 20.0, 0]), [0, 30, 0])
    behind = semantic_score(pts, Pose.from_Rt(R, -R @ [0, 20, 0]), cam, q)
    assert behind.score == 0


@pytest.mark.parametrize("margin", [0.0, 0.1])
def test_point_index_scores_equal_testing_every_point(margin):
    """A map of 40 blocks of points 200 m apart (d_max 5-60 m): the score from the index's candidates
    equals the score over every point, for cameras inside the map and outside it, and the candidates are
    a fraction of the map (the point of the index) that holds every point within reach."""
    from semloc.core.io.mapdir import SemanticPoints
    from semloc.core.semantic import PointIndex

    rng = np.random.default_rng(3)
    blocks = np.array([[200.0 * (i % 8), 200.0 * (i // 8), 0.0] for i in range(40)])
    xyz = (blocks[rng.integers(0, 40, 20000)] + rng.uniform(-30, 30, (20000, 3)) * [1, 1, 0.3])
    n = len(xyz)
    view = rng.normal(size=(n, 3))
    view /= np.linalg.norm(view, axis=1, keepdims=True)     # eq. (2): cones of half-angle 1.2 rad around it
    d_max = rng.uniform(5, 60, n)
    pts = SemanticPoints(xyz, rng.integers(0, 19, n).astype(np.uint8), d_max * 0.1, d_max, view,
                         np.full(n, 1.2), np.full(n, 3, np.uint16), view, np.full(n, 2.4))
    cam = Camera("SIMPLE_PINHOLE", 64, 48, [50, 32, 24])
    labels = rng.integers(0, 19, (48, 64)).astype(np.uint8)
    index = PointIndex(pts)
    for k in range(12):
        c = blocks[k * 3] + rng.uniform(-20, 20, 3) if k < 10 else np.array([5000.0, 0.0, 0.0])
        R = look_at(c, blocks[k * 3] + rng.uniform(-5, 5, 3) if k < 10 else np.zeros(3))
        pose = Pose.from_Rt(R, -R @ c)
        cand = index.candidates(c, margin)
        assert cand is not None and len(cand) < n / 5
        reach = np.nonzero(np.linalg.norm(xyz - c, axis=1) < d_max * (1 + margin))[0]
        assert np.isin(reach, cand).all()
        want = semantic_score(pts, pose, cam, labels, margin)
        assert semantic_score(pts.subset(cand), pose, cam, labels, margin) == want
        if k < 10:
            assert want.projected > 0          # the cameras see points: the equality is not 0 == 0
