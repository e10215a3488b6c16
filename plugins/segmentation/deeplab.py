"""DeepLabv3+ (Chen et al., ECCV 2018) in plain torch, in the parameter layout of the widely used
Cityscapes checkpoints of VainF/DeepLabV3Plus-Pytorch, so that those files load strictly:

    best_deeplabv3plus_mobilenet_cityscapes_os16.pth         backbone.low_level_features.{0..3}.*,
                                                              backbone.high_level_features.{4..17}.*
    best_deeplabv3plus_resnet101_cityscapes_os16.pth.tar     backbone.{conv1,bn1,layer1..layer4}.*
    both                                                      classifier.{project,aspp,classifier}.*

The checkpoint is `{'model_state', 'cur_itrs', 'optimizer_state', 'scheduler_state', 'best_score'}`
with `best_score` a numpy float64, which torch's safe loader rejects: `load_checkpoint` allows exactly
the numpy scalar and dtype classes (no other pickled code can run), instead of `weights_only=False`.

The MobileNetV2 backbone keeps two quirks of that code that the weights depend on: the stem conv is
stride 2 with no padding, and each inverted residual zero-pads its input once (for its 3x3 conv,
dilation included) before the 1x1 expansion, so padded pixels pass through expansion+BN+ReLU6.
"""
from __future__ import annotations

import collections
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from semloc.core import labels as L
from semloc.core.devices import resolve_device
from semloc.core.errors import MissingWeightsError, SemlocError
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import Segmenter
from semloc.core.io.weights import shipped_model_path, shipped_models
from semloc.core.types import Image, LabelMap

logger = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
BACKBONES = ("mobilenetv2", "resnet50", "resnet101")


