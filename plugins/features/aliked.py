"""ALIKED (Zhao et al., IEEE TIM 2023): kornia's network with the authors' checkpoints `aliked-n16.pth` /
`aliked-n32.pth` (Shiaoming/ALIKED, BSD-3-Clause). Detection as the authors' DKD: keypoints above the score
threshold after NMS (radius 2), sub-pixel refined, at most `max_keypoints`; 128-D unit descriptors (SDDH)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from semloc.core.devices import resolve_device
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import FeatureExtractor
from semloc.core.types import Image, LocalFeatures
from semloc.plugins.features.checkpoints import load_strict, rgb_tensor

MODELS = ("aliked-n16", "aliked-n32")


@dataclass(frozen=True)
class ALIKEDConf:
    weights: str | None = None      # aliked-n16.pth (or official:aliked_n16; n32 likewise); None = error with help
    model: str = "aliked-n16"       # aliked-n16 | aliked-n32 (the file must be that model's)
    max_keypoints: int = 4096       # at most N keypoints (authors' n_limit; 0 = their 5000)
    detection_threshold: float = 0.2   # authors' scores_th
    nms_radius: int = 2             # authors' radius
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {self.model!r}")
        if self.max_keypoints < 0 or self.nms_radius < 1 or not 0 <= self.detection_threshold < 1:
            raise ValueError("need max_keypoints >= 0, nms_radius >= 1, 0 <= detection_threshold < 1")


class ALIKED(FeatureExtractor):
    Conf = ALIKEDConf

    def __init__(self, conf: ALIKEDConf | None = None) -> None:
        super().__init__(conf)
        import kornia.feature as KF

        c = self.conf
        self.device = resolve_device(c.device)
        net = KF.ALIKED(model_name=c.model, max_num_keypoints=c.max_keypoints or 5000,
                        detection_threshold=c.detection_threshold, nms_radius=c.nms_radius)
        self.net = load_strict(net, c.weights, "features.aliked.weights", c.model.replace("-", "_")).to(self.device)
        self.kind = "aliked"

    def extract(self, image: Image) -> LocalFeatures:
        with torch.inference_mode():
            f = self.net(rgb_tensor(image, self.device))[0]
        scores = f.keypoint_scores.cpu().numpy().astype(np.float32)
        order = np.argsort(-scores, kind="stable")
        xy = f.keypoints.cpu().numpy()[order] + 0.5    # pixel centres at integers -> COLMAP's convention
        return LocalFeatures(self.kind, xy, scores[order], f.descriptors.cpu().numpy()[order], image.size)


@hookimpl
def semloc_register_features(register):
    register("aliked", ALIKED)
