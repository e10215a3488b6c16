"""SuperPoint (DeTone, Malisiewicz & Rabinovich, CVPRW 2018) with the post-processing of the official
magicleap demo frontend (softmax heatmap, confidence threshold, greedy grid NMS, border removal, bilinear
descriptor sampling). Loads `superpoint_v1.pth` (magicleap/SuperPointPretrainedNetwork; academic
non-commercial licence: not shipped with semloc)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from semloc.core.devices import resolve_device
from semloc.core.errors import MissingWeightsError
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import FeatureExtractor
from semloc.core.types import Image, LocalFeatures

OFFICIAL = "https://github.com/magicleap/SuperPointPretrainedNetwork (superpoint_v1.pth)"


class SuperPointNet(nn.Module):
    """VGG-style encoder (8x downsampling) with a 65-channel detector head and a 256-D descriptor head;
    parameter names as the official file (conv1a ... conv4b, convPa/Pb, convDa/Db)."""

    def __init__(self) -> None:
        super().__init__()
        widths = [(1, 64), (64, 64), (64, 64), (64, 64), (64, 128), (128, 128), (128, 128), (128, 128)]
        for name, (i, o) in zip(["1a", "1b", "2a", "2b", "3a", "3b", "4a", "4b"], widths):
            setattr(self, f"conv{name}", nn.Conv2d(i, o, 3, padding=1))
        self.convPa, self.convPb = nn.Conv2d(128, 256, 3, padding=1), nn.Conv2d(256, 65, 1)
        self.convDa, self.convDb = nn.Conv2d(128, 256, 3, padding=1), nn.Conv2d(256, 256, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 1, H, W) grey in [0, 1] -> semi (B, 65, H/8, W/8) logits, desc (B, 256, H/8, W/8) unit norm."""
        for block in ("1", "2", "3", "4"):
            x = F.relu(getattr(self, f"conv{block}a")(x))
            x = F.relu(getattr(self, f"conv{block}b")(x))
            if block != "4":
                x = F.max_pool2d(x, 2, 2)
        semi = self.convPb(F.relu(self.convPa(x)))
        desc = self.convDb(F.relu(self.convDa(x)))
        return semi, desc / torch.norm(desc, p=2, dim=1, keepdim=True)


def heatmap_from_semi(semi: np.ndarray, cell: int = 8) -> np.ndarray:
    """(H, W) keypoint probabilities: softmax over the 65 channels (with the official +1e-5), dustbin
    dropped, 8x8 cells unfolded."""
    dense = np.exp(semi)
    dense = dense / (np.sum(dense, axis=0) + 0.00001)
    hc, wc = semi.shape[1:]
    cells = dense[:-1].transpose(1, 2, 0).reshape(hc, wc, cell, cell)
    return cells.transpose(0, 2, 1, 3).reshape(hc * cell, wc * cell)


def grid_nms(points: np.ndarray, h: int, w: int, radius: int) -> np.ndarray:
    """Greedy NMS on the pixel grid: visit points by decreasing confidence; a point survives unless a
    stronger survivor lies within `radius` (Chebyshev) of it. points (3, N): x, y, conf. Returns the
    survivors (3, M) by decreasing confidence."""
    if points.shape[1] == 0:
        return points
    order = np.argsort(-points[2])
    pts = points[:, order]
    rc = pts[:2].round().astype(int)
    state = np.zeros((h + 2 * radius, w + 2 * radius), np.int8)  # 1 = candidate, -1 = kept, 0 = none
    state[rc[1] + radius, rc[0] + radius] = 1
    owner = np.zeros((h, w), np.int64)
    owner[rc[1], rc[0]] = np.arange(rc.shape[1])
    for x, y in rc.T:
        if state[y + radius, x + radius] == 1:
            state[y : y + 2 * radius + 1, x : x + 2 * radius + 1] = 0
            state[y + radius, x + radius] = -1
    ky, kx = np.nonzero(state == -1)
    kept = pts[:, owner[ky - radius, kx - radius]]
    return kept[:, np.argsort(-kept[2])]


