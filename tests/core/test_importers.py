"""Importers on real published samples (../shared/data): kapture, COLMAP, NVM (Aachen v1.0, VisualSFM).

RobotCar Seasons and Extended CMU Seasons have no excerpt in ../shared/data: their tests write a tiny
dataset in the layout and line formats the datasets' readmes document."""
from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from semloc.core import colmap_model, dataset, importers, nvm
from semloc.core.dataset import Dataset
from semloc.core.errors import DatasetError
from semloc.core.types import Pose

AACHEN = ("data", "kapture_samples", "Aachen-Day-Night")


def test_kapture_and_colmap_versions_of_maupertuis_agree(shared, tmp_path):
    root = shared / "data" / "kapture_samples" / "maupertuis"
    a = Dataset.open(importers.import_kapture(root / "kapture", tmp_path / "k"))
    b = Dataset.open(importers.import_colmap(root / "colmap" / "reconstruction", root / "colmap" / "images", tmp_path / "c"))
    ra, rb = {r.name: r for r in a.database}, {r.name: r for r in b.database}
    assert set(ra) == set(rb) == {"00.jpg", "01.jpg", "02.jpg", "03.jpg"}
    for name in ra:
        ca, cb = ra[name].camera, rb[name].camera
        assert (ca.model, ca.width, ca.height) == (cb.model, cb.width, cb.height) and np.array_equal(ca.params, cb.params)
        np.testing.assert_allclose(ra[name].cam_from_world.matrix, rb[name].cam_from_world.matrix, atol=1e-9)
        assert a.image(name).pixels.shape == (1079, 1919, 3)
    assert len(b.model.xyz) > 0   # the COLMAP import keeps its 3D points


def test_virtual_gallery_rig_poses_and_query_ground_truth(shared, tmp_path):
    root = shared / "data" / "virtual_gallery_tutorial"
    ds = Dataset.open(importers.import_kapture(root / "mapping", tmp_path, root / "query", prefix=("mapping/", "query/")))
    assert len(ds.database) == 12 and len(ds.queries) == 4 and len(ds.query_ground_truth()) == 4
    by = {r.name: r for r in ds.database}
    c0 = by["mapping/training/gallery_light1_loop1/frames/rgb/camera_0/rgb_00223.jpg"].cam_from_world
    c1 = by["mapping/training/gallery_light1_loop1/frames/rgb/camera_1/rgb_00223.jpg"].cam_from_world
    # two cameras of a ring rig of radius 0.1 m, 60 degrees apart: 0.1 m between centres, 60 degrees between axes
    np.testing.assert_allclose(np.linalg.norm(c0.center - c1.center), 0.1, atol=1e-6)
    np.testing.assert_allclose(np.degrees(np.arccos(c0.R[2] @ c1.R[2])), 60.0, atol=1e-4)
    q = ds.queries[0]
    assert q.camera.model == "PINHOLE" and ds.image(q.name).pixels.shape == (1080, 1920, 3)


def test_submission_names_are_the_benchmarks(shared, tmp_path):
    """poses.txt keeps the dataset's names (query/day/nexus4/IMG_....jpg); the submission file names each
    query as its benchmark's upload page does: Aachen by file name (hloc's localize_sfm writes
    q.split('/')[-1]), RobotCar by camera/file name (prepend_camera_name)."""
    lst = shared.joinpath(*AACHEN) / "queries" / "day_time_queries_with_intrinsics.txt"
    queries = dataset.read_queries(lst)
    assert len(queries) == 4
    poses = {q.name: Pose.identity() for q in queries}
    dataset.write_submission(tmp_path / "sub.txt", poses, "aachen")
    lines = (tmp_path / "sub.txt").read_text().splitlines()
    assert [l.split()[0] for l in lines] == [os.path.basename(q.name) for q in queries]
    assert all(len(l.split()) == 8 for l in lines)
    assert dataset.submission_name("night/rear/1418235223450115.jpg", "robotcar") == "rear/1418235223450115.jpg"
    with pytest.raises(DatasetError, match="share the submission name"):
        dataset.write_submission(tmp_path / "x.txt", {"a/x.jpg": Pose.identity(), "b/x.jpg": Pose.identity()}, "aachen")
    with pytest.raises(DatasetError, match="unknown benchmark"):
        dataset.submission_name("x.jpg", "7scenes")


