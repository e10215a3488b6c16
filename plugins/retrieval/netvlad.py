"""NetVLAD (Arandjelovic et al., CVPR 2016): VGG16 to conv5_3 (no ReLU after it), a NetVLAD layer (64
clusters, soft assignment, intra-normalization, L2) and PCA-whitening to 4096-D.

Loads Relja Arandjelovic's MATLAB checkpoints as hloc reads them (`Pitts30K_struct.mat`,
`TokyoTM_struct.mat`: `net.layers[i].weights`, vlad core at layer 30 with negated centres, WPCA at layer
33, `meta.normalization.averageImage`), and torch state dicts in hloc's key layout (`backbone.N.*`,
`netvlad.*`, `whiten.*`). Layer widths are taken from the file, so small test files load too.
`weights=None` builds random weights for tests only; every descriptor it makes is flagged as random.

`weights=semloc:netvlad_synth` (retrieval=netvlad_synth) is the model semloc trains itself on synthetic
worlds (`semloc train-retrieval`, netvlad_train.py): the same NetVLAD layer and whitening on a MobileNetV2
encoder (the shipped segmenter's, ImageNet normalization), in a semloc checkpoint
`{"model_state", "arch": {"backbone": "mobilenetv2", ...}}`.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from semloc.core.devices import resolve_device
from semloc.core.errors import MissingWeightsError
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import Retriever
from semloc.core.types import Image

logger = logging.getLogger(__name__)

OFFICIAL = ("Relja Arandjelovic's NetVLAD models (vd16_pitts30k_conv5_3_vlad_preL2_intra_white) as hloc's "
            "Pitts30K_struct.mat / TokyoTM_struct.mat")
#: VGG16 configuration 'D' up to conv5_3: widths, 'M' = 2x2 max pooling.
VGG16_D = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512)


def vgg16_backbone(widths=VGG16_D, in_ch: int = 3) -> nn.Sequential:
    """torchvision's vgg16 `features` without the last ReLU and pooling (indices 0..28 as in hloc)."""
    layers: list[nn.Module] = []
    for w in widths:
        if w == "M":
            layers.append(nn.MaxPool2d(2, 2))
        else:
            layers += [nn.Conv2d(in_ch, int(w), 3, padding=1), nn.ReLU(inplace=True)]
            in_ch = int(w)
    return nn.Sequential(*layers[:-1])


class NetVLADLayer(nn.Module):
    """Soft-assignment VLAD with hloc's parameter names: score_proj (Conv1d, no bias), centers (D, K)."""

    def __init__(self, dim: int = 512, clusters: int = 64) -> None:
        super().__init__()
        self.centers = nn.Parameter(torch.empty(dim, clusters))
        self.score_proj = nn.Conv1d(dim, clusters, kernel_size=1, bias=False)
        nn.init.xavier_uniform_(self.centers)

    def assignments(self, x: torch.Tensor) -> torch.Tensor:
        """(B, K, N) soft assignment of L2-normalized local features x (B, D, N)."""
        return F.softmax(self.score_proj(x), dim=1)

    def residual_sums(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """(B, D, K) sums of assignment-weighted residuals to the centres, before normalization."""
        return torch.einsum("bkn,bdn->bdk", a, x) - self.centers[None] * a.sum(-1)[:, None, :]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        v = F.normalize(self.residual_sums(x, self.assignments(x)), dim=1)  # intra-normalization (per cluster)
        return F.normalize(v.reshape(x.shape[0], -1), dim=1)             # flattened D-major, then L2


class NetVLADNet(nn.Module):
    def __init__(self, widths=VGG16_D, clusters: int = 64, whiten: tuple[int, int] | None = (32768, 4096)) -> None:
        super().__init__()
        self.backbone = vgg16_backbone(widths)
        dim = [w for w in widths if w != "M"][-1]
        self.netvlad = NetVLADLayer(int(dim), clusters)
        self.whiten = nn.Linear(*whiten) if whiten else None
        self.register_buffer("mean", torch.zeros(3), persistent=False)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) RGB in [0, 1] -> (B, D) L2-normalized descriptors (mean-image subtraction as the
        original: pixels in 0..255 minus the training mean, no scaling)."""
        x = torch.clamp(image * 255.0, 0.0, 255.0) - self.mean.view(1, 3, 1, 1)
        f = self.backbone(x)
        f = F.normalize(f.reshape(f.shape[0], f.shape[1], -1), dim=1)  # pre-L2 of the local features
        d = self.netvlad(f)
        if self.whiten is not None:
            d = F.normalize(self.whiten(d), dim=1)
        return d


class MobileNetVLADNet(nn.Module):
    """NetVLAD on the MobileNetV2 encoder of semloc's DeepLabv3+ (`backbone.*` keys as the segmenter's, so
    a segmenter's encoder initializes it): ImageNet-normalized input, pre-L2 local features, NetVLAD,
    optional whitening (Linear + L2) as NetVLADNet."""

    def __init__(self, arch: dict) -> None:
        super().__init__()
        from semloc.plugins.segmentation.deeplab import MobileNetV2Backbone

        self.arch = dict(arch)
        self.backbone = MobileNetV2Backbone(int(arch.get("output_stride", 16)), float(arch.get("width_mult", 0.5)))
        self.netvlad = NetVLADLayer(self.backbone.out_channels, int(arch.get("clusters", 64)))
        wh = arch.get("whiten")
        self.whiten = nn.Linear(int(wh[0]), int(wh[1])) if wh else None

    def local_features(self, image: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) RGB in [0, 1] -> (B, D, N) L2-normalized local features."""
        from semloc.plugins.segmentation.deeplab import IMAGENET_MEAN, IMAGENET_STD

        mean = torch.tensor(IMAGENET_MEAN, device=image.device).view(1, 3, 1, 1)
        std = torch.tensor(IMAGENET_STD, device=image.device).view(1, 3, 1, 1)
        f = self.backbone((image - mean) / std)["out"]
        return F.normalize(f.reshape(f.shape[0], f.shape[1], -1), dim=1)

    def forward(self, image: torch.Tensor, whiten: bool = True) -> torch.Tensor:
        d = self.netvlad(self.local_features(image))
        if whiten and self.whiten is not None:
            d = F.normalize(self.whiten(d), dim=1)
        return d


