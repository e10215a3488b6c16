"""The synthetic world: layout, ground-truth consistency, determinism and real difficulty (tiny preset)."""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

import semloc
from semloc.core.errors import SemlocError
from semloc.core.io import colmap
from semloc.core.io.dataset import Dataset
from semloc.core.labels import DEFAULT_DYNAMIC, ids_of
from semloc.core.synth.render import CONDITIONS
from semloc.core.synth.world import PRESETS, db_camera, make_world, nearest_db, query_camera, write_world
from semloc.core.types import Image


@pytest.fixture(scope="module")
def tiny(tiny_world):
    return tiny_world   # the session's tiny world, seed 0 (conftest.py): read only here


def tree_digest(root) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def test_layout_is_read_by_the_dataset_loader(tiny):
    ds = Dataset.open(tiny)
    assert len(ds.database) == 19 and len(ds.queries) == 12
    counts = {c: sum(1 for q in ds.queries if q.condition == c) for c in ("day", "dusk", "night", "snow", "fog")}
    assert counts == PRESETS["tiny"].queries
    assert set(ds.query_ground_truth()) == {q.name for q in ds.queries}
    for rec in ds.database:
        assert rec.name.startswith("db/") and rec.cam_from_world is not None
        depth, labels = ds.depth(rec.name), ds.semantics(rec.name)
        assert depth.shape == labels.shape == (240, 320) and depth.dtype == np.float32
        assert np.all(depth[labels == ids_of(["sky"])[0]] == 0) and depth.max() > 10
    q = ds.queries[0]
    assert ds.image(q.name).pixels.shape == (240, 320, 3) and ds.depth(q.name) is None  # no query depth
    assert ds.semantics(q.name) is not None


