"""XFeat (Potje et al., CVPR 2024): kornia's port with the authors' checkpoint `xfeat.pt`
(verlab/accelerated_features, Apache-2.0). Sparse detection as the authors' `detectAndCompute`: the image
resized to multiples of 32, heatmap NMS (5x5) above the threshold, the `max_keypoints` best by heatmap x
reliability, 64-D unit descriptors. The authors' semi-dense XFeat* (`detectAndComputeDense` with its own
refinement matcher) is not offered: its matches are not keypoint pairs of two stored feature sets."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from semloc.core.devices import resolve_device
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import FeatureExtractor
from semloc.core.types import Image, LocalFeatures
from semloc.plugins.features.checkpoints import load_strict, rgb_tensor


@dataclass(frozen=True)
class XFeatConf:
    weights: str | None = None      # xfeat.pt, or official:xfeat (`semloc weights get=xfeat`); None = error with help
    max_keypoints: int = 4096       # authors' top_k
    detection_threshold: float = 0.05   # authors' detection_threshold
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.max_keypoints < 1 or not 0 <= self.detection_threshold < 1:
            raise ValueError("need max_keypoints >= 1 and 0 <= detection_threshold < 1")


class XFeat(FeatureExtractor):
    Conf = XFeatConf

    def __init__(self, conf: XFeatConf | None = None) -> None:
        super().__init__(conf)
        from kornia.feature.xfeat import XFeat as KXFeat

        c = self.conf
        self.device = resolve_device(c.device)
        self.model = KXFeat(top_k=c.max_keypoints, detection_threshold=c.detection_threshold)
        load_strict(self.model.net, c.weights, "features.xfeat.weights", "xfeat")
        self.model = self.model.eval().to(self.device)
        self.kind = "xfeat"

    def extract(self, image: Image) -> LocalFeatures:
        with torch.inference_mode():
            f = self.model.detectAndCompute(rgb_tensor(image, self.device))[0]
        xy = f["keypoints"].cpu().numpy() + 0.5     # pixel centres at integers -> COLMAP's convention
        return LocalFeatures(self.kind, xy, f["scores"].cpu().numpy(), f["descriptors"].cpu().numpy(), image.size)


@hookimpl
def semloc_register_features(register):
    register("xfeat", XFeat)