SEMLOC_FORMAT = "semloc-netvlad-1"


def load_semloc(path: Path, whiten: bool = True, ck: dict | None = None) -> MobileNetVLADNet:
    """A model written by `semloc train-retrieval` (float16 weights are loaded back into float32); `ck`:
    the file's content when the caller has read it already."""
    ck = torch.load(path, map_location="cpu", weights_only=True) if ck is None else ck
    if not is_semloc_checkpoint(ck):
        raise ValueError(f"{path} is not a semloc NetVLAD model (format {SEMLOC_FORMAT!r}, written by semloc train-retrieval)")
    arch = dict(ck["arch"])
    state = {k: v.float() if v.is_floating_point() else v for k, v in ck["model_state"].items()}
    if not whiten:
        arch["whiten"] = None
        state = {k: v for k, v in state.items() if not k.startswith("whiten.")}
    net = MobileNetVLADNet(arch)
    net.load_state_dict(state, strict=True)
    return net.eval()


def is_semloc_checkpoint(ck) -> bool:
    return isinstance(ck, dict) and ck.get("format") == SEMLOC_FORMAT


def resolve_weights(spec: str) -> Path:
    """`semloc:NAME` = a model shipped with semloc (semloc/models/NAME.pt); anything else is a path."""
    if spec.startswith("semloc:"):
        from semloc.core.io.weights import shipped_model_path, shipped_models

        path = shipped_model_path(spec[len("semloc:"):])
        if not path.is_file():
            raise MissingWeightsError(f"no shipped NetVLAD model {spec!r} ({path}); shipped models: {shipped_models()}")
        return path
    return Path(spec).expanduser()


def _mat_layers(path: Path):
    from scipy.io import loadmat

    mat = loadmat(str(path), struct_as_record=False, squeeze_me=True)
    if "net" not in mat:
        raise ValueError(f"{path} has no `net` struct: expected a NetVLAD *_struct.mat ({OFFICIAL})")
    return mat["net"]


