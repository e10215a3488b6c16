"""R2D2: Repeatable and Reliable Detector and Descriptor (Revaud et al., NeurIPS 2019).

Plain-torch Quad_L2Net_ConfCFS (widths mchan=4 "N16" and mchan=6 "N8_big") and its Fast variant, loading
the official checkpoints unchanged (naver/r2d2 models/*.pt, CC BY-NC-SA 3.0: not shipped with semloc).
The checkpoint's `net` string is never evaluated: known strings map to constructors, others are refused.
Multi-scale extraction and NMS follow the official `extract_multiscale` and its defaults.
"""
from __future__ import annotations

import logging
import pickle
import re
import types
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

logger = logging.getLogger(__name__)

RGB_MEAN = (0.485, 0.456, 0.406)
RGB_STD = (0.229, 0.224, 0.225)
OFFICIAL = "https://github.com/naver/r2d2 (models/r2d2_WASF_N16.pt, r2d2_WASF_N8_big.pt, r2d2_WAF_N16.pt, faster2d2_WASF_N16.pt)"


class R2D2Net(nn.Module):
    """Quad_L2Net_ConfCFS / Fast_Quad_L2Net_ConfCFS with the official module indices (`ops.N`, `clf`, `sal`).

    Layers: 3x3 convs of widths 8m, 8m, 16m, 16m, 32m, 32m then three 2x2 convs (32m, 32m, dim), each but the
    last followed by BatchNorm without affine parameters, ReLU after the 3x3 ones. Strides become dilations
    (dilated network). The Fast variant max-pools by 2 after the third conv and upsamples at the end.
    """

    def __init__(self, mchan: int = 4, dim: int = 128, fast: bool = False) -> None:
        super().__init__()
        self.ops = nn.ModuleList()
        self._chan, self._dil = 3, 1
        plan = [(8, 3, 1, True, 1), (8, 3, 1, True, 1), (16, 3, 1 if fast else 2, True, 2 if fast else 1),
                (16, 3, 1, True, 1), (32, 3, 2, True, 1), (32, 3, 1, True, 1), (32, 2, 2, False, 1), (32, 2, 2, False, 1)]
        for width, k, stride, relu, pool in plan:
            self._conv(width * mchan, k, stride, bn=True, relu=relu, pool=pool)
        self._conv(dim, 2, 2, bn=False, relu=False, pool=1)
        if fast:
            self.ops.append(nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False))
        self.clf = nn.Conv2d(dim, 2, kernel_size=1)   # reliability
        self.sal = nn.Conv2d(dim, 1, kernel_size=1)   # repeatability

    def _conv(self, out: int, k: int, stride: int, bn: bool, relu: bool, pool: int) -> None:
        d = self._dil
        self.ops.append(nn.Conv2d(self._chan, out, kernel_size=k, padding=((k - 1) * d) // 2, dilation=d))
        self._dil *= stride
        if bn:
            self.ops.append(nn.BatchNorm2d(out, affine=False))
        if relu:
            self.ops.append(nn.ReLU(inplace=True))
        if pool > 1:
            self.ops.append(nn.MaxPool2d(kernel_size=pool))
        self._chan = out

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """(B, 3, H, W) normalized RGB -> descriptors (B, dim, H, W) unit norm, reliability and
        repeatability (B, 1, H, W) in [0, 1]."""
        for op in self.ops:
            x = op(x)
        sq = x**2
        rel = F.softmax(self.clf(sq), dim=1)[:, 1:2]
        rep = F.softplus(self.sal(sq))
        return {"descriptors": F.normalize(x, p=2, dim=1), "reliability": rel, "repeatability": rep / (1 + rep)}


#: The checkpoints' `net` strings and the networks they name (the official code `eval`s them; we do not).
KNOWN_NETS = {
    "Quad_L2Net_ConfCFS()": dict(mchan=4),
    "Quad_L2Net_ConfCFS(mchan=6)": dict(mchan=6),
    "Fast_Quad_L2Net_ConfCFS()": dict(mchan=4, fast=True),
}


class _RestrictedUnpickler(pickle.Unpickler):
    """Unpickles tensors, containers and plain values only: any other global is refused."""

    ALLOWED = {
        ("collections", "OrderedDict"), ("collections", "defaultdict"), ("torch._utils", "_rebuild_tensor_v2"),
        ("torch._utils", "_rebuild_parameter"), ("torch", "Size"), ("builtins", "list"), ("builtins", "dict"),
        ("builtins", "float"), ("builtins", "int"), ("builtins", "set"), ("builtins", "tuple"), ("builtins", "str"),
        *(("torch", f"{t}Storage") for t in ("Float", "Double", "Half", "Long", "Int", "Short", "Char", "Byte", "Bool")),
    }

    def find_class(self, module: str, name: str):
        module = {"__builtin__": "builtins"}.get(module, module)  # files written by Python 2-era pickles
        if (module, name) in self.ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name} from a weight file")


_restricted_pickle = types.SimpleNamespace(
    __name__="semloc_restricted_pickle",
    Unpickler=_RestrictedUnpickler,
    load=lambda f, **kw: _RestrictedUnpickler(f, **kw).load(),
)


def _safe_load(path: Path) -> dict:
    """torch.load with weights_only=True. The Fast file's training log holds a collections.defaultdict,
    which torch's weights-only unpickler cannot rebuild; it is then read with an unpickler that allows only
    tensors, containers and plain values (never arbitrary code). Tensors land on the CPU."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        return torch.load(path, map_location="cpu", weights_only=False, pickle_module=_restricted_pickle)


def load_r2d2(path: str | Path) -> R2D2Net:
    """Build the network named by an official checkpoint and load its weights (any device -> CPU)."""
    path = Path(path)
    if not path.is_file():
        raise MissingWeightsError(f"R2D2 weight file {path} not found; official files: {OFFICIAL}")
    ckpt = _safe_load(path)
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt or "net" not in ckpt:
        raise ValueError(f"{path} is not an R2D2 checkpoint (expected a dict with 'net' and 'state_dict')")
    key = re.sub(r"\s+", "", str(ckpt["net"]))
    if key not in KNOWN_NETS:
        raise ValueError(f"{path}: unknown R2D2 network {ckpt['net']!r}; semloc builds {sorted(KNOWN_NETS)} and "
                         "never evaluates the checkpoint's code")
    net = R2D2Net(**KNOWN_NETS[key])
    state = {k.removeprefix("module."): v for k, v in ckpt["state_dict"].items()}
    net.load_state_dict(state, strict=True)
    return net.eval()


def nms(reliability: torch.Tensor, repeatability: torch.Tensor, rel_thr: float, rep_thr: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(y, x) of pixels that are 3x3 maxima of repeatability with rep >= rep_thr and rel >= rel_thr."""
    peaks = repeatability == F.max_pool2d(repeatability, 3, stride=1, padding=1)
    peaks &= (repeatability >= rep_thr) & (reliability >= rel_thr)
    idx = peaks[0, 0].nonzero()
    return idx[:, 0], idx[:, 1]


def normalize_rgb(pixels: np.ndarray) -> torch.Tensor:
    x = torch.from_numpy(np.ascontiguousarray(pixels)).float().permute(2, 0, 1)[None] / 255.0
    mean = torch.tensor(RGB_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(RGB_STD).view(1, 3, 1, 1)
    return (x - mean) / std


@torch.no_grad()
def extract_multiscale(net: R2D2Net, img: torch.Tensor, scale_f: float = 2**0.25, min_scale: float = 0.0,
                       max_scale: float = 1.0, min_size: int = 256, max_size: int = 1024, rel_thr: float = 0.7,
                       rep_thr: float = 0.7):
    """Keypoints (N, 3: x, y, 32/scale), descriptors (N, D) and scores (N,) over an image pyramid, in the
    official order. Each level is a bilinear downscale of the previous level (as the official code does);
    levels larger than max_size are skipped but still downscaled."""
    _, _, H, W = img.shape
    s = 1.0
    xs, ys, ss, scores, descs = [], [], [], [], []
    while s + 0.001 >= max(min_scale, min_size / max(H, W)):
        if s - 0.001 <= min(max_scale, max_size / max(H, W)):
            nh, nw = img.shape[2:]
            out = net(img)
            y, x = nms(out["reliability"], out["repeatability"], rel_thr, rep_thr)
            scores.append(out["reliability"][0, 0, y, x] * out["repeatability"][0, 0, y, x])
            descs.append(out["descriptors"][0, :, y, x].t())
            xs.append(x.float() * W / nw)
            ys.append(y.float() * H / nh)
            ss.append(torch.full((len(x),), 32 / s))
        s /= scale_f
        img = F.interpolate(img, (round(H * s), round(W * s)), mode="bilinear", align_corners=False)
    xys = torch.stack([torch.cat(xs), torch.cat(ys), torch.cat(ss)], -1)
    return xys, torch.cat(descs), torch.cat(scores)


@dataclass(frozen=True)
class R2D2Conf:
    weights: str | None = None       # path to an official .pt (r2d2_WASF_N16.pt, ...); None = error with help
    top_k: int = 5000                # best-scoring keypoints kept over all scales (0 = all)
    scale_f: float = 2**0.25         # pyramid step
    min_size: int = 256              # smallest pyramid level (longer side, px)
    max_size: int = 1024             # largest level extracted
    min_scale: float = 0.0
    max_scale: float = 1.0
    reliability_thr: float = 0.7
    repeatability_thr: float = 0.7
    device: str = "cpu"              # cpu | cuda | auto (cuda when available)

    def __post_init__(self) -> None:
        if self.scale_f <= 1 or self.top_k < 0 or self.max_scale > 1:
            raise ValueError("need scale_f > 1, top_k >= 0 and max_scale <= 1")


class R2D2(FeatureExtractor):
    Conf = R2D2Conf

    def __init__(self, conf: R2D2Conf | None = None) -> None:
        super().__init__(conf)
        if not self.conf.weights:
            raise MissingWeightsError(
                "R2D2 needs its official weights: set features.r2d2.weights=/path/to/r2d2_WASF_N16.pt "
                f"(published at {OFFICIAL})"
            )
        self.device = resolve_device(self.conf.device)
        # channels-last (NHWC) convolutions: 1.3-1.4x faster on CPU (oneDNN), the same keypoints
        # (benchmarks/features.py; the parity test with the official code holds)
        self.net = load_r2d2(self.conf.weights).to(self.device, memory_format=torch.channels_last)
        self.kind = "r2d2"

    def extract(self, image: Image) -> LocalFeatures:
        c = self.conf
        xys, desc, scores = extract_multiscale(
            self.net, normalize_rgb(image.pixels).to(self.device, memory_format=torch.channels_last), c.scale_f, c.min_scale, c.max_scale,
            c.min_size,
            c.max_size, c.reliability_thr, c.repeatability_thr)
        order = torch.argsort(scores, stable=True)
        if c.top_k:
            order = order[-c.top_k:]
        order = order.flip(0)  # strongest first
        xy = xys[order, :2].cpu().numpy() + 0.5  # official pixel indices -> COLMAP convention
        return LocalFeatures(self.kind, xy, scores[order].cpu().numpy(), desc[order].cpu().numpy())


@hookimpl
def semloc_register_features(register):
    register("r2d2", R2D2)
