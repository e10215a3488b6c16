"""Label maps read from a dataset's `semantics/` folder (segmented offline, or ground truth)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from semloc.core.errors import DatasetError
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import Segmenter
from semloc.core.types import Image, LabelMap


@dataclass(frozen=True)
class LabelFilesConf:
    root: str | None = None   # dataset folder holding semantics/; the pipeline sets it to dataset.path
    folder: str = "semantics" # sub-folder with one uint8 PNG of train ids per image, same relative name
    oracle: bool = True       # these files are ground truth (synthetic world): outputs say "oracle"


class LabelFiles(Segmenter):
    """Reads `<root>/<folder>/<image name with .png>`; no model runs."""

    Conf = LabelFilesConf

    def path_for(self, name: str) -> Path:
        if not self.conf.root:
            raise DatasetError("segmentation=label_files needs segmentation.root=DATASET (the folder holding semantics/)")
        return Path(self.conf.root) / self.conf.folder / Path(name).with_suffix(".png")

    def segment(self, image: Image) -> LabelMap:
        path = self.path_for(image.name)
        if not path.is_file():
            raise DatasetError(f"no label map for {image.name!r}: expected {path} (uint8 PNG of Cityscapes train ids). "
                               "Without label maps: a segmenter (segmentation=deeplabv3plus with its weights), or, for a run "
                               "without semantics, semantic=false localize.drop_dynamic_matches=false (no labels needed)")
        labels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if labels is None or labels.ndim != 2 or labels.dtype != np.uint8:
            raise DatasetError(f"{path} is not a single-channel uint8 PNG of train ids")
        if labels.shape != image.pixels.shape[:2]:
            raise DatasetError(f"{path} is {labels.shape[::-1]} but image {image.name!r} is {image.size}")
        return LabelMap(labels, source="oracle:label_files" if self.conf.oracle else "label_files", oracle=self.conf.oracle)


class NoSegmentation(Segmenter):
    """`segmentation=none`: no segmenter runs and no label file is read; every pixel is void. A map built
    with it keeps its points unlabelled (none is removed as dynamic), so it serves runs without the
    semantic score and without the dynamic-class filter (semantic=false localize.drop_dynamic_matches=false),
    and a run that needs labels refuses it."""

    def path_for(self, name: str) -> None:
        """No label file is read (the map's fingerprint hashes none)."""
        return None

    def segment(self, image: Image) -> LabelMap:
        from semloc.core.labels import VOID

        return LabelMap(np.full(image.pixels.shape[:2], VOID, np.uint8), source="none", oracle=False)


@hookimpl
def semloc_register_segmentation(register):
    register("label_files", LabelFiles)
    register("none", NoSegmentation)
