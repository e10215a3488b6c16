"""The compiled inner loop of the weighted RANSAC: Lambda Twist P3P against the ground truth and against
PoseLib's P3P, and the compiled solver against the numpy loop that calls PoseLib (same samples, same pose)."""
from __future__ import annotations

import numpy as np
import pytest

import semloc
from semloc.core.types import Camera, Pose
from semloc.plugins.solvers import kernels

CAM = Camera("SIMPLE_PINHOLE", 640, 480, [500, 320, 240])


def _triplet(rng):
    """Three world points 2-30 m in front of a random camera, their unit bearings, the true (R, t)."""
    pose = Pose(rng.normal(size=4), rng.normal(size=3) * 3)
    cam = np.stack([rng.uniform(-6, 6, 3), rng.uniform(-4, 4, 3), rng.uniform(2, 30, 3)], 1)
    y = cam / np.linalg.norm(cam, axis=1, keepdims=True)
    return y, pose.inverse().transform(cam), pose.R, pose.tvec


def _solve(y, x):
    Rs, ts = np.empty((4, 3, 3)), np.empty((4, 3))
    k = kernels.p3p(np.ascontiguousarray(y), np.ascontiguousarray(x), Rs, ts)
    return Rs[:k], ts[:k]


def test_p3p_finds_the_true_pose_and_only_poses_that_fit_the_three_points():
    rng = np.random.default_rng(0)
    for _ in range(500):
        y, x, R, t = _triplet(rng)
        Rs, ts = _solve(y, x)
        assert 1 <= len(Rs) <= 4
        err = [max(np.abs(Ri - R).max(), np.abs(ti - t).max() / max(1.0, np.linalg.norm(t))) for Ri, ti in zip(Rs, ts)]
        assert min(err) < 1e-8, min(err)
        for Ri, ti in zip(Rs, ts):                 # every solution: a rotation, the points in front, on their rays
            assert np.abs(Ri @ Ri.T - np.eye(3)).max() < 1e-9 and np.linalg.det(Ri) > 0
            c = x @ Ri.T + ti
            assert (c[:, 2] > 0).all()
            assert np.abs(c / np.linalg.norm(c, axis=1, keepdims=True) - y).max() < 1e-8


def test_p3p_gives_the_solutions_poselib_gives():
    """Independent reference: PoseLib's P3P on the same 500 triplets; each of its solutions is one of ours
    and ours are no more (both return the geometrically valid roots)."""
    import poselib

    rng = np.random.default_rng(1)
    same = 0
    for _ in range(500):
        y, x, _, _ = _triplet(rng)
        Rs, ts = _solve(y, x)
        theirs = poselib.p3p(list(y), list(x))
        found = all(any(np.abs(Ri - p.R).max() < 1e-7 and np.abs(ti - p.t).max() < 1e-6 * max(1, np.abs(p.t).max())
                        for Ri, ti in zip(Rs, ts)) for p in theirs)
        same += found and len(theirs) == len(Rs)
    assert same == 500, same


def test_p3p_refuses_collinear_and_coincident_points():
    y = np.array([[0, 0, 1.0], [0.1, 0, 1], [0.2, 0, 1]])
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    assert len(_solve(y, np.array([[0, 0, 5.0], [1, 0, 5], [2, 0, 5]]))[0]) == 0        # collinear
    assert len(_solve(y, np.array([[0, 0, 5.0], [0, 0, 5], [2, 0, 5]]))[0]) == 0        # two at one place


@pytest.mark.parametrize("outliers,options", [(0.5, {"preemptive": 100}), (0.9, {"preemptive": 100}), (0.7, {"score": "weighted"}),
                                              (0.7, {"bounds": True, "preemptive": 100}), (0.9, {})],
                         ids=["50%-preemptive", "90%-preemptive", "70%-weighted-full", "70%-depth-bounds-preemptive",
                              "90%-full"])
@pytest.mark.slow
def test_the_compiled_solver_is_the_numpy_solver(scene, outliers, options):
    """Same seed, same samples: the compiled loop and the numpy loop calling PoseLib's P3P pick the same
    hypothesis on each of 10 scenes (inlier masks equal, poses within 1e-6), with weights on the inliers,
    and with depth bounds (each point's true depth / 2 .. x 2, a third of them shifted to exclude it: both
    loops, preemptive subset included, must reject the same matches)."""
    options = dict(options)
    bounded = options.pop("bounds", False)
    for seed in range(10):
        px, world, pose, good = scene(CAM, 1000, outliers, seed, pose_jitter=0.05)
        w = np.where(good, 3.0, 1.0) if options.get("score") == "weighted" else None
        extra = {}
        if bounded:
            z = world @ pose.R[2] + pose.tvec[2]
            lo, hi = z / 2, z * 2
            lo[::3], hi[::3] = z[::3] * 1.5, z[::3] * 3
            extra["depth_range"] = np.c_[lo, hi]
        est = {k: semloc.create("solver", "weighted_ransac", seed=seed, kernel=k, **options).solve(px, world, CAM, w, **extra)
               for k in ("compiled", "python")}
        if bounded:
            assert not est["compiled"].inlier_mask[::3].any()
        a, b = est["compiled"], est["python"]
        assert a is not None and b is not None
        assert a.num_iterations == b.num_iterations and np.array_equal(a.inlier_mask, b.inlier_mask), seed
        dpos, drot = a.cam_from_world.errors_to(b.cam_from_world)
        assert dpos < 1e-6 and drot < 1e-5, (seed, dpos, drot)
        assert a.cam_from_world.errors_to(pose)[0] < 0.25        # and the right pose (the benchmark's finest threshold)


