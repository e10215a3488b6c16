"""D2-Net (Dusmanu et al., CVPR 2019): VGG16 up to conv4_3 as a joint detector-descriptor.

Layout of the official checkpoints (`d2_tf.pth`, `d2_ots.pth`: `ckpt['model']`, keys
`dense_feature_extraction.model.{0,2,5,7,10,12,14,17,19,21}.*`), caffe-style preprocessing, the official
test-time extraction (hard detection: channel-wise and 3x3 spatial maximum with an edge test, sub-pixel
refinement from the local Hessian, multiscale pyramid 0.5/1/2 with summed feature maps and banned
regions) and its max-size rules; the training-time soft-detection score is `soft_detection_score`.
Weights: mihaidusmanu/d2-net (Clear BSD), not shipped with semloc.
"""
from __future__ import annotations

from dataclasses import dataclass, field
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

OFFICIAL = "https://github.com/mihaidusmanu/d2-net (d2_tf.pth, d2_ots.pth; download links in its README)"
CAFFE_MEAN_BGR = (103.939, 116.779, 123.68)


def vgg16_conv4_3() -> nn.Sequential:
    """torchvision vgg16 `features` up to conv4_3, with D2-Net's changes: the third pooling is a 2x2
    average pooling of stride 1 and conv4_x are dilated by 2 (so the output stride is 4)."""
    c = lambda i, o, d=1: nn.Conv2d(i, o, 3, padding=d, dilation=d)  # noqa: E731
    r = lambda: nn.ReLU(inplace=True)  # noqa: E731
    return nn.Sequential(
        c(3, 64), r(), c(64, 64), r(), nn.MaxPool2d(2, stride=2),
        c(64, 128), r(), c(128, 128), r(), nn.MaxPool2d(2, stride=2),
        c(128, 256), r(), c(256, 256), r(), c(256, 256), r(), nn.AvgPool2d(2, stride=1),
        c(256, 512, 2), r(), c(512, 512, 2), r(), c(512, 512, 2),
    )


class DenseFeatureExtraction(nn.Module):
    def __init__(self, use_relu: bool = True) -> None:
        super().__init__()
        self.model = vgg16_conv4_3()
        self.use_relu = use_relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.model(x)
        return F.relu(x) if self.use_relu else x


class D2NetModel(nn.Module):
    """Holds the parameters under the official names (`dense_feature_extraction.model.N`)."""

    def __init__(self, use_relu: bool = True) -> None:
        super().__init__()
        self.dense_feature_extraction = DenseFeatureExtraction(use_relu)


def soft_detection_score(fmap: torch.Tensor, local_max_size: int = 3) -> torch.Tensor:
    """The training-time soft-detection score (eq. 3-5 of the paper) of feature maps (B, C, H, W):
    softmax-like local maximum score times the ratio to the channel-wise maximum, max over channels,
    normalized to sum 1 per image. Returns (B, H, W)."""
    b = fmap.shape[0]
    x = F.relu(fmap)
    peak = x.reshape(b, -1).max(1)[0].view(b, 1, 1, 1)
    e = torch.exp(x / peak)
    pad = local_max_size // 2
    sum_exp = local_max_size**2 * F.avg_pool2d(F.pad(e, [pad] * 4, mode="constant", value=1.0), local_max_size, stride=1)
    alpha = e / sum_exp
    beta = x / x.max(1, keepdim=True)[0]
    score = (alpha * beta).max(1)[0]
    return score / score.reshape(b, -1).sum(1).view(b, 1, 1)


def _hessian(fmap: torch.Tensor):
    """Second derivatives (dii, dij, djj) per channel by finite differences (i = rows, j = columns)."""
    ki = torch.tensor([[0, 1.0, 0], [0, -2, 0], [0, 1, 0]])
    kij = torch.tensor([[0.25, 0, -0.25], [0, 0, 0], [-0.25, 0, 0.25]])
    kj = ki.t()
    c = fmap.shape[1]
    conv = lambda k: F.conv2d(fmap, k.view(1, 1, 3, 3).repeat(c, 1, 1, 1).to(fmap), padding=1, groups=c)  # noqa: E731
    return conv(ki), conv(kij), conv(kj)


