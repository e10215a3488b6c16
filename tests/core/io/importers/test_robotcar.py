"""RobotCar Seasons: no excerpt in ../shared/data, so a tiny dataset in the layout and line formats its readme documents."""
from __future__ import annotations

import cv2
import numpy as np

from semloc.core.io import importers, nvm
from semloc.core.io.dataset import Dataset

AACHEN = ("data", "kapture_samples", "Aachen-Day-Night")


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
    assert {q.name: q.condition for q in ds.queries} == {"dawn/left/1418721355640054.jpg": "dawn",
                                                         "night/rear/1418235223450115.jpg": "night"}
    assert ds.queries[1].camera.params[2] == 508.2