def test_count_inliers_counts_what_inliers_counts():
    """count_inliers (branch-free, points by coordinate) against `inliers` (the kernel the full scoring
    uses) and the numpy scoring: points behind the camera, at depth 0, outside their depth bounds and at
    the threshold itself are counted alike."""
    from semloc.plugins.solvers.weighted_ransac import _score

    rng = np.random.default_rng(3)
    n = 997                                               # not a multiple of any vector width
    X = rng.normal(size=(n, 3)) * 4 + [0, 0, 6]           # some behind the camera (z < 0)
    X[:5, 2] = 0.0                                        # at depth 0 for the identity pose
    xy = X[:, :2] / np.where(X[:, 2:] == 0, 1, X[:, 2:]) + rng.normal(scale=0.02, size=(n, 2))
    f, thr2 = np.array([500.0, 480.0]), 144.0
    j = 5 + int(np.argmax(X[5:, 2] > 1))                  # a point in front, 12 px off: at the threshold itself
    xy[j] = X[j, :2] / X[j, 2] + [12.0 / 500.0, 0.0]
    zlo, zhi = np.full(n, 1e-9), np.full(n, np.inf)
    zhi[::7] = 3.0                                        # depth bounds exclude some more
    Xt, xyt = np.ascontiguousarray(X.T), np.ascontiguousarray(xy.T)
    sw, group, acc, mask = np.ones(n), np.zeros(n, np.int64), np.empty(1), np.empty(n, np.bool_)
    poses = [(np.eye(3), np.zeros(3))]
    for _ in range(20):
        R = Pose(np.array([1.0, 0, 0, 0]) + rng.normal(scale=0.02, size=4), np.zeros(3)).R
        poses.append((R, rng.normal(scale=0.05, size=3)))
    for R, t in poses:
        sup, _ = kernels.inliers(R, t, X, xy, f, thr2, zlo, zhi, sw, group, acc, mask)
        ref, _ = _score(R[None], t[None], X, xy, f, thr2, zlo, zhi)
        got = kernels.count_inliers(R, t, Xt, xyt, f, thr2, zlo, zhi)
        assert got == int(sup) == mask.sum() == ref[0].sum() > 0
        assert not mask[:5].any()                         # depth 0 (identity) or as the others: never counted


def test_batch_best_with_a_floor_keeps_the_winner_or_says_none_reached_it():
    """batch_best with floor = the run's best count returns the same candidate as without a floor when the
    batch's best reaches it, and support -1 when no candidate does."""
    from semloc.plugins.solvers.weighted_ransac import _sampling_segments

    rng = np.random.default_rng(5)
    n = 300
    X = rng.normal(size=(n, 3)) * 3 + [0, 0, 10]
    xy = X[:, :2] / X[:, 2:]
    xy[100:] = rng.uniform(-0.5, 0.5, (n - 100, 2))       # a third inliers of the identity pose
    bearings = np.concatenate([xy, np.ones((n, 1))], 1)
    bearings /= np.linalg.norm(bearings, axis=1, keepdims=True)
    perm, cdf, segs = _sampling_segments(np.full(n, 1 / n), np.zeros(n, np.int64), 1)
    f, zlo, zhi = np.array([500.0, 500.0]), np.full(n, 1e-9), np.full(n, np.inf)
    Xt, xyt = np.ascontiguousarray(X.T), np.ascontiguousarray(xy.T)
    common = (bearings, X, xy, f, 144.0, zlo, zhi, np.arange(5), False, np.ones(n), np.zeros(n, np.int64), 1)
    for trial in range(5):
        u = rng.random((32, 3))
        R0, t0 = np.empty((3, 3)), np.empty(3)
        k0, sup0, cost0 = kernels.batch_best(u, cdf, perm, *segs[0], *common, R0, t0, Xt, xyt, -1.0)
        assert k0 > 0 and sup0 > 3
        for floor, reached in ((sup0, True), (sup0 + 1, False)):
            R1, t1 = np.empty((3, 3)), np.empty(3)
            k1, sup1, cost1 = kernels.batch_best(u, cdf, perm, *segs[0], *common, R1, t1, Xt, xyt, float(floor))
            assert k1 == k0
            if reached:
                assert (sup1, cost1) == (sup0, cost0) and np.array_equal(R1, R0) and np.array_equal(t1, t0)
            else:
                assert sup1 == -1.0
