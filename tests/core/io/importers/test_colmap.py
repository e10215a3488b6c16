"""A COLMAP model imported with held-out queries."""
from __future__ import annotations

from semloc.core.io import colmap_model
from semloc.core.io.dataset import Dataset

AACHEN = ("data", "kapture_samples", "Aachen-Day-Night")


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


def test_colmap_with_a_query_folder_takes_intrinsics_from_a_list_a_camera_or_exif(shared, tmp_path):
    """import colmap query=DIR: each query's intrinsics from its queries= line, else query_camera=, else its
    EXIF 35 mm focal length by the frame's diagonal (Sceaux's Kodak: 35 mm on a 2832 x 2128 photo gives
    35 * 3542.4 / 43.27 = 2865 px, COLMAP's calibration says 2972); query_gt= becomes the ground truth; a
    photo without any of them is an error naming the options."""
    import cv2
    import numpy as np
    import pytest

    from semloc.cli import main
    from semloc.core.errors import SemlocError
    from semloc.core.io.importers import import_colmap

    root = shared / "data" / "sceaux_castle"
    model = root / "reconstructions_sbcv" / "colmap_example_model_txt"
    full = colmap_model.read_model(model)
    names = sorted(im.name for im in full.images.values())
    qdir = tmp_path / "queries"
    qdir.mkdir()
    for n in names[:2]:
        (qdir / n).symlink_to(root / "images" / n)
    listing = tmp_path / "list.txt"
    listing.write_text(f"{names[1]} PINHOLE 2832 2128 3000 3000 1416 1064\n")
    gt = tmp_path / "gt.txt"
    pose = next(im.cam_from_world for im in full.images.values() if im.name == names[0])
    gt.write_text(f"{names[0]} {' '.join(map(str, pose.qvec))} {' '.join(map(str, pose.tvec))}\n")
    args = ["import", "colmap", f"model={model}", f"images={root / 'images'}", f"query={qdir}", "prefix=['','q/']"]
    assert main([*args, f"queries={listing}", f"query_gt={gt}", f"out={tmp_path / 'a'}"]) == 0
    ds = Dataset.open(tmp_path / "a")
    cams = {q.name: q.camera for q in ds.queries}
    assert sorted(cams) == [f"q/{n}" for n in names[:2]] and len(ds.database) == len(full.images)
    exif = cams[f"q/{names[0]}"]
    assert exif.model == "SIMPLE_PINHOLE" and exif.params[0] == pytest.approx(35 * np.hypot(2832, 2128) / np.hypot(36, 24))
    assert np.allclose(exif.params[1:], [1416, 1064])
    assert cams[f"q/{names[1]}"].model == "PINHOLE" and cams[f"q/{names[1]}"].params[0] == 3000    # the listing wins
    assert list(ds.query_ground_truth()) == [f"q/{names[0]}"]
    assert ds.query_ground_truth()[f"q/{names[0]}"].errors_to(pose)[0] < 1e-9
    assert main([*args, "query_camera=PINHOLE 2832 2128 2900 2900 1416 1064", f"out={tmp_path / 'b'}"]) == 0
    assert {q.camera.params[0] for q in Dataset.open(tmp_path / "b").queries} == {2900}
    cv2.imwrite(str(qdir / "plain.png"), np.zeros((20, 30, 3), np.uint8))      # no EXIF, no camera of its size
    with pytest.raises(SemlocError, match="query plain.png: no intrinsics.*query_camera=.*queries=FILE"):
        import_colmap(model, root / "images", tmp_path / "c", query=qdir)


def test_colmap_queries_listed_under_the_image_folder_as_hloc_lays_them_out(shared, tmp_path):
    """hloc's layout: one image folder, the queries named in queries_with_intrinsics.txt under it; they are
    imported as listed, intrinsics included, and the database is the model's images."""
    from semloc.cli import main

    root = shared / "data" / "sceaux_castle"
    model = root / "reconstructions_sbcv" / "colmap_example_model_txt"
    names = sorted(im.name for im in colmap_model.read_model(model).images.values())
    images = tmp_path / "images"
    (images / "query").mkdir(parents=True)
    for n in names:
        (images / n).symlink_to(root / "images" / n)
    (images / "query" / "night.jpg").symlink_to(root / "images" / names[0])
    listing = tmp_path / "queries_with_intrinsics.txt"
    listing.write_text("query/night.jpg SIMPLE_RADIAL 2832 2128 2970 1416 1064 -0.16\n")
    assert main(["import", "colmap", f"model={model}", f"images={images}", f"queries={listing}", f"out={tmp_path / 'h'}"]) == 0
    ds = Dataset.open(tmp_path / "h")
    assert [(q.name, q.camera.model, float(q.camera.params[0])) for q in ds.queries] == [("query/night.jpg", "SIMPLE_RADIAL", 2970.0)]
    assert sorted(r.name for r in ds.database) == names