def hard_detections(fmap: torch.Tensor, edge_threshold: float = 5.0) -> torch.Tensor:
    """(B, C, H, W) bool: channel-wise maximum, 3x3 spatial maximum, and not on an edge
    (tr^2/det < (r+1)^2/r of the Hessian)."""
    depth_max = fmap == fmap.max(1, keepdim=True)[0]
    local_max = fmap == F.max_pool2d(fmap, 3, stride=1, padding=1)
    dii, dij, djj = _hessian(fmap)
    det = dii * djj - dij * dij
    tr = dii + djj
    del dii, dij, djj
    thr = (edge_threshold + 1) ** 2 / edge_threshold
    not_edge = (tr * tr / det <= thr) & (det > 0)
    return depth_max & local_max & not_edge


def subpixel_displacements(fmap: torch.Tensor) -> torch.Tensor:
    """(B, 2, C, H, W) Newton step -H^-1 g of each channel (rows, then columns)."""
    dii, dij, djj = _hessian(fmap)
    det = dii * djj - dij * dij
    inv_ii, inv_ij, inv_jj = djj / det, -dij / det, dii / det
    kd = torch.tensor([[0, -0.5, 0], [0, 0, 0], [0, 0.5, 0]])
    c = fmap.shape[1]
    conv = lambda k: F.conv2d(fmap, k.view(1, 1, 3, 3).repeat(c, 1, 1, 1).to(fmap), padding=1, groups=c)  # noqa: E731
    di, dj = conv(kd), conv(kd.t())
    step_i = -(inv_ii * di + inv_ij * dj)
    step_j = -(inv_ij * di + inv_jj * dj)
    return torch.stack([step_i, step_j], 1)


def interpolate_features(pos: torch.Tensor, fmap: torch.Tensor):
    """Bilinear descriptors (C, N) at feature-map positions pos (2, N) (rows, columns); positions whose
    four neighbours fall outside are dropped. Returns (descriptors, positions kept, kept indices)."""
    _, h, w = fmap.shape
    i, j = pos[0], pos[1]
    i0, j0 = torch.floor(i).long(), torch.floor(j).long()
    ok = (i0 >= 0) & (j0 >= 0) & (i0 + 1 < h) & (j0 + 1 < w)
    ids = torch.nonzero(ok).reshape(-1)
    i, j, i0, j0 = i[ids], j[ids], i0[ids], j0[ids]
    di, dj = i - i0.float(), j - j0.float()
    d = ((1 - di) * (1 - dj) * fmap[:, i0, j0] + (1 - di) * dj * fmap[:, i0, j0 + 1]
         + di * (1 - dj) * fmap[:, i0 + 1, j0] + di * dj * fmap[:, i0 + 1, j0 + 1])
    return d, torch.stack([i, j]), ids


def caffe_preprocess(rgb: np.ndarray) -> torch.Tensor:
    """RGB uint8 (H, W, 3) -> (1, 3, H, W) BGR minus the ImageNet caffe means (VGG's training input)."""
    bgr = rgb[..., ::-1].astype(np.float32) - np.array(CAFFE_MEAN_BGR, np.float32)
    return torch.from_numpy(np.ascontiguousarray(bgr.transpose(2, 0, 1)))[None]


