"""Weighted RANSAC PnP: recovery, the value of weights at 90% outliers, determinism, degeneracy."""
from __future__ import annotations

import numpy as np
import pytest

import semloc
from semloc.core.types import Camera

CAM = Camera("SIMPLE_PINHOLE", 640, 480, [500, 320, 240])


@pytest.mark.parametrize("options", [{}, {"preemptive": 0, "refinement_accept": "msac"}], ids=["default", "full"])
def test_recovers_pose_within_1cm_and_0_1deg(scene, options):
    px, world, pose, good = scene(CAM, 1000, 0.5, pose_jitter=0.05)
    est = semloc.create("solver", "weighted_ransac", seed=0, **options).solve(px, world, CAM)
    dpos, drot = est.cam_from_world.errors_to(pose)
    assert dpos < 0.01 and drot < 0.1 and est.solver == "weighted_ransac"
    assert (est.inlier_mask == good).mean() > 0.98


@pytest.mark.slow
def test_weights_beat_uniform_sampling_at_90_percent_outliers(scene):
    """Same iteration budget (64 samples); inliers carry 5x the weight of outliers."""
    ok = {"weighted": 0, "uniform": 0}
    for seed in range(12):
        px, world, pose, good = scene(CAM, 500, 0.9, seed, pose_jitter=0.05)
        solver = semloc.create("solver", "weighted_ransac", seed=seed, min_iterations=64, max_iterations=64, batch=32)
        for mode, w in (("weighted", np.where(good, 5.0, 1.0)), ("uniform", None)):
            est = solver.solve(px, world, CAM, w)
            if est is not None and est.cam_from_world.errors_to(pose)[0] < 0.05:
                ok[mode] += 1
    assert ok["weighted"] >= 11 and ok["weighted"] >= ok["uniform"] + 5, ok


def test_same_seed_same_pose_other_seed_runs(scene):
    px, world, _, _ = scene(CAM, 400, 0.6, seed=3, pose_jitter=0.05)
    a = semloc.create("solver", "weighted_ransac", seed=5).solve(px, world, CAM)
    b = semloc.create("solver", "weighted_ransac", seed=5).solve(px, world, CAM)
    assert np.array_equal(a.cam_from_world.qvec, b.cam_from_world.qvec) and np.array_equal(a.inlier_mask, b.inlier_mask)


def test_degenerate_and_bad_input(scene):
    solver = semloc.create("solver", "weighted_ransac")
    t = np.linspace(0, 1, 30)
    line = np.stack([t, 2 * t, 10 + t], 1)  # collinear world points
    px = CAM.project(line) + 0.1
    assert solver.solve(px, line, CAM) is None
    assert solver.solve(np.zeros((3, 2)), np.zeros((3, 3)), CAM) is None
    with pytest.raises(ValueError, match="finite and >= 0"):
        solver.solve(px, line, CAM, -np.ones(30))
    p2, X, pose, _ = scene(CAM, 100, 0.0, pose_jitter=0.05)
    assert solver.solve(p2, X, CAM, np.zeros(100)) is not None  # all-zero weights fall back to uniform


def test_refinement_accept_rules_on_a_refinement_that_reaches_the_true_pose(scene, monkeypatch):
    """The final refinement is replaced by one that returns the true pose. Matches just outside the
    threshold under the true pose (12.1-12.6 px off, 15 %) fall inside it for the RANSAC winner, a little off
    the true pose (2 px noise on the inliers), so the true pose has less support than the winner:
    refinement_accept=support keeps the winner; msac (PoseLib's rule: the refined pose when its MSAC cost
    is not higher) takes the true pose, whose inliers fit better (the same with 10-25 % such matches)."""
    import poselib

    rng = np.random.default_rng(4)
    _, world, pose, _ = scene(CAM, 300, 0.0, seed=4, pose_jitter=0.05)
    px = CAM.project(pose.transform(world)) + rng.normal(scale=2.0, size=(300, 2))
    edge = rng.random(300) < 0.15
    ang = rng.uniform(0, 2 * np.pi, edge.sum())
    px[edge] = CAM.project(pose.transform(world[edge])) + rng.uniform(12.1, 12.6, edge.sum())[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)

    def to_true_pose(*args, **kwargs):
        p = poselib.CameraPose()
        p.q, p.t = pose.qvec, pose.tvec
        return p, {}

    monkeypatch.setattr(poselib, "refine_absolute_pose", to_true_pose)
    est = {rule: semloc.create("solver", "weighted_ransac", seed=0, refinement_accept=rule).solve(px, world, CAM)
           for rule in ("support", "msac")}
    assert est["msac"].cam_from_world.errors_to(pose)[0] < 1e-9
    assert est["support"].cam_from_world.errors_to(pose)[0] > 1e-3          # the winner, kept
    assert est["support"].num_inliers > est["msac"].num_inliers              # ... for its support


