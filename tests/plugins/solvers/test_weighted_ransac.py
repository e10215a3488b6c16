"""Weighted RANSAC PnP: recovery, the value of weights at 90% outliers, determinism, degeneracy."""
from __future__ import annotations

import numpy as np
import pytest

import semloc
from semloc.core.types import Camera

CAM = Camera("SIMPLE_PINHOLE", 640, 480, [500, 320, 240])


@pytest.mark.parametrize("options", [{}, {"preemptive": 100, "refinement_accept": "support"}], ids=["default", "preemptive"])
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
    offset = rng.uniform(12.1, 12.6, edge.sum())[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    px[edge] = CAM.project(pose.transform(world[edge])) + offset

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


def _two_kinds_two_places(seed=0):
    """snow/0006 of docs/features.md by hand: under the true pose (identity) 21 matches of kind 0 and 22 of
    kind 1 are right; under a wrong place 11 m to the side, turned 20 degrees, 9 of kind 0 and 37 of kind 1
    fit; 30 more are random. 46 inliers against 43: a count prefers the wrong place; the sum over kinds of
    log(1 + inliers) prefers the true one, ln 22 + ln 23 = 6.23 against ln 10 + ln 38 = 5.94."""
    from semloc.core.types import Pose

    rng = np.random.default_rng(seed)
    wrong = Pose.from_Rt(_rot_y(20.0), np.array([11.0, 0.0, 2.0]))
    sizes = {("true", 0): 21, ("true", 1): 22, ("wrong", 0): 9, ("wrong", 1): 37, ("random", 0): 15, ("random", 1): 15}
    px, X, kinds, place = [], [], [], []
    for (where, kind), m in sizes.items():
        cam = np.c_[rng.uniform(-5, 5, m), rng.uniform(-3, 3, m), rng.uniform(8, 20, m)]   # in the camera
        pts = cam if where != "wrong" else wrong.inverse().transform(cam)
        p = cam[:, :2] / cam[:, 2:] * 500 + [320, 240] + rng.normal(0, 0.5, (m, 2))
        if where == "random":
            p = rng.uniform([0, 0], [640, 480], (m, 2))
        px.append(p), X.append(pts), kinds.append(np.full(m, kind)), place.append(np.full(m, where))
    return np.concatenate(px), np.concatenate(X), np.concatenate(kinds), np.concatenate(place), wrong


def _rot_y(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


@pytest.mark.parametrize("kernel", ["compiled", "python"])
def test_kind_score_log_prefers_two_kinds_agreeing_to_one_kinds_crowd(kernel):
    px, X, kinds, place, wrong = _two_kinds_two_places()
    def make(**kw):
        return semloc.create("solver", "weighted_ransac", seed=0, kernel=kernel, min_iterations=2000,
                                          preemptive=0, final_refinement=False, **kw)
    count = make().solve(px, X, CAM)
    assert np.linalg.norm(count.cam_from_world.center - wrong.center) < 0.1          # the trap works
    assert count.num_inliers == 46
    log = make(kind_score="log").solve(px, X, CAM, kinds=kinds * 7 + 3)             # any integer labels
    assert np.linalg.norm(log.cam_from_world.center) < 0.1
    assert np.array_equal(log.inlier_mask, place == "true")
    one_kind = make(kind_score="log").solve(px, X, CAM)                              # log of one sum: the count's order
    assert np.linalg.norm(one_kind.cam_from_world.center - wrong.center) < 0.1
    with pytest.raises(ValueError, match="kinds"):
        make(kind_score="log").solve(px, X, CAM, kinds=kinds[:5])
    with pytest.raises(ValueError, match="kind_score"):
        semloc.create("solver", "weighted_ransac", kind_score="max")


def test_stratified_sampling_tries_the_small_kinds_hypotheses():
    """The two places above, with 800 more random matches of kind 1 (uniform weights): a pooled sample is
    three true-place matches with chance (43 / 904)^3 = 1.1e-4, so 2,000 samples find that place with
    chance 1 - (1 - 1.1e-4)^2000 = 19 %; stratified, every other batch samples kind 0's 45 matches, 21 of
    them the true place's: (21 / 45)^3 = 0.10 per sample. With the log score, stratified sampling finds the
    true place in every seed."""
    rng = np.random.default_rng(1)
    px, X, kinds, place, wrong = _two_kinds_two_places()
    extra = 800
    px = np.r_[px, rng.uniform([0, 0], [640, 480], (extra, 2))]
    X = np.r_[X, np.c_[rng.uniform(-5, 5, extra), rng.uniform(-3, 3, extra), rng.uniform(8, 20, extra)]]
    kinds, place = np.r_[kinds, np.ones(extra, int)], np.r_[place, np.full(extra, "random")]
    found = {"pooled": 0, "stratified": 0}
    for seed in range(5):
        for sampling in found:
            est = semloc.create("solver", "weighted_ransac", seed=seed, min_iterations=2000, max_iterations=2000,
                                preemptive=0, final_refinement=False, kind_score="log",
                                kind_sampling=sampling).solve(px, X, CAM, kinds=kinds)
            found[sampling] += bool(est is not None and est.inlier_mask[place == "true"].sum() >= 40
                                    and not est.inlier_mask[place == "wrong"].any())
    assert found["stratified"] == 5 and found["pooled"] <= 3, found


def test_sampling_segments_and_inlier_mass_by_hand():
    from semloc.plugins.solvers.weighted_ransac import _inlier_mass, _sampling_segments

    prob = np.array([0.1, 0.2, 0.1, 0.1, 0.2, 0.1, 0.1, 0.1]) / 1.0
    group = np.array([1, 0, 1, 0, 1, 0, 2, 2])          # kind 2 has two matches: never sampled alone
    perm, cdf, seg = _sampling_segments(prob, group, 3)
    assert perm.tolist() == [1, 3, 5, 0, 2, 4, 6, 7] and np.allclose(cdf, np.cumsum(prob[perm]))
    assert np.allclose([s[:2] for s in seg], [(0.0, 0.4), (0.4, 0.8)]) and [s[2:] for s in seg] == [(0, 3), (3, 6)]
    mask = np.array([1, 1, 0, 0, 0, 1, 0, 0], bool)        # kind 0: 0.2 + 0.1 of 0.4; kind 1: 0.1 of 0.4
    assert np.isclose(_inlier_mass(prob, mask, perm, seg), ((0.75**3 + 0.25**3) / 2) ** (1 / 3))
    perm1, _, seg1 = _sampling_segments(prob, group, 1)          # pooled: all matches, the plain inlier mass
    assert perm1.tolist() == list(range(8)) and np.isclose(_inlier_mass(prob, mask, perm1, seg1), 0.4)
    with pytest.raises(ValueError, match="kind_sampling"):
        semloc.create("solver", "weighted_ransac", kind_sampling="each")