@dataclass(frozen=True)
class SuperPointConf:
    weights: str | None = None     # path to superpoint_v1.pth; None = error with help
    nms_radius: int = 4            # official demo nms_dist
    conf_thresh: float = 0.015     # official demo conf_thresh
    border: int = 4                # keypoints this close to the border are removed
    max_keypoints: int = 0         # keep the strongest N (0 = all, as the demo)
    align_corners: bool = False    # grid_sample: False = the demo on torch >= 1.3 (current), True = torch < 1.3
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.nms_radius < 0 or not 0 <= self.conf_thresh < 1 or self.border < 0:
            raise ValueError("need nms_radius >= 0, 0 <= conf_thresh < 1, border >= 0")


def frontend(net: SuperPointNet, gray: np.ndarray, c: SuperPointConf, device: torch.device):
    """(points (3, N): x, y, conf, descending; descriptors (256, N); heatmap (H, W)) as the official demo."""
    h, w = gray.shape
    with torch.no_grad():
        semi, coarse = net(torch.from_numpy(np.ascontiguousarray(gray, np.float32))[None, None].to(device))
    heat = heatmap_from_semi(semi[0].cpu().numpy())
    ys, xs = np.nonzero(heat >= c.conf_thresh)
    pts = np.stack([xs, ys, heat[ys, xs]]).astype(np.float64)
    pts = grid_nms(pts, h, w, c.nms_radius)
    b = c.border
    keep = (pts[0] >= b) & (pts[0] < w - b) & (pts[1] >= b) & (pts[1] < h - b)
    pts = pts[:, keep]
    if c.max_keypoints:
        pts = pts[:, : c.max_keypoints]
    if pts.shape[1] == 0:
        return pts, np.zeros((coarse.shape[1], 0), np.float32), heat
    grid = torch.from_numpy(pts[:2].copy())
    grid[0] = grid[0] / (w / 2.0) - 1.0
    grid[1] = grid[1] / (h / 2.0) - 1.0
    grid = grid.t().contiguous().view(1, 1, -1, 2).float().to(device)
    desc = F.grid_sample(coarse, grid, align_corners=c.align_corners)[0, :, 0].cpu().numpy()
    return pts, desc / np.linalg.norm(desc, axis=0, keepdims=True), heat


def load_superpoint(path: str | Path) -> SuperPointNet:
    """The network with the weights `path` names: a file, or `official:superpoint` (the weights cache)."""
    from semloc.core.io import weights as official_weights

    if str(path).startswith(official_weights.PREFIX):
        path = official_weights.resolve(path, "features.superpoint.weights")
    path = Path(path)
    if not path.is_file():
        raise MissingWeightsError(f"SuperPoint weight file {path} not found; official file: {OFFICIAL}")
    state = torch.load(path, map_location="cpu", weights_only=True)
    net = SuperPointNet()
    net.load_state_dict(state, strict=True)
    return net.eval()


class SuperPoint(FeatureExtractor):
    Conf = SuperPointConf

    def __init__(self, conf: SuperPointConf | None = None) -> None:
        super().__init__(conf)
        if not self.conf.weights:
            raise MissingWeightsError(f"SuperPoint needs its weights: set features.superpoint.weights=/path/to/superpoint_v1.pth "
                                      f"(published at {OFFICIAL}), or official:superpoint after `semloc weights get=superpoint`")
        self.device = resolve_device(self.conf.device)
        self.net = load_superpoint(self.conf.weights).to(self.device)
        self.kind = "superpoint"

    def extract(self, image: Image) -> LocalFeatures:
        pts, desc, _ = frontend(self.net, image.gray(), self.conf, self.device)
        # the demo's integer pixel positions -> COLMAP convention
        return LocalFeatures(self.kind, pts[:2].T + 0.5, pts[2], desc.T)


@hookimpl
def semloc_register_features(register):
    register("superpoint", SuperPoint)
