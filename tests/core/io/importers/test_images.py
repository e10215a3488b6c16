"""An image folder without poses: the errors name the input and the fix."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core.errors import DatasetError
from semloc.core.io import importers

AACHEN = ("data", "kapture_samples", "Aachen-Day-Night")


def test_import_images_errors_name_the_input_and_the_fix(tmp_path, capsys):
    """`semloc import images`: the camera string is COLMAP's cameras.txt line without the id; a missing or
    empty image folder, a bad camera and a missing images= are one-line reasons."""
    from semloc.cli import main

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