def _kapture_tracks(root):
    """{point index: sorted (image, x, y)} of a kapture reconstruction (observations + keypoints)."""
    rec = root / "reconstruction"
    kpts = {}
    for f in (rec / "keypoints" / "sift").rglob("*.kpt"):
        kpts[f.relative_to(rec / "keypoints" / "sift").as_posix()[:-4]] = np.fromfile(f, np.float64).reshape(-1, 2)
    out = {}
    for r in importers._rows(rec / "observations.txt"):
        pairs = r[2:]
        out[int(r[0])] = sorted((pairs[i], *np.round(kpts[pairs[i]][int(pairs[i + 1])], 3)) for i in range(0, len(pairs), 2))
    return out


def test_aachen_v10_nvm_import_agrees_with_the_kapture_version_of_the_excerpt(shared, tmp_path):
    root = shared.joinpath(*AACHEN)
    ds = Dataset.open(importers.import_aachen(root, tmp_path / "a"))
    kap = {im.name: im for im in importers.read_kapture(root / "kapture" / "training")}
    db = {r.name: r for r in ds.database}
    assert set(db) == set(kap) == {"db/1045.jpg", "db/4446.jpg", "db/1135.jpg"}
    for name, r in db.items():
        k = kap[name]
        assert (r.camera.model, r.camera.width, r.camera.height) == (k.camera.model, k.camera.width, k.camera.height)
        np.testing.assert_allclose(r.camera.params, k.camera.params, rtol=1e-6)
        np.testing.assert_allclose(r.cam_from_world.matrix, k.cam_from_world.matrix, atol=1e-5)
        assert ds.image(name).pixels.shape[:2] == (r.camera.height, r.camera.width)
    kxyz = np.loadtxt(root / "kapture" / "training" / "reconstruction" / "points3d.txt", delimiter=",")
    np.testing.assert_allclose(ds.model.xyz, kxyz[:, :3], atol=1e-6)
    np.testing.assert_array_equal(ds.model.rgb, kxyz[:, 3:].astype(np.uint8))
    # every observation keeps its image and pixel measurement
    names = {iid: im.name for iid, im in ds.model.images.items()}
    ours = {k: sorted((names[int(i)], *np.round(ds.model.images[int(i)].points2d[int(j)], 3)) for i, j in track)
            for k, track in enumerate(ds.model.tracks)}
    assert ours == _kapture_tracks(root / "kapture" / "training")
    # queries keep the list's names, intrinsics, and their condition from the list's file name
    assert [q.name for q in ds.queries] == [q.name for q in dataset.read_queries(root / "queries" / "day_time_queries_with_intrinsics.txt")]
    assert {q.condition for q in ds.queries} == {"day"}
    assert ds.queries[2].camera.model == "SIMPLE_RADIAL" and ds.queries[2].camera.width == 1024


def _aachen_copy(root, tmp_path, nvm_file=None):
    """An Aachen layout in tmp_path linking to the excerpt's images and queries."""
    out = tmp_path / "aachen"
    (out / "3D-models").mkdir(parents=True)
    for sub in ("images_upright", "queries"):
        os.symlink(root / sub, out / sub)
    if nvm_file is not None:
        os.symlink(nvm_file, out / "3D-models" / "aachen_cvpr2018_db.nvm")
    return out