def test_colmap_model_reads_back_with_pycolmap_exactly(tiny):
    ds = Dataset.open(tiny)
    read = colmap.read_reconstruction(tiny / "sparse")
    assert set(read) == {r.name for r in ds.database}
    for rec in ds.database:
        cam, pose = read[rec.name]
        assert cam.model == rec.camera.model and np.array_equal(cam.params, rec.camera.params)
        assert (cam.width, cam.height) == (rec.camera.width, rec.camera.height)
        # pycolmap re-normalizes the quaternion: equal to the last bits of a double
        assert np.allclose(pose.matrix, rec.cam_from_world.matrix, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_same_seed_identical_files_other_seed_other_world(tiny, tmp_path):
    """The same seed writes the same files, byte for byte; another seed names the same images and renders
    every one differently (checked on the first images of two sessions: a whole second world cost 35 s)."""
    import cv2

    from semloc.core.synth.world import render_session

    again = write_world("tiny", 0, tmp_path / "again", progress=False)
    assert tree_digest(again) == tree_digest(tiny)
    ds = Dataset.open(tiny)
    other = make_world("tiny", 1)
    assert sorted(s.name for s in other.db) == sorted(r.name for r in ds.database)
    assert sorted(s.name for s in other.queries) == sorted(r.name for r in ds.queries)
    for session in ("db", "night"):
        ours, theirs = render_session("tiny", 0, session, 3), render_session("tiny", 1, session, 3)
        assert [n for n, _, _ in ours] == [n for n, _, _ in theirs]
        for (name, rgb, _), (_, rgb1, _) in zip(ours, theirs):
            written = cv2.imread(str(tiny / "images" / name))[..., ::-1].astype(int)
            assert np.abs(written - rgb).mean() < 3          # what render_session gives is what was written (JPEG)
            assert np.abs(rgb1.astype(int) - rgb).mean() > 10, name


def _covisible_pairs(ds: Dataset):
    """Consecutive database images of the same driving direction, 4 m apart: they overlap a lot."""
    recs = ds.database
    for a, b in zip(recs, recs[1:]):
        za, zb = a.cam_from_world.R[2], b.cam_from_world.R[2]
        if za @ zb > 0.99 and np.linalg.norm(a.cam_from_world.center - b.cam_from_world.center) < 9:
            yield a, b


def test_ground_truth_depth_and_labels_are_self_consistent(tiny):
    """Depth of view A lifted with its pose and projected into B agrees with B's depth (1%) on >= 95% of
    co-visible pixels, and labels agree on >= 95% of static ones. Co-visible: lands in B, not occluded."""
    ds = Dataset.open(tiny)
    dynamic = ids_of(list(DEFAULT_DYNAMIC))
    pairs = list(_covisible_pairs(ds))
    assert len(pairs) >= 5
    for a, b in pairs:
        da, db_ = ds.depth(a.name), ds.depth(b.name)
        la, lb = ds.semantics(a.name), ds.semantics(b.name)
        v, u = np.nonzero(da > 0)
        xy = a.camera.pixel_rays(np.stack([u + 0.5, v + 0.5], 1))
        pts = np.concatenate([xy, np.ones((len(xy), 1))], 1) * da[v, u][:, None]
        world = a.cam_from_world.inverse().transform(pts)
        cam_b = b.cam_from_world.transform(world)
        front = cam_b[:, 2] > 0.1
        uv = b.camera.project(cam_b[front]) - 0.5  # to array indices
        z = cam_b[front, 2]
        ui, vi = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
        inside = (ui >= 0) & (vi >= 0) & (ui < b.camera.width - 1) & (vi < b.camera.height - 1)
        ui, vi, fu, fv, z = ui[inside], vi[inside], (uv[inside, 0] - ui[inside]), (uv[inside, 1] - vi[inside]), z[inside]
        quad = np.stack([db_[vi, ui], db_[vi, ui + 1], db_[vi + 1, ui], db_[vi + 1, ui + 1]], 1)
        smooth = (quad.min(1) > 0) & (quad.max(1) < 1.02 * quad.min(1))
        interp = (quad[:, 0] * (1 - fu) * (1 - fv) + quad[:, 1] * fu * (1 - fv) + quad[:, 2] * (1 - fu) * fv + quad[:, 3] * fu * fv)
        visible = smooth & (z <= interp * 1.05)
        agree = np.abs(z[visible] - interp[visible]) <= 0.01 * interp[visible]
        assert visible.sum() > 5000 and agree.mean() >= 0.95, (a.name, b.name, visible.sum(), agree.mean())
        src = la[v, u][front][inside][visible]
        dst = lb[np.rint(uv[inside, 1][visible]).astype(int).clip(0, b.camera.height - 1),
                 np.rint(uv[inside, 0][visible]).astype(int).clip(0, b.camera.width - 1)]
        static = ~np.isin(src, dynamic)
        assert (src[static] == dst[static]).mean() >= 0.95, (a.name, b.name)


@pytest.mark.slow
def test_night_is_hard_for_sift_while_geometry_stays():
    """The tiny preset's (non-reverse) query poses rendered under day, dusk and night, each matched to its
    nearest database image: mean SIFT mutual-NN + ratio 0.8 matches rank day > dusk > night, night < day / 2.
    The same poses are used for every condition so that only the condition differs."""
    w = make_world("tiny", 0)
    sift = semloc.create("features", "sift", max_keypoints=4096)
    nn = semloc.create("matcher", "nearest_neighbor", ratio_test=0.8)
    qcam, dcam = query_camera(w.preset), db_camera(w.preset)
    db = {s.name: s for s in w.db}
    dbr = w.renderer("db")
    queries = [q for q in w.queries if not q.reverse]
    db_feats = {}
    means, depth_ref = {}, None
    centers = np.array([q.pose.center for q in queries])
    for cond in ("day", "dusk", "night"):
        r = w.renderer(cond, also_avoid=centers)  # no dynamic object against any of these cameras
        counts = []
        for q in queries:
            name = nearest_db(q, w.db)
            if name not in db_feats:
                db_feats[name] = sift.extract(Image(name, dbr.render(dcam, db[name].pose, CONDITIONS["db"], 0,
                                                                     supersample=w.preset.supersample)[0]))
            rgb, depth, labels = r.render(qcam, q.pose, CONDITIONS[cond], 1, supersample=w.preset.supersample)
            counts.append(len(nn.match(sift.extract(Image(q.name, rgb)), db_feats[name])))
            if q is queries[0]:
                static = (depth > 0) & ~np.isin(labels, ids_of(list(DEFAULT_DYNAMIC)))
                if depth_ref is None:
                    depth_ref, static_ref = depth, static
                both = static & static_ref
                assert np.mean(np.abs(depth[both] - depth_ref[both]) < 1e-3) > 0.99  # same static geometry
        means[cond] = float(np.mean(counts))
    print("mean SIFT matches per query-to-nearest-db pair:", {k: round(v, 1) for k, v in means.items()})
    assert means["day"] > means["dusk"] > means["night"]
    assert means["night"] < 0.5 * means["day"]


@pytest.mark.slow
def test_presets_sizes_and_reverse_queries():
    for name, (lo, hi, nq) in {"tiny": (18, 22, 12), "default": (110, 130, 60)}.items():
        w = make_world(name, 0)
        assert lo <= len(w.db) <= hi and len(w.queries) == nq, (name, len(w.db), len(w.queries))
        rev = [q for q in w.queries if q.reverse]
        assert rev
        for q in rev:  # no database image nearby looks the same way
            z = q.pose.R[2]
            near = [d for d in w.db if np.linalg.norm(d.pose.center - q.pose.center) < 15]
            assert near and all(d.pose.R[2] @ z < 0.0 for d in near)
        others = [q for q in w.queries if not q.reverse]
        yaw_offsets = [np.degrees(np.arccos(np.clip(q.pose.R[2] @ next(d for d in w.db if d.name == nearest_db(q, w.db)).pose.R[2], -1, 1)))
                       for q in others]
        assert max(yaw_offsets) < 45 and np.mean(yaw_offsets) > 5


def test_refuses_to_overwrite_and_unknown_preset(tiny, tmp_path):
    with pytest.raises(SemlocError, match="not empty"):
        write_world("tiny", 0, tiny, progress=False)
    with pytest.raises(SemlocError, match="unknown synthetic preset 'huge'"):
        write_world("huge", 0, tmp_path / "x", progress=False)
    meta = json.loads((tiny / "synthetic.json").read_text())
    assert meta["preset"] == "tiny" and sum(v["reverse"] for v in meta["queries"].values()) == 1


def test_supersampling_integrates_over_the_pixel():
    """supersample=2 shades 2 x 2 rays per pixel and averages them. Independent reference: the same view
    rendered point-sampled by a camera with twice the resolution, box-downsampled by cv2.INTER_AREA. With
    the sensor made linear and noiseless they agree to 8-bit rounding where no ray saturates; the
    point-sampled 1x render does not (it aliases). Depth and labels stay those of the pixel centre's ray."""
    import dataclasses

    import cv2

    from semloc.core.types import Camera

    w = make_world("tiny", 0)
    cam = db_camera(w.preset)
    f, cx, cy = cam.params[:3] if cam.model == "SIMPLE_PINHOLE" else (cam.params[0], cam.params[2], cam.params[3])
    cam2 = Camera("PINHOLE", 2 * cam.width, 2 * cam.height, [2 * f, 2 * f, 2 * cx, 2 * cy])
    linear = dataclasses.replace(CONDITIONS["db"], noise=0.0, shot_noise=0.0, gamma=1.0)
    r = w.renderer("db")
    shot = w.db[len(w.db) // 2]
    ss, depth_ss, labels_ss = r.render(cam, shot.pose, linear, 0, supersample=2)
    point, depth_1, labels_1 = r.render(cam, shot.pose, linear, 0)
    big = r.render(cam2, shot.pose, linear, 0)[0].astype(np.float32)
    ref = cv2.resize(big, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
    # the sensor clips after integrating: compare where none of the four rays saturates
    unsaturated = big.reshape(cam.height, 2, cam.width, 2, 3).max(axis=(1, 3)) < 254.5
    err_ss = np.abs(ss.astype(np.float32) - ref)[unsaturated]
    err_point = np.abs(point.astype(np.float32) - ref)[unsaturated]
    assert unsaturated.mean() > 0.9
    print(f"\nagainst the area-downsampled 2x render: supersampled max {err_ss.max():.2f}, point-sampled mean "
          f"{err_point.mean():.2f} / p99 {np.percentile(err_point, 99):.1f} (8-bit levels)")
    assert err_ss.max() <= 1.0          # 8-bit rounding of four values, then of their mean
    assert np.percentile(err_point, 99) > 5 * max(np.percentile(err_ss, 99), 0.5)
    np.testing.assert_array_equal(depth_ss, depth_1)
    np.testing.assert_array_equal(labels_ss, labels_1)
    with pytest.raises(SemlocError, match="supersample"):
        r.render(cam, shot.pose, linear, 0, supersample=0)


def test_database_shots_turn_towards_the_kerb_by_the_preset_cycle():
    """db_yaw=(0, 25): along each street and direction, every other database camera turns 25 degrees
    (about the vertical) from the street's direction towards its own side of the road; positions stay."""
    import dataclasses

    from semloc.core.synth.scene import Street
    from semloc.core.synth.world import database_shots

    p = dataclasses.replace(PRESETS["tiny"], db_yaw=(0.0, 25.0))
    streets = [Street(np.array(a, float), np.array(b, float), oneway=ow) for a, b, ow in p.streets]
    straight = database_shots(streets, PRESETS["tiny"])
    turned = database_shots(streets, p)
    np.testing.assert_allclose([s.pose.center for s in turned], [s.pose.center for s in straight], atol=1e-9)
    seen = {1: [], -1: []}
    for s in turned:
        st = streets[s.street]
        forward = np.r_[st.direction * s.direction, 0.0]
        axis = s.pose.R[2]
        flat = axis[:2] / np.linalg.norm(axis[:2])
        yaw = np.degrees(np.arccos(np.clip(flat @ forward[:2], -1, 1)))
        side = s.pose.center[:2] - st.point(s.s)          # from the centreline to the camera: its kerb side
        seen[s.direction].append((s.s, yaw, float(np.sign(flat @ side)) if yaw > 1 else 0.0))
    for direction, rows in seen.items():
        rows.sort()
        yaws = [round(y, 6) for _, y, _ in rows]
        assert yaws[0::2] == [0.0] * len(yaws[0::2]) and yaws[1::2] == [25.0] * len(yaws[1::2]), (direction, yaws)
        assert all(sign == 1.0 for _, y, sign in rows if y > 1)


def test_large_preset_has_thousands_of_database_images_on_a_street_grid():
    """preset=large (scaling studies): ten 1 km streets at 3.5 m spacing in both directions, minus a
    one-way stretch, by hand: 10 x 2 x 290 - 16 = 5,784 database images; the default's 60 queries."""
    from semloc.core.synth.scene import Street
    from semloc.core.synth.world import database_shots

    p = PRESETS["large"]
    streets = [Street(np.array(a, float), np.array(b, float), oneway=ow) for a, b, ow in p.streets]
    shots = database_shots(streets, p)
    assert len(shots) == 10 * 2 * 290 - 16     # s = 6 + 3.5 i in [70, 128]: i = 19..34, one direction only
    assert sum(p.queries.values()) == 60 and len({s.name for s in shots}) == len(shots)


def test_a_new_condition_changes_no_session_of_existing_worlds(monkeypatch):
    """A session's dynamic objects are seeded by its place in SESSIONS, not in the CONDITIONS table: a
    condition added to the table (a candidate night, say) leaves every session's objects as they were."""
    from semloc.core.synth import render
    from semloc.core.synth import world as W
    from semloc.core.synth.scene import Mesh

    seeds = {}

    def record(scene, rng, centers, density=1.0):
        seeds[len(seeds)] = rng.bit_generator.state["state"]
        return Mesh.empty()

    monkeypatch.setattr(W, "dynamic_objects", record)
    w = make_world("tiny", 0)
    for s in W.SESSIONS:
        w.renderer(s)
    before = dict(seeds)
    seeds.clear()
    table = {"db": render.CONDITIONS["db"], "extra": render.CONDITIONS["night_v2"],
             **{k: v for k, v in render.CONDITIONS.items() if k != "db"}}
    monkeypatch.setattr(W, "CONDITIONS", table)
    for s in W.SESSIONS:
        w.renderer(s)
    assert seeds == before and len(set(map(str, before.values()))) == len(W.SESSIONS)
    assert W.SESSIONS == ("db", "day", "dusk", "night", "snow", "fog")    # the order worlds were seeded by


def test_night_option_renders_the_night_session_under_another_condition():
    from semloc.core.synth import render

    assert make_world("tiny", 0).condition("night") is render.CONDITIONS["night"]
    old = make_world("tiny", 0, night="night_v1")
    assert old.condition("night") is render.CONDITIONS["night_v1"] and old.condition("dusk") is render.CONDITIONS["dusk"]
    with pytest.raises(SemlocError, match="unknown night condition 'fog'"):
        make_world("tiny", 0, night="fog")


def test_night_v1_is_the_night_of_format_2_worlds():
    """`night=night_v1` reproduces worlds of FORMAT_VERSION 2 only while night_v1 is that night: its values
    as 08bf657's `night` had them."""
    import dataclasses

    from semloc.core.synth import render

    old = dataclasses.replace(render.Condition("night_v1"), sun=(0.0, 0.0, 0.0), ambient=(0.004, 0.005, 0.009),
                              sky_zenith=(0.004, 0.005, 0.012), sky_horizon=(0.025, 0.02, 0.018), clouds=0.0, lamps=7.0,
                              windows=0.45, window_power=0.9, auto_exposure=0.22, max_gain=10.0, noise=0.025,
                              shot_noise=0.035, blur=1.1, motion_blur=5, gamma=2.8, cast=(1.0, 0.78, 0.5), jpeg_quality=80)
    assert render.CONDITIONS["night_v1"] == old


def test_a_written_world_records_its_night(tiny_world):
    from semloc.core.synth.world import FORMAT_VERSION

    meta = json.loads((tiny_world / "synthetic.json").read_text())
    assert meta["night_condition"] == "night" and meta["format_version"] == FORMAT_VERSION