# -- MobileNetV2 (VainF variant) ------------------------------------------------------------------------
def fixed_padding(kernel: int, dilation: int) -> tuple[int, int, int, int]:
    total = kernel + (kernel - 1) * (dilation - 1) - 1
    return (total // 2, total - total // 2, total // 2, total - total // 2)


class ConvBNReLU(nn.Sequential):
    def __init__(self, cin: int, cout: int, kernel: int = 3, stride: int = 1, dilation: int = 1, groups: int = 1):
        super().__init__(nn.Conv2d(cin, cout, kernel, stride, 0, dilation=dilation, groups=groups, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU6(inplace=True))


class InvertedResidual(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int, dilation: int, expand: int) -> None:
        super().__init__()
        hidden = int(round(cin * expand))
        layers: list[nn.Module] = [] if expand == 1 else [ConvBNReLU(cin, hidden, kernel=1)]
        layers += [ConvBNReLU(hidden, hidden, stride=stride, dilation=dilation, groups=hidden),
                   nn.Conv2d(hidden, cout, 1, 1, 0, bias=False), nn.BatchNorm2d(cout)]
        self.conv = nn.Sequential(*layers)
        self.residual = stride == 1 and cin == cout
        self.padding = fixed_padding(3, dilation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv(F.pad(x, self.padding))
        return x + y if self.residual else y


def _divisible(v: float, divisor: int = 8) -> int:
    new = max(divisor, int(v + divisor / 2) // divisor * divisor)
    return new + divisor if new < 0.9 * v else new


class MobileNetV2Backbone(nn.Module):
    """features[0:4] -> low level (stride 4, 24 channels at width 1), features[4:-1] -> out (320)."""

    SETTING = ((1, 16, 1, 1), (6, 24, 2, 2), (6, 32, 3, 2), (6, 64, 4, 2), (6, 96, 3, 1), (6, 160, 3, 2), (6, 320, 1, 1))

    def __init__(self, output_stride: int = 16, width_mult: float = 1.0) -> None:
        super().__init__()
        cin = _divisible(32 * width_mult)
        feats: list[nn.Module] = [ConvBNReLU(3, cin, stride=2)]
        stride_now, dilation = 2, 1
        for t, c, n, s in self.SETTING:
            previous = dilation
            if stride_now == output_stride:
                stride, dilation = 1, dilation * s
            else:
                stride, stride_now = s, stride_now * s
            cout = int(c * width_mult)
            for i in range(n):
                feats.append(InvertedResidual(cin, cout, stride if i == 0 else 1, previous if i == 0 else dilation, t))
                cin = cout
        self.low_level_features = nn.Sequential(collections.OrderedDict((str(i), m) for i, m in enumerate(feats[:4])))
        self.high_level_features = nn.Sequential(collections.OrderedDict((str(i + 4), m) for i, m in enumerate(feats[4:])))
        self.low_channels, self.out_channels = feats[3].conv[-1].num_features, cin

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        low = self.low_level_features(x)
        return {"low_level": low, "out": self.high_level_features(low)}


# -- ResNet (torchvision names, v1.5 bottleneck, dilation instead of stride) ---------------------------------
class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin: int, planes: int, stride: int = 1, downsample: nn.Module | None = None, dilation: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, padding=dilation, dilation=dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return self.relu(y + (x if self.downsample is None else self.downsample(x)))


class ResNetBackbone(nn.Module):
    """conv1..layer4 of torchvision's resnet50/101 (no fc); layer1 -> low level (256), layer4 -> out (2048)."""

    LAYERS = {"resnet50": (3, 4, 6, 3), "resnet101": (3, 4, 23, 3)}

    def __init__(self, depth: str = "resnet101", output_stride: int = 16) -> None:
        super().__init__()
        dilate = {16: (False, False, True), 8: (False, True, True)}[output_stride]
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        self._cin, self._dilation = 64, 1
        blocks = self.LAYERS[depth]
        self.layer1 = self._layer(64, blocks[0], 1, False)
        self.layer2 = self._layer(128, blocks[1], 2, dilate[0])
        self.layer3 = self._layer(256, blocks[2], 2, dilate[1])
        self.layer4 = self._layer(512, blocks[3], 2, dilate[2])
        self.low_channels, self.out_channels = 256, 2048

    def _layer(self, planes: int, n: int, stride: int, dilate: bool) -> nn.Sequential:
        previous = self._dilation
        if dilate:
            self._dilation, stride = self._dilation * stride, 1
        down = None
        if stride != 1 or self._cin != planes * 4:
            down = nn.Sequential(nn.Conv2d(self._cin, planes * 4, 1, stride, bias=False), nn.BatchNorm2d(planes * 4))
        layers = [Bottleneck(self._cin, planes, stride, down, previous)]
        self._cin = planes * 4
        layers += [Bottleneck(self._cin, planes, dilation=self._dilation) for _ in range(1, n)]
        return nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        low = self.layer1(x)
        return {"low_level": low, "out": self.layer4(self.layer3(self.layer2(low)))}


# -- head -------------------------------------------------------------------------------------------------
class ASPPPooling(nn.Sequential):
    def __init__(self, cin: int, cout: int) -> None:
        super().__init__(nn.AdaptiveAvgPool2d(1), nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.interpolate(super().forward(x), size=x.shape[-2:], mode="bilinear", align_corners=False)


def _conv_bn_relu(cin: int, cout: int, kernel: int, dilation: int = 1) -> nn.Sequential:
    pad = 0 if kernel == 1 else dilation
    return nn.Sequential(nn.Conv2d(cin, cout, kernel, padding=pad, dilation=dilation, bias=False), nn.BatchNorm2d(cout),
                         nn.ReLU(inplace=True))


class ASPP(nn.Module):
    def __init__(self, cin: int, rates: tuple[int, int, int], cout: int = 256) -> None:
        super().__init__()
        self.convs = nn.ModuleList([_conv_bn_relu(cin, cout, 1), *[_conv_bn_relu(cin, cout, 3, r) for r in rates],
                                    ASPPPooling(cin, cout)])
        self.project = nn.Sequential(nn.Conv2d(5 * cout, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
                                     nn.Dropout(0.1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.project(torch.cat([conv(x) for conv in self.convs], 1))


class DeepLabHeadV3Plus(nn.Module):
    def __init__(self, cin: int, low_channels: int, num_classes: int, rates: tuple[int, int, int],
                 aspp_channels: int = 256, low_project: int = 48) -> None:
        super().__init__()
        self.project = _conv_bn_relu(low_channels, low_project, 1)
        self.aspp = ASPP(cin, rates, aspp_channels)
        self.classifier = nn.Sequential(
            nn.Conv2d(low_project + aspp_channels, aspp_channels, 3, padding=1, bias=False), nn.BatchNorm2d(aspp_channels),
            nn.ReLU(inplace=True), nn.Conv2d(aspp_channels, num_classes, 1))

    def forward(self, feats: dict[str, torch.Tensor]) -> torch.Tensor:
        low = self.project(feats["low_level"])
        out = F.interpolate(self.aspp(feats["out"]), size=low.shape[2:], mode="bilinear", align_corners=False)
        return self.classifier(torch.cat([low, out], 1))


@dataclass(frozen=True)
class Arch:
    """Everything the parameter shapes and the forward pass depend on (stored in semloc checkpoints)."""

    backbone: str = "mobilenetv2"
    num_classes: int = 19
    output_stride: int = 16
    width_mult: float = 1.0      # MobileNetV2 only
    aspp_channels: int = 256
    low_project: int = 48

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise ValueError(f"backbone must be one of {BACKBONES}, got {self.backbone!r}")
        if self.output_stride not in (8, 16):
            raise ValueError(f"output_stride must be 8 or 16, got {self.output_stride}")
        if self.width_mult != 1.0 and self.backbone != "mobilenetv2":
            raise ValueError("width_mult applies to the mobilenetv2 backbone only")

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class DeepLabV3Plus(nn.Module):
    """(B, 3, H, W) ImageNet-normalized RGB -> (B, num_classes, H, W) logits."""

    def __init__(self, arch: Arch = Arch()) -> None:
        super().__init__()
        self.arch = arch
        if arch.backbone == "mobilenetv2":
            self.backbone: nn.Module = MobileNetV2Backbone(arch.output_stride, arch.width_mult)
        else:
            self.backbone = ResNetBackbone(arch.backbone, arch.output_stride)
        rates = (6, 12, 18) if arch.output_stride == 16 else (12, 24, 36)
        self.classifier = DeepLabHeadV3Plus(self.backbone.out_channels, self.backbone.low_channels, arch.num_classes, rates,
                                            arch.aspp_channels, arch.low_project)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        logits = self.classifier(self.backbone(x))
        return F.interpolate(logits, size=x.shape[-2:], mode="bilinear", align_corners=False)


# -- checkpoints ------------------------------------------------------------------------------------------
def _numpy_globals() -> list:
    """The classes a VainF checkpoint pickles besides tensors: the numpy float64 `best_score`."""
    core = getattr(np, "_core", None) or np.core
    return [core.multiarray.scalar, np.dtype, type(np.dtype(np.float64)), type(np.dtype(np.int64))]


def load_checkpoint(path: str | Path) -> dict:
    """torch.load with weights_only=True, allowing only numpy's scalar and dtype classes."""
    path = Path(path)
    if not path.is_file():
        raise MissingWeightsError(f"DeepLabv3+ checkpoint {path} does not exist")
    try:
        with torch.serialization.safe_globals(_numpy_globals()):
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise SemlocError(f"{path} is not a loadable DeepLabv3+ checkpoint ({type(exc).__name__}: {exc}); "
                          "it must be a torch file holding tensors (and numpy scalars) only") from exc
    if not isinstance(ckpt, dict):
        raise SemlocError(f"{path}: expected a dict checkpoint, got {type(ckpt).__name__}")
    return ckpt


def state_dict_of(ckpt: dict) -> dict[str, torch.Tensor]:
    """The model's state dict inside a checkpoint: `model_state` (VainF), `state_dict`, or flat; a
    DataParallel `module.` prefix is removed."""
    state = ckpt.get("model_state", ckpt.get("state_dict", ckpt))
    if all(k.startswith("module.") for k in state):
        state = {k[len("module."):]: v for k, v in state.items()}
    return state


def load_model(path: str | Path, arch: Arch | None = None, ckpt: dict | None = None) -> tuple[DeepLabV3Plus, dict]:
    """The model in a checkpoint. A semloc checkpoint carries its `arch`; a VainF one needs `arch`
    (default: MobileNetV2, output stride 16, 19 classes). `ckpt` = the file's contents when already
    loaded. Returns (model in eval mode, checkpoint)."""
    ckpt = load_checkpoint(path) if ckpt is None else ckpt
    _check_family(path, ckpt)
    if arch is None:
        arch = Arch(**ckpt["arch"]) if isinstance(ckpt.get("arch"), dict) else Arch()
    model = DeepLabV3Plus(arch)
    state = state_dict_of(ckpt)
    missing, unexpected = _key_diff(model.state_dict(), state)
    if missing or unexpected:
        raise SemlocError(f"{path} does not fit DeepLabv3+ {arch.to_dict()}: {len(missing)} missing keys (e.g. {missing[:3]}), "
                          f"{len(unexpected)} unexpected (e.g. {unexpected[:3]}); set segmentation.backbone "
                          "(mobilenetv2 | resnet101) and num_classes to the checkpoint's")
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise SemlocError(f"{path}: parameter shapes do not fit DeepLabv3+ {arch.to_dict()}: {exc}") from exc
    return model.eval(), ckpt


def _check_family(path, ckpt: dict) -> None:
    family = ckpt["arch"].get("family", "deeplabv3plus") if isinstance(ckpt.get("arch"), dict) else "deeplabv3plus"
    if family != "deeplabv3plus":
        raise SemlocError(f"{path} is a {family} model, not DeepLabv3+: use segmentation={family} segmentation.weights={path}")


def _key_diff(want: dict, have: dict) -> tuple[list[str], list[str]]:
    # BatchNorm's num_batches_tracked is optional in old files (torch < 0.4.1 did not save it)
    missing = [k for k in want if k not in have and not k.endswith("num_batches_tracked")]
    return missing, [k for k in have if k not in want]


def resolve_weights(spec: str | None, env: str = "SEMLOC_DEEPLAB_WEIGHTS") -> Path:
    """`semloc:NAME` = a model shipped with semloc (semloc/models/NAME.pt); otherwise a path; None = $env."""
    spec = spec or os.environ.get(env)
    if not spec:
        raise MissingWeightsError(f"segmentation=deeplabv3plus needs a checkpoint: set segmentation.weights=PATH "
                                  f"(or ${env}), or use a shipped model, e.g. segmentation=synth")
    if spec.startswith("semloc:"):
        path = shipped_model_path(spec[len("semloc:"):])
        if not path.is_file():
            raise MissingWeightsError(f"no shipped segmentation model {spec!r} ({path}); shipped: {shipped_models()}")
        return path
    return Path(spec).expanduser()


# -- inference --------------------------------------------------------------------------------------------
def normalize(pixels: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 RGB -> (1, 3, H, W) float32 ImageNet-normalized."""
    x = torch.from_numpy(np.ascontiguousarray(pixels)).permute(2, 0, 1).float().div_(255.0)
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    return ((x - mean) / std).unsqueeze(0)


def _windows(size: int, window: int, stride: int) -> list[int]:
    if size <= window:
        return [0]
    starts = list(range(0, size - window, stride)) + [size - window]
    return sorted(set(starts))


@torch.no_grad()
def predict_logits(model: nn.Module, x: torch.Tensor, window: int | None = None, overlap: float = 1 / 3) -> torch.Tensor:
    """Logits at the input's size: one pass over the whole image, or (window=N) averaged over N x N
    windows overlapping by `overlap` (for images larger than the training crops)."""
    if window is None or (x.shape[-1] <= window and x.shape[-2] <= window):
        return model(x)
    h, w = x.shape[-2:]
    stride = max(1, int(window * (1 - overlap)))
    out = None
    count = torch.zeros(1, 1, h, w, device=x.device)
    for y0 in _windows(h, window, stride):
        for x0 in _windows(w, window, stride):
            tile = model(x[..., y0: y0 + window, x0: x0 + window])
            if out is None:
                out = torch.zeros(x.shape[0], tile.shape[1], h, w, device=x.device)
            out[..., y0: y0 + window, x0: x0 + window] += tile
            count[..., y0: y0 + window, x0: x0 + window] += 1
    return out / count


@dataclass(frozen=True)
class DeepLabConf:
    weights: str | None = None        # checkpoint path, `semloc:NAME` (shipped), or None = $SEMLOC_DEEPLAB_WEIGHTS
    backbone: str = "mobilenetv2"     # for VainF checkpoints (semloc checkpoints carry their architecture)
    output_stride: int = 16           # 16 (as trained) or 8 (finer, ~4x slower); any checkpoint runs at either
    num_classes: int = 19
    label_set: str = "train_id"       # what the model's classes are: train_id | cityscapes_id | ade20k (remapped)
    window: int | None = None         # sliding-window size in pixels (None = whole image at once)
    overlap: float = 0.333
    scale: float = 1.0                # resize the image by this factor before inference
    device: str = "cpu"               # cpu | cuda | auto

    def __post_init__(self) -> None:
        if self.label_set not in L.LABEL_SETS:
            raise ValueError(f"label_set must be one of {sorted(L.LABEL_SETS)}, got {self.label_set!r}")
        if not 0 <= self.overlap < 1 or self.scale <= 0:
            raise ValueError("overlap must be in [0, 1) and scale > 0")


class DeepLab(Segmenter):
    """`segmentation=deeplabv3plus`: DeepLabv3+ inference, output as Cityscapes train ids."""

    Conf = DeepLabConf

    def __init__(self, conf: DeepLabConf | None = None) -> None:
        super().__init__(conf)
        c = self.conf
        self.path = resolve_weights(c.weights)
        ckpt_arch = None
        ckpt = load_checkpoint(self.path)
        _check_family(self.path, ckpt)
        if isinstance(ckpt.get("arch"), dict):
            ckpt_arch = Arch(**{**ckpt["arch"], "output_stride": c.output_stride})
        arch = ckpt_arch or Arch(c.backbone, c.num_classes, c.output_stride)
        self.model, _ = load_model(self.path, arch, ckpt)   # the file is read once
        self.label_set = str(ckpt.get("label_set", c.label_set)) if ckpt_arch else c.label_set
        self.device = resolve_device(c.device)
        # channels-last (NHWC) convolutions: 1.7x faster on CPU (oneDNN; the shipped segmenter, 640x480,
        # one thread: 0.36 -> 0.21 s), the same labels (the parity tests hold)
        self.model.to(self.device, memory_format=torch.channels_last)
        logger.info("DeepLabv3+ %s from %s", arch.to_dict(), self.path)

    def logits(self, pixels: np.ndarray) -> torch.Tensor:
        import cv2

        h, w = pixels.shape[:2]
        if self.conf.scale != 1.0:
            pixels = cv2.resize(pixels, (max(1, round(w * self.conf.scale)), max(1, round(h * self.conf.scale))),
                                interpolation=cv2.INTER_AREA if self.conf.scale < 1 else cv2.INTER_LINEAR)
        x = normalize(pixels).to(self.device, memory_format=torch.channels_last)
        out = predict_logits(self.model, x, self.conf.window, self.conf.overlap)
        if out.shape[-2:] != (h, w):
            out = F.interpolate(out, size=(h, w), mode="bilinear", align_corners=False)
        return out

    def segment(self, image: Image) -> LabelMap:
        pred = self.logits(image.pixels).argmax(1)[0].to(torch.uint8).cpu().numpy()
        return LabelMap(L.remap(pred, self.label_set), source=f"deeplabv3plus:{self.path.name}", oracle=False)


@hookimpl
def semloc_register_segmentation(register):
    register("deeplabv3plus", DeepLab)