def test_multi_model_nvm_reads_each_model_in_its_own_indices(shared, tmp_path):
    root = shared.joinpath(*AACHEN)
    models = nvm.read_nvm(root / "3D-models" / "aachen_two_parts.nvm")
    assert [len(m.cameras) for m in models] == [2, 1] and [len(m.xyz) for m in models] == [3, 2]
    assert models[1].cameras[0].name == "db/1135.jpg" and all((t[:, 0] == 0).all() for t in models[1].tracks)
    src = _aachen_copy(root, tmp_path, root / "3D-models" / "aachen_two_parts.nvm")
    ds = Dataset.open(importers.import_aachen(src, tmp_path / "b", "1.0", nvm_model=1))
    assert [r.name for r in ds.database] == ["db/1135.jpg"] and len(ds.model.xyz) == 2
    with pytest.raises(DatasetError, match="holds 2 model"):
        importers.import_aachen(src, tmp_path / "c", "1.0", nvm_model=2)
    (tmp_path / "bad.nvm").write_text("NVM_V3\n\n2\ndb/1045.jpg 1084.59 1 0 0\n")
    with pytest.raises(DatasetError, match="malformed NVM"):
        nvm.read_nvm(tmp_path / "bad.nvm")


def test_aachen_v11_reads_the_colmap_model(shared, tmp_path):
    root = shared.joinpath(*AACHEN)
    v10 = Dataset.open(importers.import_aachen(root, tmp_path / "v10"))
    src = _aachen_copy(root, tmp_path)
    colmap_model.write_binary(v10.model, src / "3D-models" / "aachen_v_1_1")
    v11 = Dataset.open(importers.import_aachen(src, tmp_path / "v11"))      # auto: the v1.1 folder exists
    for a, b in zip(v10.database, v11.database):
        assert a.name == b.name and np.array_equal(a.camera.params, b.camera.params)
        np.testing.assert_allclose(a.cam_from_world.matrix, b.cam_from_world.matrix, atol=1e-12)
    with pytest.raises(DatasetError, match="aachen_v_1_1 is missing"):
        importers.import_aachen(root, tmp_path / "x", "1.1")


def test_visualsfm_nvm_conventions_reproject_the_sceaux_points(shared):
    """Measurements are pixels from the top-left corner and k' = -k: the VisualSFM example of Sceaux
    reprojects through the imported COLMAP cameras with a sub-pixel median error."""
    root = shared / "data" / "sceaux_castle"
    m = nvm.read_nvm(root / "reconstructions_sbcv" / "VisualSFM_example.nvm")[0]
    cams = {}
    for c in m.cameras:
        h, w = cv2.imread(str(root / c.name), cv2.IMREAD_GRAYSCALE).shape
        cams[c.name] = nvm.nvm_camera(c, w, h)
    model = nvm.to_colmap(m, cams)
    err = []
    for k, track in enumerate(model.tracks):
        for iid, j in track:
            im = model.images[int(iid)]
            uv = model.cameras[im.camera_id].project(im.cam_from_world.transform(model.xyz[k][None]))[0]
            err.append(np.linalg.norm(uv - im.points2d[int(j)]))
    print(f"\nSceaux NVM: {len(err)} observations, median reprojection {np.median(err):.2f} px")
    assert len(err) > 30000 and np.median(err) < 1.0


def _jpg(path, w=64, h=48):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((h, w, 3), 128, np.uint8))