def load_mat(path: Path, whiten: bool = True) -> NetVLADNet:
    """A NetVLAD network from the MATLAB struct file, shapes and transposes as hloc converts them."""
    net_mat = _mat_layers(path)
    layers = list(net_mat.layers)
    widths, convs = [], []
    for i, layer in enumerate(layers[:29]):
        kind = str(getattr(layer, "type", ""))
        if kind == "conv":
            w, b = layer.weights
            widths.append(int(np.asarray(w).shape[3]))
            convs.append((i, np.asarray(w), np.asarray(b)))
        elif kind == "pool":
            widths.append("M")
    score_w, neg_centres = (np.asarray(a) for a in layers[30].weights)
    wh = None
    if whiten:
        w33, b33 = layers[33].weights
        w33 = np.asarray(w33).squeeze()
        wh = (w33.shape[0], w33.shape[1])
    net = NetVLADNet(tuple(widths), clusters=score_w.shape[1], whiten=wh)
    modules = list(net.backbone.children())
    for i, w, b in convs:
        conv = modules[i]
        conv.weight.data = torch.tensor(w).float().permute(3, 2, 0, 1).contiguous()  # S,S,IN,OUT -> OUT,IN,S,S
        conv.bias.data = torch.tensor(np.atleast_1d(b)).float()
    net.netvlad.score_proj.weight.data = torch.tensor(score_w).float().permute(1, 0).unsqueeze(-1).contiguous()
    net.netvlad.centers.data = -torch.tensor(neg_centres).float()  # MATLAB stores the centres negated
    if whiten:
        net.whiten.weight.data = torch.tensor(w33).float().permute(1, 0).contiguous()
        net.whiten.bias.data = torch.tensor(np.asarray(b33).squeeze()).float()
    net.mean.copy_(torch.tensor(np.asarray(net_mat.meta.normalization.averageImage)[0, 0], dtype=torch.float32))
    return net.eval()


def load_state_dict(path: Path, whiten: bool, mean: tuple[float, float, float], state: dict | None = None) -> NetVLADNet:
    state = torch.load(path, map_location="cpu", weights_only=True) if state is None else state
    has_white = "whiten.weight" in state
    net = NetVLADNet(whiten=tuple(state["whiten.weight"].shape[::-1]) if (whiten and has_white) else None)
    if not whiten:
        state = {k: v for k, v in state.items() if not k.startswith("whiten.")}
    net.load_state_dict(state, strict=True)
    net.mean.copy_(torch.tensor(mean))
    return net.eval()


@dataclass(frozen=True)
class NetVLADConf:
    weights: str | None = None      # Pitts30K_struct.mat / TokyoTM_struct.mat, a .pth in hloc's layout, a semloc model
                                    # (semloc:netvlad_synth = shipped); None = RANDOM (tests)
    whiten: bool = True             # PCA-whitening to 4096-D (not with random weights)
    resize_max: int = 1024          # longer image side fed to the network (hloc's setting)
    mean: tuple[float, float, float] = (122.6778, 116.6522, 104.0064)  # RGB mean for .pth files (the .mat carries its own)
    device: str = "cpu"
    seed: int = 0                   # random-weight mode only


class NetVLAD(Retriever):
    Conf = NetVLADConf

    def __init__(self, conf: NetVLADConf | None = None) -> None:
        super().__init__(conf)
        c = self.conf
        self.device = resolve_device(c.device)
        self.random_weights = c.weights is None
        if self.random_weights:
            logger.warning("NetVLAD with RANDOM weights (weights=None): for tests only, descriptors are meaningless")
            torch.manual_seed(c.seed)
            self.net = NetVLADNet(whiten=None).eval()
            self.net.mean.copy_(torch.tensor(c.mean))
        else:
            path = resolve_weights(str(c.weights))
            if not path.is_file():
                raise MissingWeightsError(f"NetVLAD weight file {path} not found: set retrieval.weights=/path/to/"
                                          f"Pitts30K_struct.mat ({OFFICIAL}), or retrieval=netvlad_synth on synthetic worlds")
            if path.suffix == ".mat":
                self.net = load_mat(path, c.whiten)
            else:
                ck = torch.load(path, map_location="cpu", weights_only=True)   # read once
                self.net = (load_semloc(path, c.whiten, ck) if is_semloc_checkpoint(ck)
                            else load_state_dict(path, c.whiten, c.mean, ck))
        self.net.to(self.device)

    def describe(self, image: Image) -> np.ndarray:
        import cv2

        rgb = image.pixels
        scale = self.conf.resize_max / max(rgb.shape[:2])
        if scale < 1:
            rgb = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        x = torch.from_numpy(np.ascontiguousarray(rgb)).float().permute(2, 0, 1)[None] / 255.0
        with torch.no_grad():
            return self.net(x.to(self.device))[0].cpu().numpy().astype(np.float32)


@hookimpl
def semloc_register_retrieval(register):
    register("netvlad", NetVLAD)
