"""SIFT (Lowe, IJCV 2004) and RootSIFT (Arandjelovic & Zisserman, CVPR 2012) from OpenCV."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import FeatureExtractor
from semloc.core.types import Image, LocalFeatures


@dataclass(frozen=True)
class SIFTConf:
    max_keypoints: int = 8192          # strongest responses kept (0 = all)
    contrast_threshold: float = 0.01   # OpenCV default 0.04; lower keeps the weak contrast of night images
    edge_threshold: float = 10.0       # Lowe's edge-response limit
    n_octave_layers: int = 3           # scales per octave
    sigma: float = 1.6                 # blur of the first octave
    root: bool = False                 # RootSIFT: L1-normalize, then square root (Hellinger kernel)

    def __post_init__(self) -> None:
        if self.max_keypoints < 0:
            raise ValueError(f"max_keypoints must be >= 0, got {self.max_keypoints}")
        if self.contrast_threshold <= 0 or self.edge_threshold <= 0 or self.sigma <= 0:
            raise ValueError("contrast_threshold, edge_threshold and sigma must be > 0")


@dataclass(frozen=True)
class RootSIFTConf(SIFTConf):
    root: bool = True


def root_normalize(desc: np.ndarray) -> np.ndarray:
    """RootSIFT of raw SIFT descriptors (N, 128): sqrt of the L1-normalized vector (unit L2 norm)."""
    desc = desc / np.maximum(np.abs(desc).sum(axis=1, keepdims=True), 1e-12)
    return np.sqrt(desc)


def l2_normalize(desc: np.ndarray) -> np.ndarray:
    return desc / np.maximum(np.linalg.norm(desc, axis=1, keepdims=True), 1e-12)


class SIFT(FeatureExtractor):
    """OpenCV SIFT; keypoints shifted by +0.5 px into COLMAP's pixel convention."""

    Conf = SIFTConf

    def __init__(self, conf: SIFTConf | None = None) -> None:
        super().__init__(conf)
        c = self.conf
        self._sift = cv2.SIFT_create(
            nfeatures=c.max_keypoints,
            nOctaveLayers=c.n_octave_layers,
            contrastThreshold=c.contrast_threshold,
            edgeThreshold=c.edge_threshold,
            sigma=c.sigma,
        )
        self.kind = "rootsift" if c.root else "sift"

    def extract(self, image: Image) -> LocalFeatures:
        gray = cv2.cvtColor(image.pixels, cv2.COLOR_RGB2GRAY)
        kps, desc = self._sift.detectAndCompute(gray, None)
        if not kps:
            return LocalFeatures(self.kind, np.zeros((0, 2)), np.zeros(0), np.zeros((0, 128)))
        xy = np.array([k.pt for k in kps], dtype=np.float32) + 0.5
        scores = np.array([k.response for k in kps], dtype=np.float32)
        order = np.argsort(-scores, kind="stable")
        if self.conf.max_keypoints:
            order = order[: self.conf.max_keypoints]
        desc = desc[order].astype(np.float32)
        desc = root_normalize(desc) if self.conf.root else l2_normalize(desc)
        return LocalFeatures(self.kind, xy[order], scores[order], desc)


class RootSIFT(SIFT):
    Conf = RootSIFTConf


@hookimpl
def semloc_register_features(register):
    register("sift", SIFT)
    register("rootsift", RootSIFT)