def test_robotcar_seasons_layout(shared, tmp_path):
    root = tmp_path / "robotcar"
    for side, (cx, cy) in {"left": (502.5, 490.3), "right": (500.1, 511.5), "rear": (508.2, 498.2)}.items():
        (root / "intrinsics").mkdir(parents=True, exist_ok=True)
        (root / "intrinsics" / f"{side}_intrinsics.txt").write_text(f"fx 400.000000\nfy 400.000000\ncx {cx}\ncy {cy}\n")
    # the excerpt's NVM with RobotCar's names (./overcast-reference/<camera>/<timestamp>.png)
    text = (shared.joinpath(*AACHEN) / "3D-models" / "aachen_cvpr2018_db.nvm").read_text()
    ren = {"db/1045.jpg": "./overcast-reference/rear/1417176458999821.png", "db/4446.jpg": "./overcast-reference/left/1417176459000000.png",
           "db/1135.jpg": "./overcast-reference/right/1417176459100000.png"}
    for a, b in ren.items():
        text = text.replace(a, b)
    (root / "3D-models" / "all-merged").mkdir(parents=True)
    (root / "3D-models" / "all-merged" / "all.nvm").write_text(text)
    for b in ren.values():
        _jpg(root / "images" / b[2:].replace(".png", ".jpg"))
    _jpg(root / "images" / "night" / "rear" / "1418235223450115.jpg")
    _jpg(root / "images" / "dawn" / "left" / "1418721355640054.jpg")
    ds = Dataset.open(importers.import_robotcar(root, tmp_path / "out"))
    names = [r.name for r in ds.database]
    assert names == ["overcast-reference/rear/1417176458999821.jpg", "overcast-reference/left/1417176459000000.jpg",
                     "overcast-reference/right/1417176459100000.jpg"]
    rear = ds.database[0].camera
    assert rear.model == "PINHOLE" and (rear.width, rear.height) == (1024, 1024) and np.allclose(rear.params, [400, 400, 508.2, 498.2])
    c = nvm.read_nvm(root / "3D-models" / "all-merged" / "all.nvm")[0].cameras[0]
    np.testing.assert_allclose(ds.database[0].cam_from_world.center, [738.038, -6.17486, -41.8371], atol=1e-6)
    assert np.allclose(ds.database[0].cam_from_world.qvec, c.cam_from_world.qvec)
    assert {q.name: q.condition for q in ds.queries} == {"dawn/left/1418721355640054.jpg": "dawn", "night/rear/1418235223450115.jpg": "night"}
    assert ds.queries[1].camera.params[2] == 508.2


def test_extended_cmu_seasons_slice(tmp_path):
    root = tmp_path / "cmu"
    sl = root / "slice2"
    (sl / "camera-poses").mkdir(parents=True)
    (root / "intrinsics.txt").write_text(
        "# Camera ID, model, width, height, fx fy cx cy k1 k2 p1 p2\n"
        "c0 OPENCV 1024 768 868.993378 866.063001 525.942323 420.042529 -0.399431 0.188924 0.000153 0.000571\n"
        "c1 OPENCV 1024 768 873.382641 876.489513 529.324138 397.272397 -0.397066 0.181925 0.000176 -0.000579\n")
    db_line = "img_00122_c0_1303398475046031us.jpg 0.636779 0.569692 0.379586 -0.354792 -85.392177 55.210379 -2.980700"
    (sl / "ground-truth-database-images-slice2.txt").write_text(db_line + "\n")
    queries = ["img_01234_c1_1287503834101237us.jpg", "img_01235_c0_1287503834101300us.jpg"]
    (sl / "test-images-slice2.txt").write_text("\n".join(queries) + "\n")
    (sl / "camera-poses" / "slice2_query.txt").write_text(f"{queries[0]} 1 0 0 0 1.0 2.0 3.0\n")
    _jpg(sl / "database" / db_line.split()[0])
    for q in queries:
        _jpg(sl / "query" / q)
    ds = Dataset.open(importers.import_cmu(root, 2, tmp_path / "out"))
    (r,) = ds.database
    assert r.name == "database/img_00122_c0_1303398475046031us.jpg" and r.camera.model == "OPENCV"
    np.testing.assert_allclose(r.cam_from_world.center, [-85.392177, 55.210379, -2.980700], atol=1e-9)
    q = np.array([0.636779, 0.569692, 0.379586, -0.354792])
    np.testing.assert_allclose(r.cam_from_world.qvec, q / np.linalg.norm(q), atol=1e-12)
    assert [(x.name, x.condition, x.camera.params[0]) for x in ds.queries] == [
        ("query/" + queries[0], "urban", 873.382641), ("query/" + queries[1], "urban", 868.993378)]
    gt = ds.query_ground_truth()
    assert list(gt) == ["query/" + queries[0]] and np.allclose(gt["query/" + queries[0]].center, [1, 2, 3])
    assert importers.cmu_region(12) == "suburban" and importers.cmu_region(20) == "park"
    assert dataset.submission_name("query/" + queries[0], "cmu") == queries[0]
    with pytest.raises(DatasetError, match="does not name a camera"):
        (sl / "test-images-slice2.txt").write_text("img_1_c7_1us.jpg\n")
        importers.import_cmu(root, 2, tmp_path / "out2")


