"""DISK (Tyszkiewicz, Fua & Trulls, NeurIPS 2020): kornia's network with the authors' depth-supervised
checkpoint `depth-save.pth` (cvlab-epfl/disk, Apache-2.0; the file kornia's `DISK.from_pretrained("depth")`
would download). Detection as the authors' `detect.py` and kornia: strict local maxima in a window, the
strongest `max_keypoints`, 128-D unit descriptors."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from semloc.core.devices import resolve_device
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import FeatureExtractor
from semloc.core.types import Image, LocalFeatures
from semloc.plugins.features.checkpoints import load_strict, rgb_tensor


@dataclass(frozen=True)
class DISKConf:
    weights: str | None = None      # depth-save.pth, or official:disk (`semloc weights get=disk`); None = error with help
    max_keypoints: int = 4096       # the strongest N local maxima (0 = all)
    window_size: int = 5            # non-maximum suppression window (authors: 5)
    score_threshold: float = 0.0    # a maximum must score strictly above it (authors: 0)
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.max_keypoints < 0 or self.window_size < 1 or self.window_size % 2 == 0:
            raise ValueError("need max_keypoints >= 0 and an odd window_size >= 1")


class DISK(FeatureExtractor):
    Conf = DISKConf

    def __init__(self, conf: DISKConf | None = None) -> None:
        super().__init__(conf)
        import kornia.feature as KF

        self.device = resolve_device(self.conf.device)
        self.net = load_strict(KF.DISK(), self.conf.weights, "features.disk.weights", "disk",
                               unwrap=lambda sd: sd["extractor"]).to(self.device)
        self.kind = "disk"

    def extract(self, image: Image) -> LocalFeatures:
        c = self.conf
        with torch.inference_mode():
            f = self.net(rgb_tensor(image, self.device), n=c.max_keypoints or None, window_size=c.window_size,
                         score_threshold=c.score_threshold, pad_if_not_divisible=True)[0]
        scores = f.detection_scores.cpu().numpy()
        order = np.argsort(-scores, kind="stable")
        # integer pixel centres -> COLMAP's convention (+0.5)
        xy = f.keypoints.cpu().numpy()[order] + 0.5
        return LocalFeatures(self.kind, xy, scores[order], f.descriptors.cpu().numpy()[order], image.size)


@hookimpl
def semloc_register_features(register):
    register("disk", DISK)
