"""LightGlue (Lindenberger, Sarlin & Pollefeys, ICCV 2023): kornia's network with the authors' released
weights for DISK and ALIKED (`disk_lightglue.pth`, `aliked_lightglue.pth`, cvg/LightGlue release
v0.1_arxiv, Apache-2.0; `semloc weights get=disk_lightglue`). A matcher of one feature kind: choose it per
kind (`features.disk.matcher={name: lightglue, features: disk}`), so a hybrid can match SIFT by mutual
nearest neighbours and DISK by LightGlue in the same query.

It checks the descriptor size (128-D) but cannot tell DISK's from ALIKED's or R2D2's descriptors: name
`features:` for the kind you match. Keypoints are normalized by their image's size
(LocalFeatures.image_size), as the authors' code does.
Adaptive depth (early stopping) and width (point pruning) are the authors' options; on the CPU pruning
runs at any keypoint count (the authors' threshold there is -1, kornia keeps it)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from semloc.core.devices import resolve_device
from semloc.core.errors import SemlocError
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import Matcher
from semloc.core.types import LocalFeatures, Matches
from semloc.plugins.features.checkpoints import load_strict

#: the feature kinds with released LightGlue weights here, and their descriptor size
FEATURES = {"disk": 128, "aliked": 128}


@dataclass(frozen=True)
class LightGlueConf:
    features: str = "disk"            # whose weights: disk | aliked
    weights: str | None = None        # disk_lightglue.pth / aliked_lightglue.pth, or official:<features>_lightglue
    depth_confidence: float = 0.95    # early stopping (authors' default; -1 = off)
    width_confidence: float = 0.99    # point pruning (authors' default; -1 = off)
    filter_threshold: float = 0.1     # a match needs this matching score (authors' default)
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.features not in FEATURES:
            raise ValueError(f"features must be one of {sorted(FEATURES)} (released LightGlue weights), got {self.features!r}")
        if not 0 <= self.filter_threshold < 1:
            raise ValueError("filter_threshold must be in [0, 1)")


def rename_layers(state: dict, n_layers: int = 9) -> dict:
    """The released files name the attention blocks `self_attn.i` / `cross_attn.i`; the network (the authors'
    current code, kornia) has them under `transformers.i` (the authors' loader renames them the same way)."""
    for i in range(n_layers):
        state = {k.replace(f"self_attn.{i}", f"transformers.{i}.self_attn").replace(f"cross_attn.{i}", f"transformers.{i}.cross_attn"): v
                 for k, v in state.items()}
    return state


class LightGlue(Matcher):
    Conf = LightGlueConf

    def __init__(self, conf: LightGlueConf | None = None) -> None:
        super().__init__(conf)
        import kornia.feature as KF

        c = self.conf
        self.device = resolve_device(c.device)
        net = KF.LightGlue(features=None, input_dim=FEATURES[c.features], depth_confidence=c.depth_confidence,
                           width_confidence=c.width_confidence, filter_threshold=c.filter_threshold)
        # Not in the files, and ignored as the authors' loader ignores them: `confidence_thresholds`, a buffer the
        # network computes from its depth; `log_assignment.*.r` (the DISK file only), an unused leftover tensor.
        self.net = load_strict(net, c.weights, "matcher.weights", f"{c.features}_lightglue", unwrap=rename_layers,
                               ignore=("confidence_thresholds", *(f"log_assignment.{i}.r" for i in range(9))))
        self.net = self.net.to(self.device)

    def _image(self, f: LocalFeatures, which: str) -> dict:
        if f.image_size is None:
            raise SemlocError(f"LightGlue needs the {which} features' image size: they were stored without one "
                              "(a map built before image sizes were recorded): rebuild the map's features part")
        if f.dim != FEATURES[self.conf.features]:
            raise SemlocError(f"LightGlue for {self.conf.features} takes {FEATURES[self.conf.features]}-D descriptors, "
                              f"got {f.kind} ({f.dim}-D): choose matcher.features for this kind")
        kp = torch.from_numpy(np.asarray(f.keypoints, np.float32) - 0.5)   # COLMAP -> pixel centres at integers
        return {"keypoints": kp[None].to(self.device), "descriptors": torch.from_numpy(np.array(f.descriptors))[None].to(self.device),
                "image_size": torch.tensor([f.image_size], dtype=torch.float32, device=self.device)}

    def match(self, feats_q: LocalFeatures, feats_db: LocalFeatures) -> Matches:
        if len(feats_q) == 0 or len(feats_db) == 0:
            return Matches(np.zeros((0, 2)), np.zeros(0))
        with torch.inference_mode():
            out = self.net({"image0": self._image(feats_q, "query"), "image1": self._image(feats_db, "database")})
        pairs = out["matches"][0].cpu().numpy()
        scores = out["scores"][0].float().cpu().numpy()
        order = np.argsort(pairs[:, 0], kind="stable")
        return Matches(pairs[order], scores[order])


@hookimpl
def semloc_register_matcher(register):
    register("lightglue", LightGlue)