def test_import_images_errors_name_the_input_and_the_fix(tmp_path, capsys):
    """`semloc import images`: the camera string is COLMAP's cameras.txt line without the id; a missing or
    empty image folder, a bad camera and a missing images= are one-line reasons."""
    from semloc.cli import main
    from semloc.core import importers
    from semloc.core.errors import DatasetError

    cam = importers.parse_camera("PINHOLE 640 480 500 501 320 240")
    assert (cam.model, cam.width, cam.height) == ("PINHOLE", 640, 480)
    np.testing.assert_allclose(cam.params, [500, 501, 320, 240])
    with pytest.raises(DatasetError, match="e.g. 'PINHOLE 640 480"):
        importers.parse_camera("PINHOLE 640")
    with pytest.raises(DatasetError, match="is missing"):
        importers.import_images(tmp_path / "nowhere", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="holds no images"):
        importers.import_images(tmp_path / "empty", tmp_path / "out")
    assert main(["import", "images", f"out={tmp_path / 'out'}"]) == 2
    assert "format=images needs images=DIR" in capsys.readouterr().err
    assert main(["import", "images", f"images={tmp_path / 'empty'}", "camera=FISHEYE 1 2", f"out={tmp_path / 'out'}"]) == 2
    assert "camera 'FISHEYE 1 2'" in capsys.readouterr().err


def test_imc_ground_truth_imports_with_a_held_out_query(shared, tmp_path):
    """hloc's Sacre Coeur with its Image Matching Challenge calibration files: 10 photos at their poses; one
    held out becomes a query with its pose as ground truth. SOURCE.md's check: the median distance between
    camera centres is about 6.8 units."""
    root = shared / "data" / "hloc_sacre_coeur"
    held = "02928139_3448003521.jpg"
    out = importers.import_imc(root / "ground_truth", root / "mapping", tmp_path / "sc", holdout=[held])
    ds = Dataset.open(out)
    assert len(ds.database) == 9 and [q.name for q in ds.queries] == [held]
    centres = np.array([r.cam_from_world.center for r in ds.database] + [ds.query_ground_truth()[held].center])
    d = np.linalg.norm(centres[:, None] - centres[None], axis=-1)[np.triu_indices(10, 1)]
    assert 5.5 < np.median(d) < 8.0
    q = ds.queries[0].camera
    assert (q.model, q.width, q.height) == ("PINHOLE", *cv2.imread(str(root / "mapping" / held)).shape[1::-1])
    assert np.allclose(q.params, [1238.80078, 1238.80078, 390.0, 531.5], atol=1e-3)     # K of its file, printed by h5py
    with pytest.raises(DatasetError, match="not images of the model"):
        importers.import_imc(root / "ground_truth", root / "mapping", tmp_path / "x", holdout=["nope.jpg"])
    with pytest.raises(DatasetError, match="no calibration_"):
        importers.import_imc(root / "mapping", root / "mapping", tmp_path / "y")


def test_colmap_holdout_makes_queries_and_drops_the_points(shared, tmp_path):
    from semloc.cli import main

    root = shared / "data" / "sceaux_castle"
    model = root / "reconstructions_sbcv" / "colmap_example_model_txt"
    full = colmap_model.read_model(model)
    held = sorted(im.name for im in full.images.values())[3]
    assert main(["import", "colmap", f"model={model}", f"images={root / 'images'}", f"holdout=[{held}]",
                 f"out={tmp_path / 'sx'}"]) == 0
    ds = Dataset.open(tmp_path / "sx")
    assert len(ds.database) == len(full.images) - 1 and [q.name for q in ds.queries] == [held]
    want = next(im.cam_from_world for im in full.images.values() if im.name == held)
    assert ds.query_ground_truth()[held].errors_to(want)[0] < 1e-9
    assert len(colmap_model.read_model(tmp_path / "sx" / "sparse").xyz) == 0      # no point saw the query for us
