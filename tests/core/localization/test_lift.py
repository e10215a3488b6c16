"""2D-3D by depth lookup: no mixing across discontinuities, and lifted points lie on the true geometry."""
from __future__ import annotations

import numpy as np

from semloc.core.localization.lift import lift, sample_depth
from semloc.core.synth.world import db_camera, make_world
from semloc.core.types import Camera, Pose


def test_bilinear_on_smooth_nearest_at_discontinuity_zero_when_unknown():
    depth = np.array([[2.0, 2.02, 9.0], [2.0, 2.02, 9.0], [0.0, 0.0, 9.0]], np.float32)
    # between pixel centres (0,0) and (1,0): smooth -> bilinear in inverse depth; COLMAP = array + 0.5
    assert np.isclose(sample_depth(depth, np.array([[1.0, 0.5]]))[0], 1 / (0.5 / 2.0 + 0.5 / 2.02))
    # between 2.02 and 9.0: a discontinuity -> the nearest pixel, never a mixture
    d = sample_depth(depth, np.array([[2.2, 0.5], [1.8, 0.5]]))
    assert np.isclose(d[0], 9.0) and np.isclose(d[1], 2.02)
    assert sample_depth(depth, np.array([[0.6, 2.4]]))[0] == 0.0       # unknown depth
    assert sample_depth(depth, np.array([[-3.0, 0.5]]))[0] == 0.0      # outside


def test_lifted_points_match_ground_truth_geometry():
    """Keypoints of a rendered database image lifted with its depth land on the surfaces the renderer hit:
    error below 1 mm + 0.5% of depth for 99% of pixels away from depth edges."""
    w = make_world("tiny", 0)
    cam = db_camera(w.preset)
    shot = w.db[3]
    r = w.renderer("db")
    hits = r.cast(cam, shot.pose)
    depth = hits["depth"].reshape(cam.height, cam.width).astype(np.float32)
    rng = np.random.default_rng(0)
    kp = rng.uniform([1, 1], [cam.width - 1, cam.height - 1], size=(2000, 2))
    X, valid = lift(kp, depth, cam, shot.pose)
    # ground truth: cast the exact sub-pixel rays
    xy = cam.pixel_rays(kp)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], 1) @ shot.pose.R
    import open3d as o3d

    ans = r.rc.cast_rays(o3d.core.Tensor(np.concatenate([np.broadcast_to(shot.pose.center, rays.shape), rays], 1).astype(np.float32)))
    t = ans["t_hit"].numpy()
    truth = shot.pose.center + rays * t[:, None]
    ok = valid & np.isfinite(t)
    err = np.linalg.norm(X[ok] - truth[ok], axis=1)
    assert ok.sum() > 800  # the rest is sky
    assert np.mean(err < 1e-3 + 0.005 * t[ok]) > 0.97, np.percentile(err, [50, 90, 99])
    assert valid[~np.isfinite(t)].mean() < 0.05  # sky: no depth, no 3D point (but at its boundary pixels)


def test_lift_checks_depth_size():
    cam = Camera("PINHOLE", 4, 3, [2, 2, 2, 1.5])
    try:
        lift(np.zeros((1, 2)), np.ones((4, 4), np.float32), cam, Pose.identity())
    except ValueError as exc:
        assert "depth map is (4, 4)" in str(exc)
    else:
        raise AssertionError("size mismatch not caught")


def test_snap_takes_the_nearest_observation_within_the_radius():
    from semloc.core.localization.lift import snap

    obs = np.array([[10.0, 10.0], [12.0, 10.0], [50.0, 40.0]])
    xyz = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]])
    kp = np.array([[10.4, 10.3],    # 0.5 px from the first, 1.7 from the second
                   [11.6, 10.0],    # nearer the second
                   [30.0, 30.0],    # none within 1 px
                   [50.0, 41.0]])   # exactly 1 px: inside
    X, found = snap(kp, obs, xyz, 1.0)
    assert found.tolist() == [True, True, False, True]
    np.testing.assert_array_equal(X[[0, 1, 3]], xyz[[0, 1, 2]])
    np.testing.assert_array_equal(X[2], 0)
    assert not snap(kp, np.zeros((0, 2)), np.zeros((0, 3)), 1.0)[1].any()
