"""Training D2-Net on synthetic worlds from ground-truth correspondences (`semloc train-features model=d2net`).

D2-Net's recipe (Dusmanu et al. 2019) on the pairs, warps and held-out report of SuperPoint's trainer
(superpoint_train: a database image A with depth and an image B of the same place, any condition):

    network      VGG16 up to conv4_3 with D2-Net's changes (plugin d2net); the official model fine-tunes
                 conv4_3 of an ImageNet VGG16, which these machines do not have: here every layer is
                 trained from scratch (torchvision's VGG initialization) unless `init=` names a D2-Net file
    loss         the paper's detection-weighted triplet margin ranking loss: for each position c of A's
                 feature map (output stride 4) visible in B, p(c) = |d_A - d_B|^2 at its true position in
                 B (descriptors interpolated), n(c) = the hardest negative beyond `safe_radius` feature
                 pixels in B (for d_A) or in A (for d_B), m(c) = max(0, margin + p(c) - n(c)), weighted by
                 s_A(c) s_B(c) / sum s_A s_B (the soft detection scores of eq. 3-5)
    crops        `crop` (H, W) of A at random, B's crop centred where A's crop lands
    OUT/last.pt after every epoch (resume), OUT/model.pt: {"model": state dict} in the official layout
      (d2_tf.pth's keys) that features.d2net.weights reads, OUT/report.json: held-out repeatability and
      matching precision per condition with the plugin's single-scale extraction.

Deterministic for a seed, so a resumed run ends with the same weights.
"""
from __future__ import annotations

import json
import logging
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from tqdm import tqdm

from semloc.core.training import atomic_save, end_epoch, load_best, resume_or_start
from semloc.plugins.features import superpoint_train as SP
from semloc.plugins.features.d2net import (
    D2NetModel,
    caffe_preprocess,
    interpolate_features,
    load_d2net,
    process_multiscale,
    soft_detection_score,
)

logger = logging.getLogger(__name__)

STRIDE = 4   # D2-Net's output stride: feature (i, j) is pixel (4 i + 1.5, 4 j + 1.5) (array indices, as the official code)


@dataclass(frozen=True)
class TrainConf:
    data: list[str] = field(default_factory=list)   # training worlds (synthetic, benchmark layout)
    val: list[str] = field(default_factory=list)    # held-out worlds for the report (never trained on)
    out: str = "d2net"
    init: str | None = None         # a D2-Net file to fine-tune (None = from scratch)
    crop: list[int] = field(default_factory=lambda: [192, 192])   # H, W (multiples of 4; official: 256 x 256)
    pairs_per_epoch: int = 160
    epochs: int = 10
    batch_size: int = 2             # pairs per step (official: 1)
    lr: float = 1e-3                # official
    margin: float = 1.0             # official
    safe_radius: int = 4            # feature pixels (official)
    pos_distance: float = 10.0
    pos_angle: float = 45.0
    db_pairs: float = 0.25
    occlusion_tol: float = 0.03
    eval_px: float = 3.0
    eval_pairs: int = 20
    eval_keypoints: int = 2000      # strongest keypoints per held-out image
    seed: int = 0
    resume: bool = True
    device: str = "cpu"

    def __post_init__(self) -> None:
        if not self.data:
            raise ValueError("data=[WORLD,...] is required: synthetic worlds (synthetic.json, depth/, queries_gt.txt)")
        if len(self.crop) != 2 or min(self.crop) < 32 or any(c % STRIDE for c in self.crop):
            raise ValueError("crop=[H, W] with sides >= 32 and multiples of 4 is required")
        if self.epochs < 1 or self.batch_size < 1 or self.pairs_per_epoch < self.batch_size:
            raise ValueError("epochs >= 1, batch_size >= 1 and pairs_per_epoch >= batch_size are required")


def vgg_init(model: nn.Module) -> None:
    """torchvision's VGG initialization (kaiming normal, fan_out, zero bias): PyTorch's default conv init
    shrinks the signal through ten layers without batch norm and from-scratch training barely moves."""
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            nn.init.zeros_(m.bias)


