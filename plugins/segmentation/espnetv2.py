"""ESPNetv2 semantic segmentation (Mehta et al., "ESPNetv2: A Light-weight, Power Efficient, and General
Purpose Convolutional Neural Network", CVPR 2019), written from the paper and the parameter layout of
the authors' Cityscapes checkpoint (sacmehta/EdgeNets, `espnetv2_s_2.0_city_1024x512.pth`, MIT), so that
file loads strictly:

    base_net.level1, level2_0, level3_0, level3.{0..2}, level4_0, level4.{0..6}   the EESPNet encoder (s = 2)
    bu_dec_l{1..4}, merge_enc_dec_l{2..4}, bu_br_l{2..4}                          the bottom-up decoder

Its 20 outputs are the 19 Cityscapes train ids and a background class, which becomes void (255). As
its authors evaluate it (test_segmentation.py): the image resized to 1024 x 512 (PIL, bilinear), scaled to
[0, 1] and ImageNet-normalized; logits upsampled to the input (bilinear, aligned corners); the label map
resized back to the image (nearest). `input_size: null` is their demo's choice instead: the image's own
size rounded down to multiples of 32. tests/plugins/segmentation/test_espnetv2.py checks logits and
labels against the authors' code on real street photos.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from semloc.core import labels as L
from semloc.core.devices import resolve_device
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import Segmenter
from semloc.core.io import weights as official_weights
from semloc.core.types import Image, LabelMap

logger = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
#: channels per level of EESPNet at width s = 2.0 (the encoder uses levels 1-4)
CHANNELS_S2 = (32, 128, 256, 512)
BACKGROUND = 19            # the checkpoint's 20th output: not a Cityscapes class


# -- layers, in the two naming schemes the checkpoint uses ---------------------------------------------------
class CBR(nn.Module):
    """conv, bn, act (PReLU): the encoder's convolution."""

    def __init__(self, cin: int, cout: int, k: int, stride: int = 1, groups: int = 1) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, (k - 1) // 2, bias=False, groups=groups)
        self.bn = nn.BatchNorm2d(cout)
        self.act = nn.PReLU(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class CB(nn.Module):
    def __init__(self, cin: int, cout: int, k: int, groups: int = 1) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, 1, (k - 1) // 2, bias=False, groups=groups)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.bn(self.conv(x))


class BR(nn.Module):
    def __init__(self, c: int) -> None:
        super().__init__()
        self.bn = nn.BatchNorm2d(c)
        self.act = nn.PReLU(c)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(x))


class DilatedConv(nn.Module):
    def __init__(self, c: int, stride: int, dilation: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c, c, 3, stride, dilation, dilation=dilation, groups=c, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x)


