"""The localizer's steps on their own: k per condition, the dynamic-class filter, the acceptance rule."""
from __future__ import annotations

import numpy as np
import pytest

from semloc import pipeline
from semloc.core.labels import DEFAULT_DYNAMIC, ids_of
from semloc.core.localization.conf import AcceptConf
from semloc.core.localization.localizer import accepted, k_for_condition


def test_k_per_condition_by_exact_name_then_longest_prefix():
    by = {"night": 30, "night-rain": 40, "dusk": 25}
    assert k_for_condition("night", 20, by) == 30
    assert k_for_condition("night-rain", 20, by) == 40            # exact beats the prefix
    assert k_for_condition("night-rain", 20, {"night": 30}) == 30  # RobotCar's night-rain is a night
    assert k_for_condition("night_snow", 20, {"night": 30}) == 30
    assert k_for_condition("nightfall", 20, {"night": 30}) == 20   # a prefix only up to - or _
    assert k_for_condition("dawn", 20, by) == 20 and k_for_condition(None, 20, by) == 20
    assert k_for_condition("night-rain-heavy", 20, {"night": 30, "night-rain": 35}) == 35   # longest prefix


def test_acceptance_rule_is_all_three_bounds():
    rule = AcceptConf(min_inliers=12, min_hull_fraction=0.05, min_image_score=1)
    assert accepted({"inliers": 12, "inlier_ratio": 0.01, "hull_fraction": 0.05, "image_score": 1}, rule)
    assert not accepted({"inliers": 11, "hull_fraction": 0.5, "image_score": 100}, rule)
    assert not accepted({"inliers": 300, "hull_fraction": 0.04, "image_score": 100}, rule)
    assert not accepted({"inliers": 300, "hull_fraction": 0.5, "image_score": 0}, rule)   # semantic check failed
    assert accepted({"inliers": 300, "hull_fraction": 0.5}, rule)       # a run without semantics has no image score
    assert not accepted({}, rule)


@pytest.fixture(scope="module")
def localizers(tiny_map):
    cfg, comps = tiny_map
    off = cfg.copy()
    off.localize.drop_dynamic_matches = False
    return pipeline.Localizer(cfg, comps), pipeline.Localizer(off, comps), comps