def make_sample(views: list[SP.View], pair: SP.Pair, conf: TrainConf, rng: np.random.Generator, tries: int = 8):
    """(RGB crop A, RGB crop B, (2, N) A feature positions (row, col), (2, N) their true positions in B's
    feature map) or None when no crop of A sees enough of B."""
    va, vb = views[pair.a], views[pair.b]
    ch, cw = conf.crop
    found = SP.covisible_crops(va, vb, conf, rng, tries)
    if found is None:
        return None
    uv, ok, (y0, x0), (by0, bx0) = found
    fi, fj = np.mgrid[0: ch // STRIDE - 1, 0: cw // STRIDE - 1]   # the stride-1 2x2 average pooling drops one
    fi, fj = fi.ravel(), fj.ravel()
    # the pixel of feature (i, j) is 4 i + 1.5: its warp is read at the nearer pixel 4 i + 2 (1/8 feature px)
    pi, pj = fi * STRIDE + 2 + y0, fj * STRIDE + 2 + x0
    vis = ok[pi, pj]
    tb = uv[pi[vis], pj[vis]] - np.array([bx0, by0]) - 0.5          # array-index pixels of B's crop
    pos_b = np.stack([(tb[:, 1] - 1.5) / STRIDE, (tb[:, 0] - 1.5) / STRIDE])
    pos_a = np.stack([fi[vis], fj[vis]]).astype(np.float32)
    return (va.rgb[y0: y0 + ch, x0: x0 + cw], vb.rgb[by0: by0 + ch, bx0: bx0 + cw], pos_a, pos_b.astype(np.float32))


def d2_loss(fa: torch.Tensor, fb: torch.Tensor, pos_a: torch.Tensor, pos_b: torch.Tensor, conf: TrainConf) -> torch.Tensor | None:
    """The paper's loss for one pair. fa, fb: (C, H, W) dense features; pos_a: (2, N) integer positions in
    A's map; pos_b: (2, N) their true (sub-pixel) positions in B's map. None when no position survives."""
    sa = soft_detection_score(fa[None])[0]
    sb = soft_detection_score(fb[None])[0]
    da = F.normalize(fa, dim=0)
    db = F.normalize(fb, dim=0)
    desc_b, pos_b, ids = interpolate_features(pos_b, db)
    if len(ids) == 0:
        return None
    desc_b = F.normalize(desc_b, dim=0)
    ia, ja = pos_a[0, ids].long(), pos_a[1, ids].long()
    desc_a = da[:, ia, ja]
    s_a = sa[ia, ja]
    s_b = interpolate_features(pos_b, sb[None])[0][0]
    positive = 2 - 2 * (desc_a * desc_b).sum(0)
    c = da.shape[0]

    def hardest(desc: torch.Tensor, dense: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        h, w = dense.shape[1:]
        gi, gj = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
        grid = torch.stack([gi.ravel(), gj.ravel()]).to(pos)
        far = torch.max(torch.abs(pos[:, :, None] - grid[:, None, :]), dim=0)[0] > conf.safe_radius
        dist = 2 - 2 * desc.t() @ dense.reshape(c, -1)
        return (dist + (~far).float() * 10.0).min(1)[0]

    negative = torch.minimum(hardest(desc_a, db, pos_b), hardest(desc_b, da, torch.stack([ia, ja]).to(pos_b)))
    w = s_a * s_b
    return (w * F.relu(conf.margin + positive - negative)).sum() / w.sum()


def extractor(net: D2NetModel, conf: TrainConf, device) -> Callable:
    """view -> ((N, 2) COLMAP keypoints, (N, 512) descriptors) with the plugin's single-scale extraction."""
    dense = net.dense_feature_extraction

    def extract(view: SP.View):
        kps, scores, desc = process_multiscale(caffe_preprocess(view.rgb).to(device), dense, (1.0,))
        order = np.argsort(-scores, kind="stable")[: conf.eval_keypoints]
        return kps[order][:, [1, 0]] + 0.5, desc[order]
    return extract


def _conf_key(conf: TrainConf) -> str:
    d = asdict(conf)
    for k in ("out", "resume", "device", "val", "eval_pairs", "eval_px", "eval_keypoints", "epochs"):
        d.pop(k)
    return json.dumps(d, sort_keys=True)


def _batch(rgbs: list[np.ndarray], device) -> torch.Tensor:
    return torch.cat([caffe_preprocess(x) for x in rgbs]).to(device)


def train(conf: TrainConf, on_epoch_end: Callable[[int, dict], None] | None = None) -> dict:
    """Train (or resume) into conf.out; returns {"report", "history", "model"}."""
    from semloc.core.devices import resolve_device

    out = Path(conf.out)
    out.mkdir(parents=True, exist_ok=True)
    device = resolve_device(conf.device)
    worlds, vals = SP.load_worlds(conf)
    torch.manual_seed(conf.seed)
    if conf.init:
        net = load_d2net(conf.init)
    else:
        net = D2NetModel()
        vgg_init(net)
    net.to(device).train()
    opt = torch.optim.Adam(net.parameters(), lr=conf.lr)
    items = SP.training_pairs(worlds)
    steps = math.ceil(conf.pairs_per_epoch / conf.batch_size)
    last = out / "last.pt"
    start, history, best = resume_or_start(last, net, opt, _conf_key(conf), conf.resume)
    for epoch in range(start, conf.epochs):
        rng = np.random.default_rng([conf.seed, 31, epoch])
        torch.manual_seed(int(np.random.default_rng([conf.seed, 17, epoch]).integers(2**62)))
        chosen = SP.epoch_pairs(items, conf, rng)
        net.train()
        losses = []
        bar = tqdm(range(steps), desc=f"epoch {epoch + 1}/{conf.epochs}", unit="step", leave=False)
        for s in bar:
            samples = []
            for k in chosen[s * conf.batch_size: (s + 1) * conf.batch_size]:
                wi, pair = items[k]
                smp = make_sample(worlds[wi][0], pair, conf, rng)
                if smp is not None:
                    samples.append(smp)
            if not samples:
                continue
            f = net.dense_feature_extraction(_batch([x for smp in samples for x in smp[:2]], device))
            terms = [d2_loss(f[2 * i], f[2 * i + 1], torch.from_numpy(smp[2]).to(device), torch.from_numpy(smp[3]).to(device), conf)
                     for i, smp in enumerate(samples)]
            terms = [t for t in terms if t is not None]
            if not terms:
                continue
            loss = torch.stack(terms).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(loss.item())
            bar.set_postfix(loss=f"{losses[-1]:.3f}")
        stats = {"epoch": epoch + 1, "loss": round(float(np.mean(losses)), 5) if losses else float("nan")}
        rep = None
        if vals:
            net.eval()
            rep = SP.evaluate_matching(extractor(net, conf, device), vals, conf)
        best = end_epoch(net, opt, epoch, stats, rep, SP.score(rep) if vals else None, best, out, history, _conf_key(conf),
                         on_epoch_end)
    if vals:
        load_best(net, out)
    net.eval()
    report = SP.evaluate_matching(extractor(net, conf, device), vals, conf) if vals else {}
    atomic_save({"model": {k: v.float() for k, v in net.state_dict().items()}}, out / "model.pt")   # the official layout
    SP.write_report(out, conf, history, report)
    return {"report": report, "history": history, "model": net}
