from __future__ import annotations

import cv2
import numpy as np
import pytest

import semloc
from semloc.core.errors import DatasetError
from semloc.core.types import Image


def test_reads_label_png_and_flags_oracle(tmp_path):
    labels = np.random.default_rng(0).integers(0, 19, size=(6, 8)).astype(np.uint8)
    (tmp_path / "semantics" / "query" / "night").mkdir(parents=True)
    cv2.imwrite(str(tmp_path / "semantics" / "query" / "night" / "0001.png"), labels)
    seg = semloc.create("segmentation", "label_files", root=str(tmp_path))
    out = seg.segment(Image("query/night/0001.jpg", np.zeros((6, 8, 3), np.uint8)))
    assert np.array_equal(out.labels, labels) and out.oracle and out.source.startswith("oracle")
    with pytest.raises(DatasetError, match="no label map for 'query/night/0002.jpg'"):
        seg.segment(Image("query/night/0002.jpg", np.zeros((6, 8, 3), np.uint8)))
    with pytest.raises(DatasetError, match="is \\(8, 6\\) but image"):
        seg.segment(Image("query/night/0001.jpg", np.zeros((7, 8, 3), np.uint8)))


def test_needs_root():
    with pytest.raises(DatasetError, match="segmentation.root="):
        semloc.create("segmentation", "label_files").segment(Image("a.png", np.zeros((2, 2, 3), np.uint8)))