def _far_camera_trap(seed=0):
    """30 right matches of the identity pose (points 8-15 m ahead) and 80 wrong ones whose query pixels
    crowd around one pixel: a camera about 2 km back sees the whole scene in those few pixels, so it
    explains the 80 better than the true pose explains the 30 (the wrong night poses of docs/features.md)."""
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-6, 6, 110), rng.uniform(-4, 4, 110), rng.uniform(8, 15, 110)]
    px = np.r_[X[:30, :2] / X[:30, 2:] * 500 + [320, 240] + rng.normal(0, 0.5, (30, 2)),
               np.array([200.0, 150.0]) + rng.normal(0, 2.0, (80, 2))]
    return px, X


@pytest.mark.parametrize("kernel", ["compiled", "python"])
def test_depth_bounds_reject_the_far_camera_that_explains_crowded_matches(kernel):
    px, X = _far_camera_trap()
    solver = semloc.create("solver", "weighted_ransac", seed=0, kernel=kernel)
    far = solver.solve(px, X, CAM)
    assert np.linalg.norm(far.cam_from_world.center) > 500 and far.inlier_mask[30:].sum() > 60   # the trap works
    z = X[:, 2]                    # the depth each point was seen at (here: by the true camera itself)
    est = solver.solve(px, X, CAM, depth_range=np.c_[z / 4, z * 4])
    assert np.linalg.norm(est.cam_from_world.center) < 0.1
    assert est.inlier_mask[:30].all() and not est.inlier_mask[30:].any()


def test_depth_bounds_exclude_exactly_the_matches_outside_them(scene):
    px, world, pose, good = scene(CAM, 300, 0.0, seed=4, pose_jitter=0.05)
    z = world @ pose.R[2] + pose.tvec[2]
    lo, hi = z / 2, z * 2
    out = np.arange(len(z)) % 3 == 0
    lo[out], hi[out] = z[out] * 1.5, z[out] * 3      # these points' true depth is below their bounds
    est = semloc.create("solver", "weighted_ransac", seed=0).solve(px, world, CAM, depth_range=np.c_[lo, hi])
    assert est.cam_from_world.errors_to(pose)[0] < 0.01
    assert np.array_equal(est.inlier_mask, ~out)
    with pytest.raises(ValueError, match="depth_range"):
        semloc.create("solver", "weighted_ransac").solve(px, world, CAM, depth_range=np.c_[lo, hi][:10])


def test_a_winner_whose_inliers_hold_no_sampling_weight_is_returned(scene):
    """Only three matches can be drawn and their bounds exclude their own depth, so the pose they give
    (the true one: no outliers here) has 297 inliers of zero sampling weight. The adaptive stop divided
    by log(1 - 0) = 0 and raised an OverflowError (a snow query with localize.max_scale_change and LO,
    docs/features.md); now it samples on to max_iterations and returns the pose."""
    px, world, pose, _ = scene(CAM, 300, 0.0, seed=2, pose_jitter=0.05)
    z = world @ pose.R[2] + pose.tvec[2]
    lo, hi = z / 2, z * 2
    lo[:3], hi[:3] = z[:3] * 2, z[:3] * 3
    w = np.zeros(len(z))
    w[:3] = 1.0
    est = semloc.create("solver", "weighted_ransac", seed=0, max_iterations=200).solve(
        px, world, CAM, w, depth_range=np.c_[lo, hi])
    assert est.cam_from_world.errors_to(pose)[0] < 0.01 and est.num_iterations >= 200
    assert not est.inlier_mask[:3].any() and est.inlier_mask[3:].all()


def test_iterations_needed_by_hand():
    """log(1 - p) / log(1 - m^3): m = 0.5, p = 0.99 gives ln 0.01 / ln 0.875 = 34.5 -> 35 samples; all the
    mass -> 0; masses whose cube rounds 1 - m^3 to 1 (below about 4e-6, which crashed) or is 0 -> the cap."""
    from semloc.plugins.solvers.weighted_ransac import iterations_needed

    assert iterations_needed(0.5, 0.99, 10_000) == 35
    assert iterations_needed(0.9, 0.99, 10_000) == 4          # ln 0.01 / ln 0.271 = 3.5
    assert iterations_needed(1.0, 0.99, 10_000) == 0
    assert iterations_needed(0.05, 0.99, 10_000) == 10_000    # 36,839 by the formula: capped
    for tiny in (0.0, 1e-300, 1e-7, 3e-6):
        assert iterations_needed(tiny, 0.99, 10_000) == 10_000