class SeqCBR(nn.Module):
    """The decoder's conv, bn, PReLU, held as `cbr.{0,1,2}`."""

    def __init__(self, cin: int, cout: int, k: int, groups: int = 1) -> None:
        super().__init__()
        self.cbr = nn.Sequential(nn.Conv2d(cin, cout, k, 1, (k - 1) // 2, bias=False, groups=groups),
                                 nn.BatchNorm2d(cout), nn.PReLU(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.cbr(x)


class SeqBR(nn.Module):
    def __init__(self, c: int) -> None:
        super().__init__()
        self.br = nn.Sequential(nn.BatchNorm2d(c), nn.PReLU(c))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.br(x)


# -- the encoder ---------------------------------------------------------------------------------------------
class EESP(nn.Module):
    """Reduce (group 1x1) -> split into k depth-wise dilated 3x3 branches -> hierarchical fusion (each
    branch adds the previous one) -> merge (group 1x1); residual when shapes agree. Dilations 1..k, each
    capped at the receptive-field limit r_lim (a kernel of effective size above r_lim falls back to 3x3)."""

    def __init__(self, cin: int, cout: int, stride: int = 1, k: int = 4, r_lim: int = 7, avg_down: bool = False) -> None:
        super().__init__()
        n = cout // k
        if n * k != cout:
            raise ValueError(f"EESP: {cout} channels do not split into {k} branches")
        self.stride, self.avg_down = stride, avg_down
        self.proj_1x1 = CBR(cin, n, 1, groups=k)
        sizes = sorted(3 + 2 * i if 3 + 2 * i <= r_lim else 3 for i in range(k))
        self.spp_dw = nn.ModuleList(DilatedConv(n, stride, (s - 1) // 2) for s in sizes)
        self.conv_1x1_exp = CB(cout, cout, 1, groups=k)
        self.br_after_cat = BR(cout)
        self.module_act = nn.PReLU(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        reduced = self.proj_1x1(x)
        out = [self.spp_dw[0](reduced)]
        for branch in self.spp_dw[1:]:
            out.append(branch(reduced) + out[-1])
        y = self.conv_1x1_exp(self.br_after_cat(torch.cat(out, 1)))
        if self.stride == 2 and self.avg_down:
            return y                          # the down-sampler adds the pooled input, then activates
        if y.shape == x.shape:
            y = y + x
        return self.module_act(y)


class DownSampler(nn.Module):
    """Stride 2: [avg-pooled input, strided EESP] concatenated, plus the image itself pooled to this
    resolution and projected (input reinforcement), then PReLU."""

    def __init__(self, cin: int, cout: int, k: int, r_lim: int) -> None:
        super().__init__()
        self.eesp = EESP(cin, cout - cin, stride=2, k=k, r_lim=r_lim, avg_down=True)
        self.avg = nn.AvgPool2d(3, stride=2, padding=1)
        self.inp_reinf = nn.Sequential(CBR(3, 3, 3), CB(3, cout, 1))
        self.act = nn.PReLU(cout)

    def forward(self, x: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        pooled = self.avg(x)
        out = torch.cat([pooled, self.eesp(x)], 1)
        while image.shape[2] != pooled.shape[2]:        # the image, halved until it has this height
            image = F.avg_pool2d(image, 3, stride=2, padding=1)
        return self.act(out + self.inp_reinf(image))


class EESPNet(nn.Module):
    """ESPNetv2's encoder at s = 2.0 (levels 1-4; level 5 and the classifier are not in the checkpoint)."""

    def __init__(self) -> None:
        super().__init__()
        c = CHANNELS_S2
        self.level1 = CBR(3, c[0], 3, stride=2)
        self.level2_0 = DownSampler(c[0], c[1], k=4, r_lim=13)
        self.level3_0 = DownSampler(c[1], c[2], k=4, r_lim=11)
        self.level3 = nn.ModuleList(EESP(c[2], c[2], k=4, r_lim=9) for _ in range(3))
        self.level4_0 = DownSampler(c[2], c[3], k=4, r_lim=9)
        self.level4 = nn.ModuleList(EESP(c[3], c[3], k=4, r_lim=7) for _ in range(7))


# -- the decoder ---------------------------------------------------------------------------------------------
class EfficientPyrPool(nn.Module):
    """Project, then one depth-wise 3x3 per scale (2, 1.5, 1, 0.5, 0.1 of the map, at least 5 pixels),
    back to the map's size, batch-norm + PReLU, channel shuffle, group 3x3, 1x1 to the output."""

    SCALES = (2.0, 1.5, 1.0, 0.5, 0.1)

    def __init__(self, cin: int, proj: int, cout: int, last_layer_br: bool = True) -> None:
        super().__init__()
        self.projection_layer = SeqCBR(cin, proj, 1)
        self.stages = nn.ModuleList(nn.Conv2d(proj, proj, 3, 1, 1, bias=False, groups=proj) for _ in self.SCALES)
        self.merge_layer = nn.Sequential(SeqBR(proj * len(self.SCALES)), _Shuffle(len(self.SCALES)),
                                         SeqCBR(proj * len(self.SCALES), proj, 3, groups=proj),
                                         nn.Conv2d(proj, cout, 1, bias=not last_layer_br))
        self.last_layer_br = last_layer_br
        if last_layer_br:
            self.br = SeqBR(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.projection_layer(x)
        h, w = x.shape[2:]
        out = []
        for s, stage in zip(self.SCALES, self.stages):
            size = (max(5, math.ceil(h * s)), max(5, math.ceil(w * s)))
            if s < 1:
                y = F.interpolate(stage(F.adaptive_avg_pool2d(x, size)), (h, w), mode="bilinear", align_corners=True)
            elif s > 1:
                y = F.adaptive_avg_pool2d(stage(F.interpolate(x, size, mode="bilinear", align_corners=True)), (h, w))
            else:
                y = stage(x)
            out.append(y)
        y = self.merge_layer(torch.cat(out, 1))
        return self.br(y) if self.last_layer_br else y


class _Shuffle(nn.Module):
    def __init__(self, groups: int) -> None:
        super().__init__()
        self.groups = groups

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        return x.view(b, self.groups, c // self.groups, h, w).transpose(1, 2).reshape(b, c, h, w)


class EfficientPWConv(nn.Module):
    """A group 3x3 (groups = gcd of the widths) gated per channel by the input's pooled 1x1 + sigmoid."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.wt_layer = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(cin, cout, 1, bias=False), nn.Sigmoid())
        self.expansion_layer = SeqCBR(cin, cout, 3, groups=math.gcd(cin, cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.expansion_layer(x) * self.wt_layer(x)


@dataclass(frozen=True)
class EspArch:
    """What a semloc checkpoint of ESPNetv2 records (the trainer's `arch`): the family and the outputs."""

    num_classes: int = 20
    family: str = "espnetv2"

    def to_dict(self) -> dict:
        return {"family": self.family, "num_classes": self.num_classes}


class ESPNetv2Seg(nn.Module):
    """ESPNetv2 for Cityscapes: the encoder's four levels, decoded bottom-up with the level-3, -2 and
    -1 features merged in; logits at the input's size. Input sides must be multiples of 16."""

    def __init__(self, classes: int = 20) -> None:
        super().__init__()
        self.arch = EspArch(classes)
        c = CHANNELS_S2
        self.base_net = EESPNet()
        dec = (64, 48, 32, classes)          # 4, 3, 2 x 16 (the Cityscapes decoder width), classes
        proj = min(classes // 2, 16)
        self.bu_dec_l1 = EfficientPyrPool(c[3], proj, dec[0])
        self.bu_dec_l2 = EfficientPyrPool(dec[0], proj, dec[1])
        self.bu_dec_l3 = EfficientPyrPool(dec[1], proj, dec[2])
        self.bu_dec_l4 = EfficientPyrPool(dec[2], proj, dec[3], last_layer_br=False)
        self.merge_enc_dec_l2 = EfficientPWConv(c[2], dec[0])
        self.merge_enc_dec_l3 = EfficientPWConv(c[1], dec[1])
        self.merge_enc_dec_l4 = EfficientPWConv(c[0], dec[2])
        self.bu_br_l2 = nn.Sequential(nn.BatchNorm2d(dec[0]), nn.PReLU(dec[0]))
        self.bu_br_l3 = nn.Sequential(nn.BatchNorm2d(dec[1]), nn.PReLU(dec[1]))
        self.bu_br_l4 = nn.Sequential(nn.BatchNorm2d(dec[2]), nn.PReLU(dec[2]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[2] % 16 or x.shape[3] % 16:
            raise ValueError(f"ESPNetv2 needs sides that are multiples of 16, got {tuple(x.shape[2:])}")
        enc = self.base_net
        l1 = enc.level1(x)
        l2 = enc.level2_0(l1, x)
        l3 = enc.level3_0(l2, x)
        for layer in enc.level3:
            l3 = layer(l3)
        l4 = enc.level4_0(l3, x)
        for layer in enc.level4:
            l4 = layer(l4)
        y = self.bu_dec_l1(l4)
        for skip, merge, br, dec in ((l3, self.merge_enc_dec_l2, self.bu_br_l2, self.bu_dec_l2),
                                     (l2, self.merge_enc_dec_l3, self.bu_br_l3, self.bu_dec_l3),
                                     (l1, self.merge_enc_dec_l4, self.bu_br_l4, self.bu_dec_l4)):
            y = F.interpolate(y, scale_factor=2, mode="bilinear", align_corners=True)
            y = dec(br(merge(skip) + y))
        return F.interpolate(y, size=x.shape[2:], mode="bilinear", align_corners=True)


def is_checkpoint(ckpt: dict) -> bool:
    """Whether a loaded file is ESPNetv2's: the authors' state dict, or semloc's (train-segmenter) export."""
    if isinstance(ckpt.get("arch"), dict):
        return ckpt["arch"].get("family") == "espnetv2"
    return any(k.removeprefix("module.").startswith("base_net.level1.") for k in ckpt)


def _state_of(ckpt: dict) -> dict:
    """The state dict in the authors' file (flat) or in semloc's export (`model_state`, float16), as float32."""
    state = ckpt["model_state"] if isinstance(ckpt.get("model_state"), dict) else ckpt
    return {k.removeprefix("module."): (v.float() if v.is_floating_point() else v) for k, v in state.items()}


def load_model(path: str | Path) -> ESPNetv2Seg:
    """ESPNetv2 from the authors' Cityscapes checkpoint (a plain state dict) or from semloc's export of a
    fine-tuned one ({model_state (float16), arch, label_set}), loaded strictly, in eval mode."""
    from semloc.plugins.features.checkpoints import load_strict

    return load_strict(ESPNetv2Seg(), str(path), "segmentation.weights", "espnetv2_city", unwrap=_state_of)


def preprocess(pixels: np.ndarray, size: tuple[int, int] | None) -> torch.Tensor:
    """(H, W, 3) uint8 RGB -> (1, 3, h, w) as the authors' data_transform: PIL bilinear resize to `size`
    (W, H) (None: the image's size rounded down to multiples of 32, their demo), / 255, ImageNet-normalized."""
    from PIL import Image as PILImage

    h, w = pixels.shape[:2]
    size = size or (max(32, w // 32 * 32), max(32, h // 32 * 32))
    if tuple(size) != (w, h):
        pixels = np.asarray(PILImage.fromarray(np.ascontiguousarray(pixels)).resize(tuple(size), PILImage.BILINEAR))
    x = torch.from_numpy(np.array(pixels, np.uint8)).permute(2, 0, 1).float().div_(255.0)
    mean, std = torch.tensor(IMAGENET_MEAN).view(3, 1, 1), torch.tensor(IMAGENET_STD).view(3, 1, 1)
    return ((x - mean) / std).unsqueeze(0)


def to_train_ids(pred: np.ndarray) -> np.ndarray:
    """The network's classes 0-18 are the Cityscapes train ids; 19 (background) is void (255)."""
    out = pred.astype(np.uint8, copy=True)
    out[pred >= BACKGROUND] = 255
    return out


@dataclass(frozen=True)
class ESPNetv2Conf:
    weights: str = "official:espnetv2_city"   # the authors' Cityscapes file (`semloc weights get=espnetv2_city`) or a path
    input_size: tuple[int, int] | None = (1024, 512)   # (W, H) the network sees (the authors' evaluation);
                                                       # None = the image's own size rounded down to 32 (their demo)
    device: str = "cpu"                               # cpu | cuda | auto

    def __post_init__(self) -> None:
        if self.input_size is not None:
            w, h = (int(v) for v in self.input_size)
            if w <= 0 or h <= 0 or w % 16 or h % 16:
                raise ValueError(f"input_size must be (W, H), multiples of 16, or null; got {self.input_size}")
            object.__setattr__(self, "input_size", (w, h))


class ESPNetv2(Segmenter):
    """`segmentation=espnetv2`: the authors' Cityscapes ESPNetv2, output as Cityscapes train ids."""

    Conf = ESPNetv2Conf

    def __init__(self, conf: ESPNetv2Conf | None = None) -> None:
        super().__init__(conf)
        self.path = official_weights.resolve(self.conf.weights, "segmentation.weights")
        self.model = load_model(self.path)
        self.device = resolve_device(self.conf.device)
        # channels-last convolutions: 1024 x 512 on one CPU thread 0.75 -> 0.57 s, the same labels (tests)
        self.model.to(self.device, memory_format=torch.channels_last)
        logger.info("ESPNetv2 (s = 2.0, Cityscapes) from %s, input %s", self.path, self.conf.input_size or "own size / 32")

    @torch.no_grad()
    def logits(self, pixels: np.ndarray) -> torch.Tensor:
        """(1, 20, h, w) logits at the network's input size."""
        return self.model(preprocess(pixels, self.conf.input_size).to(self.device, memory_format=torch.channels_last))

    def segment(self, image: Image) -> LabelMap:
        from PIL import Image as PILImage

        h, w = image.pixels.shape[:2]
        pred = self.logits(image.pixels).argmax(1)[0].to(torch.uint8).cpu().numpy()
        if pred.shape != (h, w):                       # nearest, with PIL as the authors resize the label map
            pred = np.asarray(PILImage.fromarray(pred).resize((w, h), PILImage.NEAREST))
        return LabelMap(L.remap(to_train_ids(pred), "train_id"), source=f"espnetv2:{self.path.name}", oracle=False)


@hookimpl
def semloc_register_segmentation(register):
    register("espnetv2", ESPNetv2)