def test_matches_on_dynamic_database_pixels_are_dropped(localizers):
    """The tiny world's few cars are never matched, so the map's label map of each retrieved database
    image is painted: its left half `car`. Each 2D-3D match's 3D point, projected back into its database
    image, lands on the keypoint it was lifted from; with the filter on none lands in the left half, and
    the filter removes exactly the matches that do."""
    on, off, comps = localizers
    ds = on.ds
    car = int(ids_of(["car"])[0])
    assert car in ids_of(list(DEFAULT_DYNAMIC))
    total_dynamic = 0
    with on.stores(), off.stores():
        for q in ds.queries[:4]:
            image = ds.image(q.name, q.camera)
            feats = {label: ext.extract(image) for label, ext in comps.features.items()}
            for db_name, _ in on.retrieve(image, q.condition)[:3]:
                rec = on.db[db_name]
                depth, db_feats, visible, labels = on._db_data(db_name)
                painted = labels.copy()
                painted[:, : labels.shape[1] // 2] = car
                on._cache[db_name] = (depth, db_feats, visible, painted)

                def left(corr):
                    u = rec.camera.project(rec.cam_from_world.transform(corr.points3d))[:, 0]
                    return u < labels.shape[1] // 2

                entry = {"dynamic_dropped": 0}
                kept, everything = on.match_and_lift(feats, db_name, entry), off.match_and_lift(feats, db_name)
                n_left = int(left(everything).sum())
                assert left(kept).sum() <= 1                         # a keypoint on the border may round across
                assert abs(entry["dynamic_dropped"] - n_left) <= 1
                assert len(everything) - len(kept) == entry["dynamic_dropped"]
                total_dynamic += n_left
                del on._cache[db_name]
    assert total_dynamic > 50, total_dynamic


def test_all_map_points_or_the_retrieved_images_points_are_projected(localizers, tiny_map):
    """projected_points=all (the paper) projects every visible map point, so it counts at least the
    points the retrieved image sees: same pose, same segmentation, a superset of points."""
    on, _, comps = localizers
    cfg, _ = tiny_map
    sub = cfg.copy()
    sub.localize.projected_points = "retrieved_image"
    only_image = pipeline.Localizer(sub, comps)
    gt = on.ds.query_ground_truth()
    q = on.ds.queries[0]
    labels = comps.segmentation.segment(on.ds.image(q.name, q.camera)).labels
    more = []
    with on.stores(), only_image.stores():
        for db_name, _ in on.retrieve(on.ds.image(q.name, q.camera), q.condition)[:3]:
            visible = on._db_data(db_name)[2]
            a = on.image_score(gt[q.name], q.camera, labels, visible)
            b = only_image.image_score(gt[q.name], q.camera, labels, visible)
            assert a.projected >= b.projected and a.score >= b.score
            more.append(a.projected > b.projected)
    assert any(more)   # other database images see points these ones do not


def test_localize_conditions_selects_queries_and_rejects_unknown_ones(tiny_map):
    """localize.conditions=[night, fog] runs exactly the tiny world's night and fog queries (conditions.txt:
    3 + 2); a condition the dataset lacks is an error naming the ones it has."""
    from semloc.core.errors import ConfigError
    from semloc.core.io.dataset import Dataset

    cfg, comps = tiny_map
    sub = cfg.copy()
    sub.localize.conditions = ["night", "fog"]
    res = pipeline.Localizer(sub, comps).run({"run": True})["run"]
    want = {q.name for q in Dataset.open(cfg.dataset.path).queries if q.condition in ("night", "fog")}
    assert len(want) == 5 and {r.name for r in res} == want
    sub.localize.conditions = ["nig"]          # a prefix is no condition: only `night`, `night-*`, `night_*`
    with pytest.raises(ConfigError, match="nig"):
        pipeline.Localizer(sub, comps).run({"run": True})
    sub.localize.conditions = ["rain"]
    with pytest.raises(ConfigError, match=r"rain.*'day'.*'night'"):
        pipeline.Localizer(sub, comps).run({"run": True})


def test_lift_option_is_checked_and_needs_a_map_with_sfm_points(tiny_map):
    """localize.lift: an unknown value and sfm_then_depth on a map=depth map (no SfM points of its own)
    are errors that say what is wrong."""
    from semloc.core.errors import SemlocError

    cfg, comps = tiny_map
    sub = cfg.copy()
    sub.localize.lift = "nearest"
    with pytest.raises(SemlocError, match=r"localize.lift must be one of \('depth', 'sfm_then_depth', 'sfm'\)"):
        pipeline.Localizer(sub, comps)
    sub.localize.lift = "sfm_then_depth"
    with pytest.raises(SemlocError, match="needs a map=mvs map"):
        pipeline.Localizer(sub, comps)
    sub.localize.lift_radius = -1
    with pytest.raises(SemlocError, match="lift_radius must be >= 0"):
        pipeline.Localizer(sub, comps)


def test_max_scale_change_bounds_each_match_by_the_depth_its_database_image_saw(tiny_map):
    """localize.max_scale_change = s: each match may lie between 1/s and s times the depth at which its
    database image saw it, i.e. that image's depth map at the keypoint it was lifted from (matches of two
    retrieved images, each checked against its own depth map); the bounds reach the final solver whole,
    or per covisibility cluster; the option needs a solver that takes them and a ratio above 1."""
    import dataclasses

    import semloc
    from semloc.core.errors import ConfigError
    from semloc.core.types import Correspondences2D3D

    cfg, comps = tiny_map
    sub = cfg.copy()
    sub.localize.max_scale_change = 4
    loc = pipeline.Localizer(sub, comps)
    q = loc.ds.queries[0]
    with loc.stores():
        image = loc.ds.image(q.name, q.camera)
        feats, _ = loc._query_features(q.name, image)
        names = [n for n, _ in loc.retrieve(image, q.condition)[:2]]
        corr = Correspondences2D3D.concatenate([loc.match_and_lift(feats, n) for n in names])
        depths = [loc._db_data(n)[0] for n in names]
    bounds = loc.depth_bounds(corr)
    for j, (name, depth) in enumerate(zip(names, depths)):
        rec, sel = loc.db[name], corr.db_ids == j
        assert sel.sum() > 10
        cam = corr.points3d[sel] @ rec.cam_from_world.R.T + rec.cam_from_world.tvec
        px = cam[:, :2] / cam[:, 2:] * rec.camera.focal_lengths + rec.camera.principal_point   # the keypoints
        seen = depth[np.floor(px[:, 1]).astype(int), np.floor(px[:, 0]).astype(int)]
        # (the lift interpolates neighbours within localize.depth_tolerance = 0.1 of each other)
        assert np.allclose(bounds[sel, 0] * 4, seen, rtol=0.1) and np.allclose(bounds[sel, 1] / 4, seen, rtol=0.1)
    assert pipeline.Localizer(cfg, comps).depth_bounds(corr) is None          # off: the paper's

    calls = []

    class Spy(type(comps.solver)):
        def solve(self, points2d, points3d, camera, weights=None, depth_range=None):
            calls.append((len(points2d), depth_range))

    spied = pipeline.Localizer(sub, dataclasses.replace(comps, solver=Spy(comps.solver.conf)))
    spied.final_pose(corr, q.camera, None, None)
    spied.final_pose(corr, q.camera, None, [[0], [1]])
    assert np.array_equal(calls[0][1], bounds)
    assert [c[0] for c in calls[1:]] == [int((corr.db_ids == j).sum()) for j in (0, 1)]
    assert all(np.array_equal(calls[1 + j][1], bounds[corr.db_ids == j]) for j in (0, 1))

    with pytest.raises(ConfigError, match="needs a solver that takes depth_range"):
        pipeline.Localizer(sub, dataclasses.replace(comps, solver=semloc.create("solver", "poselib")))
    sub.localize.max_scale_change = 1
    with pytest.raises(ConfigError, match="max_scale_change must be > 1"):
        pipeline.Localizer(sub, comps)


def test_final_pose_passes_each_matchs_kind_to_a_solver_that_declares_kinds(tiny_map):
    """PoseSolver.solve's optional `kinds=`: the localizer passes the matches' kind ids (per covisibility
    cluster, the cluster's own) to a solver that declares it, and nothing to one that does not."""
    import dataclasses

    from semloc.core.types import Correspondences2D3D

    cfg, comps = tiny_map
    rng = np.random.default_rng(0)
    n = 40
    kind_ids, db_ids = np.arange(n) % 2, (np.arange(n) // 10) % 2          # kinds 0 1 0 1 ..., images 0 0 .. 1 1 ..
    corr = Correspondences2D3D(rng.uniform(0, 100, (n, 2)), rng.normal(size=(n, 3)), np.ones(n), kind_ids, db_ids,
                               ("sift", "superpoint"), ("a", "b"))
    calls = []

    class WithKinds(type(comps.solver)):
        def solve(self, points2d, points3d, camera, weights=None, depth_range=None, kinds=None):
            calls.append(kinds)

    class WithoutKinds(type(comps.solver)):
        def solve(self, points2d, points3d, camera, weights=None, depth_range=None, **kw):
            calls.append(kw)

    camera = pipeline.Localizer(cfg, comps).ds.queries[0].camera
    loc = pipeline.Localizer(cfg, dataclasses.replace(comps, solver=WithKinds(comps.solver.conf)))
    loc.final_pose(corr, camera, None, None)
    loc.final_pose(corr, camera, None, [[1]])
    assert np.array_equal(calls[0], kind_ids) and np.array_equal(calls[1], kind_ids[db_ids == 1])
    calls.clear()
    pipeline.Localizer(cfg, dataclasses.replace(comps, solver=WithoutKinds(comps.solver.conf))).final_pose(
        corr, camera, None, None)
    assert calls == [{}]


def test_scene_extent_is_the_box_of_database_cameras_and_map_points():
    from semloc.core.localization.localizer import scene_extent

    cams = np.array([[0.0, 0, 0], [10, 0, 0]])
    pts = np.concatenate([np.zeros((98, 3)) + [5, 4, 0], [[5, 4, 3]] * 100, [[1e6, 1e6, 1e6]]])  # one stray point
    # box x 0..10 (cameras), y 0..4 (points), z 0..3 (points; the stray point is beyond the 99th percentile)
    assert scene_extent(cams, pts) == pytest.approx(np.sqrt(10**2 + 4**2 + 3**2))
    assert scene_extent(cams, np.zeros((0, 3))) == pytest.approx(10)
    assert scene_extent(np.zeros((0, 3)), np.zeros((0, 3))) == 0.0


def test_a_pose_behind_its_inliers_or_beyond_the_scene_is_implausible():
    from semloc.core.localization.localizer import implausible
    from semloc.core.types import Correspondences2D3D, Pose, PoseEstimate

    X = np.array([[0.0, 0, 5], [1, 0, 5], [0, 0, -5], [1, 0, -5], [0, 1, -5]])   # the last three behind a camera at 0
    corr = Correspondences2D3D(np.zeros((5, 2)), X, np.ones(5), np.zeros(5), np.zeros(5), ("sift",), ("a",))
    at = lambda c: Pose.from_Rt(np.eye(3), -np.asarray(c, float))      # noqa: E731  (camera centre c, looking +z)
    db = np.array([[0.0, 0, 0], [3, 0, 0]])
    front = np.array([True, True, False, False, False])
    assert implausible(PoseEstimate(at([0, 0, 0]), front), corr, db, 10.0) is None
    assert implausible(PoseEstimate(at([0, 0, 0]), np.array([1, 1, 1, 1, 0], bool)), corr, db, 10.0) is None  # 2 of 4
    assert implausible(PoseEstimate(at([0, 0, 0]), np.ones(5, bool)), corr, db, 10.0) == \
        "3 of its 5 inliers lie behind the camera"
    # 11 m from the nearest database camera (3, 0, 0), the scene 10 m across; all inliers still in front (z < 5)
    assert implausible(PoseEstimate(at([3, 0, -6.0]), front), corr, db, 10.0) is None     # 6 m: inside
    why = implausible(PoseEstimate(at([3, 0, -11.0]), front), corr, db, 10.0)
    assert why == "11 m from the nearest database camera, beyond the scene's extent (10 m)"


def test_an_implausible_pose_is_recorded_as_failed_with_its_reason(tiny_map):
    """The localizer records the solver's far-off pose as a failure naming why (localize.reject_implausible),
    and as localized when the check is off."""
    import dataclasses

    from semloc.core.types import Pose, PoseEstimate

    cfg, comps = tiny_map

    class FarOff(type(comps.solver)):
        def solve(self, points2d, points3d, camera, weights=None, depth_range=None, kinds=None):
            far = Pose.from_Rt(np.eye(3), -(points3d.mean(0) - [0, 0, 1.6e9]))   # 1.6e9 m behind the points
            return PoseEstimate(far, np.ones(len(points2d), bool), 1, "far_off")

    loc = pipeline.Localizer(cfg, dataclasses.replace(comps, solver=FarOff(comps.solver.conf)))
    q = loc.ds.queries[0]
    with loc.stores():
        res = loc._localize(q, {"no_semantic": False})["no_semantic"]
    assert not res.localized and res.cam_from_world is None and res.num_inliers == res.num_matches > 0
    assert res.reason.startswith("implausible pose: 1.6e+09 m from the nearest database camera, beyond the scene's extent")
    off = cfg.copy()
    off.localize.reject_implausible = False
    loc = pipeline.Localizer(off, dataclasses.replace(comps, solver=FarOff(comps.solver.conf)))
    with loc.stores():
        res = loc._localize(q, {"no_semantic": False})["no_semantic"]
    assert res.localized and res.reason == ""


def test_an_implausible_cluster_pose_gives_way_to_a_plausible_one(tiny_map):
    """clustering=covisibility: the cluster with most inliers has an implausible pose; the other cluster's
    plausible pose is the result, and with both implausible the reason is the one of most inliers."""
    import dataclasses

    from semloc.core.types import Correspondences2D3D, Pose, PoseEstimate

    cfg, comps = tiny_map
    loc0 = pipeline.Localizer(cfg, comps)
    rng = np.random.default_rng(0)
    db_ids = np.repeat([0, 1], [30, 20])                   # cluster 0: 30 matches, cluster 1: 20
    X = loc0.db_centers[0] + rng.normal(size=(50, 3))
    corr = Correspondences2D3D(rng.uniform(0, 100, (50, 2)), X, np.ones(50), np.zeros(50), db_ids, ("sift",), ("a", "b"))
    near = Pose.from_Rt(np.eye(3), -(X.mean(0) - [0, 0, 5]))        # 5 m in front of the points
    far = Pose.from_Rt(np.eye(3), -(X.mean(0) - [0, 0, 1e7]))

    class ByCluster(type(comps.solver)):
        def solve(self, points2d, points3d, camera, weights=None, depth_range=None, kinds=None):
            pose = self.poses[0] if len(points2d) == 30 else self.poses[1]
            return PoseEstimate(pose, np.ones(len(points2d), bool), 1, "by_cluster")

    camera = loc0.ds.queries[0].camera
    solver = ByCluster(comps.solver.conf)
    loc = pipeline.Localizer(cfg, dataclasses.replace(comps, solver=solver))
    solver.poses = (far, near)
    est, used, _, rejected = loc.final_pose(corr, camera, None, [[0], [1]])
    assert est.cam_from_world is near and len(used) == 20 and rejected is None
    solver.poses = (far, far)
    est, _, _, rejected = loc.final_pose(corr, camera, None, [[0], [1]])
    assert est is None and rejected[1] == 30 and "beyond the scene's extent" in rejected[0]