@torch.no_grad()
def process_multiscale(image: torch.Tensor, net: DenseFeatureExtraction, scales=(0.5, 1.0, 2.0), edge_threshold: float = 5.0):
    """Keypoints (N, 3: row, column, 1/scale) in input pixels, scores (N,), descriptors (N, 512), as the
    official test-time pyramid: feature maps of coarser levels are added (upsampled) to finer ones, and
    pixels detected at a coarser level are banned at the finer levels."""
    _, _, h0, w0 = image.shape
    kps, scs, descs = [], [], []
    prev, banned = None, None
    for level, scale in enumerate(scales):
        img = F.interpolate(image, scale_factor=scale, mode="bilinear", align_corners=True)
        hl, wl = img.shape[2:]
        fmap = net(img)
        _, _, h, w = fmap.shape
        if prev is not None:
            fmap = fmap + F.interpolate(prev, size=[h, w], mode="bilinear", align_corners=True)
        det = hard_detections(fmap, edge_threshold)
        if banned is not None:
            banned = F.interpolate(banned.float(), size=[h, w]).bool()
            det = det & ~banned
            banned = banned | det.any(1, keepdim=True)
        else:
            banned = det.any(1, keepdim=True)
        pos = torch.nonzero(det[0]).t()  # (3, N): channel, row, column
        disp = subpixel_displacements(fmap)[0]
        di, dj = disp[0, pos[0], pos[1], pos[2]], disp[1, pos[0], pos[1], pos[2]]
        keep = (di.abs() < 0.5) & (dj.abs() < 0.5)
        pos = pos[:, keep]
        fpos = pos[1:].float() + torch.stack([di[keep], dj[keep]])
        if fpos.shape[1] == 0:
            prev = fmap
            continue
        raw, fpos, ids = interpolate_features(fpos, fmap[0])
        pos = pos[:, ids]
        pix = fpos * 4.0 + 1.5  # two 2x2 poolings: feature cell -> pixel (official upscale_positions)
        pix[0] *= h0 / hl
        pix[1] *= w0 / wl
        kps.append(torch.cat([pix, torch.full((1, pix.shape[1]), 1.0 / scale)]))
        scs.append(fmap[0, pos[0], pos[1], pos[2]] / (level + 1))
        descs.append(F.normalize(raw, dim=0))
        prev = fmap
    if not kps:
        return np.zeros((0, 3), np.float32), np.zeros(0, np.float32), np.zeros((0, 512), np.float32)
    return torch.cat(kps, 1).t().numpy(), torch.cat(scs).numpy(), torch.cat(descs, 1).t().numpy()


def load_d2net(path: str | Path) -> D2NetModel:
    path = Path(path)
    if not path.is_file():
        raise MissingWeightsError(f"D2-Net weight file {path} not found; official files: {OFFICIAL}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ValueError(f"{path}: cannot read it as a weights-only D2-Net checkpoint ({exc}); if it holds "
                         "train.py's extra entries, save {'model': ckpt['model']} from it once") from None
    state = ckpt["model"] if isinstance(ckpt, dict) and "model" in ckpt else ckpt
    model = D2NetModel()
    model.load_state_dict(state, strict=True)
    return model.eval()


@dataclass(frozen=True)
class D2NetConf:
    weights: str | None = None       # d2_tf.pth / d2_ots.pth; None = error with help
    multiscale: bool = False         # official pyramid (scales below) or a single scale
    scales: list[float] = field(default_factory=lambda: [0.5, 1.0, 2.0])
    max_edge: int = 1600             # official max-size rules: the image is downscaled so that its longer
    max_sum_edges: int = 2800        # side <= max_edge and height + width <= max_sum_edges
    edge_threshold: float = 5.0
    max_keypoints: int = 0           # strongest N (0 = all)
    device: str = "cpu"


class D2Net(FeatureExtractor):
    Conf = D2NetConf

    def __init__(self, conf: D2NetConf | None = None) -> None:
        super().__init__(conf)
        if not self.conf.weights:
            raise MissingWeightsError(f"D2-Net needs its weights: set features.d2net.weights=/path/to/d2_tf.pth "
                                      f"(published at {OFFICIAL})")
        self.device = resolve_device(self.conf.device)
        self.net = load_d2net(self.conf.weights).dense_feature_extraction.to(self.device)
        self.kind = "d2net"

    def extract(self, image: Image) -> LocalFeatures:
        c = self.conf
        rgb = image.pixels
        h, w = rgb.shape[:2]
        fact = min(1.0, c.max_edge / max(h, w), c.max_sum_edges / (h + w))
        if fact < 1:
            import cv2

            rgb = cv2.resize(rgb, (int(w * fact), int(h * fact)), interpolation=cv2.INTER_LINEAR)
        scales = tuple(c.scales) if c.multiscale else (1.0,)
        kps, scores, desc = process_multiscale(caffe_preprocess(rgb).to(self.device), self.net, scales, c.edge_threshold)
        kps = kps.copy()
        kps[:, 0] *= h / rgb.shape[0]
        kps[:, 1] *= w / rgb.shape[1]
        order = np.argsort(-scores, kind="stable")
        if c.max_keypoints:
            order = order[: c.max_keypoints]
        xy = kps[order][:, [1, 0]] + 0.5  # (row, col) pixel indices -> (x, y) COLMAP convention
        return LocalFeatures(self.kind, xy, scores[order], desc[order])


@hookimpl
def semloc_register_features(register):
    register("d2net", D2Net)
