"""Training NetVLAD on synthetic worlds with ground-truth poses (`semloc train-retrieval`).

The recipe of Arandjelovic et al. (CVPR 2016, Sec. 4), on a small encoder that trains on a CPU:

    data worlds: every query (all conditions) against its own world's database images
      potential positives  camera centres within pos_distance m and viewing directions within pos_angle
      negatives            farther than neg_distance m, or turned more than neg_angle away
    epoch: descriptors of every image, cached -> per query the best positive (nearest in descriptor
      space among the potential positives) and the `negatives` hardest negatives
      -> triplet ranking loss  sum_n max(0, |q - p|^2 + margin - |q - n|^2)  (the paper's m = 0.1)
    init: the MobileNetV2 encoder of a semloc segmenter (`init=semloc:synth_night`), NetVLAD centres
      and assignment from k-means of local features (as the paper's code and Nanne's port)
    after training: PCA-whitening of the descriptors of the training images (the paper's whitening layer,
      a Linear + L2), `whiten_dim` components
    OUT/last.pt after every epoch (resume), OUT/model.pt (float16, the file to ship: the best held-out
      epoch, whitened), OUT/report.json (recall@1/5/10/20 per condition on the held-out worlds)

Held-out worlds (`val=[...]`) are whole worlds never trained on: their queries are retrieved against
their own database, and recall counts a database image as correct as `evaluation.retrieval_recall`
does (within 10 m and 45 degrees). Runs are deterministic for a seed (sample order, augmentation and
initialization derive from (seed, epoch)), so a resumed run ends with the same weights.
"""
from __future__ import annotations

import json
import logging
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from semloc.core.errors import DatasetError, SemlocError
from semloc.core.io import files
from semloc.core.io.dataset import Dataset
from semloc.core.training import atomic_save, resume, save_last
from semloc.plugins.retrieval.netvlad import SEMLOC_FORMAT, MobileNetVLADNet

logger = logging.getLogger(__name__)

KS = (1, 5, 10, 20)


@dataclass(frozen=True)
class TrainConf:
    data: list[str] = field(default_factory=list)   # training worlds (benchmark layout with queries_gt.txt)
    val: list[str] = field(default_factory=list)    # held-out worlds for the recall report (never trained on)
    out: str = "netvlad"
    init: str | None = "semloc:synth_night"  # segmenter checkpoint whose encoder starts the backbone; None = random
    width_mult: float = 0.5         # MobileNetV2 width (must match init)
    output_stride: int = 16
    clusters: int = 64
    resize_max: int = 320           # longer image side the network sees (train and test)
    epochs: int = 12
    batch_size: int = 4             # queries per step (the paper: 4)
    negatives: int = 10             # hardest negatives per query (the paper: 10)
    margin: float = 0.1
    lr: float = 1e-4
    weight_decay: float = 1e-4
    freeze_until: int = 7           # MobileNetV2 blocks [0, freeze_until) stay as initialized (their output is
                                    # computed once per image: training runs the later blocks only)
    pos_distance: float = 10.0
    pos_angle: float = 45.0
    neg_distance: float = 25.0
    neg_angle: float = 90.0
    color_aug: float = 0.5          # probability that a training image is seen in its jittered copy (one
                                    # brightness/contrast/saturation jitter per image, drawn once from the seed)
    whiten_dim: int = 256           # PCA-whitening components (0 = no whitening)
    kmeans_images: int = 60         # images sampled for the centre initialization
    seed: int = 0
    resume: bool = True
    device: str = "cpu"

    def __post_init__(self) -> None:
        if not self.data:
            raise ValueError("data=[WORLD,...] is required: benchmark-layout folders with queries_gt.txt")
        if self.epochs < 1 or self.batch_size < 1 or self.negatives < 1 or self.clusters < 2:
            raise ValueError("epochs, batch_size, negatives >= 1 and clusters >= 2 are required")
        if not 0 < self.pos_distance <= self.neg_distance:
            raise ValueError("0 < pos_distance <= neg_distance is required")
        if self.resize_max < 64 or self.whiten_dim < 0:
            raise ValueError("resize_max >= 64 and whiten_dim >= 0 are required")


# -- data -------------------------------------------------------------------------------------------------
def prepare(rgb: np.ndarray, resize_max: int) -> np.ndarray:
    """The image as the NetVLAD plugin feeds it (longer side at most resize_max, INTER_AREA)."""
    scale = resize_max / max(rgb.shape[:2])
    if scale < 1:
        rgb = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(rgb)


@dataclass
class World:
    root: str
    db_names: list[str]
    db_images: list[np.ndarray]
    db_centers: np.ndarray          # (N, 3)
    db_axes: np.ndarray             # (N, 3) viewing directions (world frame)
    q_names: list[str]
    q_images: list[np.ndarray]
    q_conditions: list[str]
    q_centers: np.ndarray
    q_axes: np.ndarray

    def relations(self, conf: TrainConf) -> tuple[np.ndarray, np.ndarray]:
        """(Q, N) boolean potential positives and negatives of each query."""
        dist = np.linalg.norm(self.q_centers[:, None] - self.db_centers[None], axis=-1)
        cos = np.clip(self.q_axes @ self.db_axes.T, -1, 1)
        pos = (dist <= conf.pos_distance) & (cos >= np.cos(np.radians(conf.pos_angle)))
        neg = (dist > conf.neg_distance) | (cos < np.cos(np.radians(conf.neg_angle)))
        return pos, neg


def load_world(path: str, resize_max: int) -> World:
    ds = Dataset.open(path)
    gt = ds.query_ground_truth()
    if not gt:
        raise DatasetError(f"{path} has no query ground truth (queries_gt.txt): train-retrieval needs posed queries")
    db = [r for r in ds.database]
    qs = [q for q in ds.queries if q.name in gt]
    logger.info("retrieval data %s: %d database images, %d posed queries", path, len(db), len(qs))
    return World(
        str(path), [r.name for r in db], [prepare(ds.image(r.name).pixels, resize_max) for r in db],
        np.array([r.cam_from_world.center for r in db]), np.array([r.cam_from_world.R[2] for r in db]),
        [q.name for q in qs], [prepare(ds.image(q.name).pixels, resize_max) for q in qs],
        [q.condition or "query" for q in qs],
        np.array([gt[q.name].center for q in qs]), np.array([gt[q.name].R[2] for q in qs]))


def _tensor(images: list[np.ndarray]) -> torch.Tensor:
    return torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).float().div_(255.0)


@torch.no_grad()
def describe(net: MobileNetVLADNet, images: list[np.ndarray], device: torch.device, whiten: bool,
             batch: int = 16) -> np.ndarray:
    was = net.training
    net.eval()
    out = [net(_tensor(images[i: i + batch]).to(device), whiten=whiten).cpu().numpy() for i in range(0, len(images), batch)]
    net.train(was)
    return np.concatenate(out).astype(np.float32)


def recall(net: MobileNetVLADNet, worlds: list[World], device: torch.device, whiten: bool) -> dict:
    """Recall@k per condition (and `all`) of each world's queries against its own database."""
    hits: dict[str, list[list[bool]]] = {}
    for w in worlds:
        d_db = describe(net, w.db_images, device, whiten)
        d_q = describe(net, w.q_images, device, whiten)
        order = np.argsort(-(d_q @ d_db.T), axis=1)[:, : max(KS)]
        dist = np.linalg.norm(w.q_centers[:, None] - w.db_centers[None], axis=-1)
        cos = np.clip(w.q_axes @ w.db_axes.T, -1, 1)
        correct = (dist <= 10.0) & (cos >= np.cos(np.radians(45.0)))   # as evaluation.retrieval_recall
        for i, cond in enumerate(w.q_conditions):
            h = correct[i, order[i]].tolist()
            for key in ("all", cond):
                hits.setdefault(key, []).append(h)
    return {c: {f"@{k}": round(float(np.mean([any(h[:k]) for h in hs])), 4) for k in KS} | {"queries": len(hs)}
            for c, hs in sorted(hits.items())}


def score(rep: dict) -> float:
    """Model selection on the held-out worlds: mean recall@1/5/10 over all queries."""
    return float(np.mean([rep["all"][f"@{k}"] for k in (1, 5, 10)])) if rep else float("nan")


def format_report(rep: dict, title: str) -> str:
    lines = [title, f"{'condition':<10} {'queries':>7} " + " ".join(f"{'@' + str(k):>6}" for k in KS)]
    for cond, r in rep.items():
        lines.append(f"{cond:<10} {r['queries']:>7} " + " ".join(f"{100 * r['@' + str(k)]:6.1f}" for k in KS))
    return "\n".join(lines)


# -- model -----------------------------------------------------------------------------------------------
def build(conf: TrainConf, worlds: list[World], device: torch.device) -> MobileNetVLADNet:
    torch.manual_seed(conf.seed)
    net = MobileNetVLADNet({"backbone": "mobilenetv2", "width_mult": conf.width_mult,
                            "output_stride": conf.output_stride, "clusters": conf.clusters, "whiten": None})
    if conf.init:
        from semloc.plugins.segmentation.deeplab import load_model
        from semloc.plugins.segmentation.deeplab import resolve_weights as seg_weights

        seg, _ = load_model(seg_weights(conf.init))
        if seg.arch.backbone != "mobilenetv2" or seg.arch.width_mult != conf.width_mult:
            raise SemlocError(f"init={conf.init} is a {seg.arch.backbone} x{seg.arch.width_mult}; "
                              f"train-retrieval needs a mobilenetv2 x{conf.width_mult} segmenter")
        net.backbone.load_state_dict(seg.backbone.state_dict())
    net.to(device)
    init_centres(net, worlds, conf, device)
    return net


@torch.no_grad()
def init_centres(net: MobileNetVLADNet, worlds: list[World], conf: TrainConf, device: torch.device) -> None:
    """k-means (cosine) of local features from sampled training images; assignment weights alpha * c_k
    with alpha such that the nearest centre takes ~100x the second's weight (Nanne's pytorch-NetVLAD)."""
    rng = np.random.default_rng([conf.seed, 41])
    images = [im for w in worlds for im in w.db_images + w.q_images]
    pick = rng.choice(len(images), min(conf.kmeans_images, len(images)), replace=False)
    net.eval()
    feats = []
    for i in pick:
        f = net.local_features(_tensor([images[i]]).to(device))[0].T.cpu().numpy()
        feats.append(f[rng.choice(len(f), min(len(f), 200), replace=False)])
    x = np.concatenate(feats).astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    cv2.setRNGSeed(conf.seed)
    _, _, centres = cv2.kmeans(x, conf.clusters, None, criteria, 3, cv2.KMEANS_PP_CENTERS)
    centres /= np.linalg.norm(centres, axis=1, keepdims=True) + 1e-12
    dots = np.sort(x @ centres.T, axis=1)[:, ::-1]
    alpha = float(-np.log(0.01) / max(np.mean(dots[:, 0] - dots[:, 1]), 1e-6))
    net.netvlad.centers.data = torch.from_numpy(centres.T.copy()).to(device)
    net.netvlad.score_proj.weight.data = torch.from_numpy(alpha * centres).unsqueeze(-1).to(device)


def blocks(net: MobileNetVLADNet) -> list[torch.nn.Module]:
    return list(net.backbone.low_level_features) + list(net.backbone.high_level_features)


def trainable(net: MobileNetVLADNet, conf: TrainConf) -> list[torch.nn.Parameter]:
    for b in blocks(net)[: conf.freeze_until]:
        for p in b.parameters():
            p.requires_grad_(False)
    return [p for p in net.parameters() if p.requires_grad]


@torch.no_grad()
def trunk(net: MobileNetVLADNet, images: list[np.ndarray], conf: TrainConf, device: torch.device) -> list[torch.Tensor]:
    """The frozen blocks' output per image, computed once (they and their BatchNorm never change)."""
    from semloc.plugins.segmentation.deeplab import IMAGENET_MEAN, IMAGENET_STD

    mean = torch.tensor(IMAGENET_MEAN, device=device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=device).view(1, 3, 1, 1)
    net.eval()
    out = []
    for i in range(0, len(images), 16):
        x = (_tensor(images[i: i + 16]).to(device) - mean) / std
        for b in blocks(net)[: conf.freeze_until]:
            x = b(x)
        out += list(x.cpu())
    return out


def head(net: MobileNetVLADNet, x: torch.Tensor, conf: TrainConf) -> torch.Tensor:
    """Unwhitened NetVLAD descriptors from the frozen trunk's output."""
    for b in blocks(net)[conf.freeze_until:]:
        x = b(x)
    f = F.normalize(x.reshape(x.shape[0], x.shape[1], -1), dim=1)
    return net.netvlad(f)


@torch.no_grad()
def describe_cached(net: MobileNetVLADNet, feats: list[torch.Tensor], conf: TrainConf, device: torch.device) -> np.ndarray:
    net.eval()
    return torch.cat([head(net, torch.stack(feats[i: i + 32]).to(device), conf).cpu()
                      for i in range(0, len(feats), 32)]).numpy()


def freeze_bn(net: MobileNetVLADNet) -> None:
    """Batches of 4 triplets are too small for batch statistics: BatchNorm keeps the encoder's."""
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.eval()


def pca_whitening(x: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(W, b) with W = L^-1/2 U^T over the top `dim` principal directions of the rows of x and b = -W mean:
    W x + b has zero mean and identity covariance over x."""
    dim = min(dim, len(x) - 1)
    mean = x.mean(0)
    _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
    lam = s[:dim] ** 2 / (len(x) - 1)
    w = vt[:dim] / np.sqrt(lam + 1e-9)[:, None]
    return w.astype(np.float32), (-w @ mean).astype(np.float32)


@torch.no_grad()
def fit_whitening(net: MobileNetVLADNet, worlds: list[World], dim: int, device: torch.device) -> None:
    """The paper's whitening layer (Linear + L2) from the descriptors of the training images and their
    mirror images."""
    images = [im for w in worlds for im in w.db_images + w.q_images]
    x = np.concatenate([describe(net, images, device, whiten=False),
                        describe(net, [np.ascontiguousarray(im[:, ::-1]) for im in images], device, whiten=False)])
    w, b = pca_whitening(x, dim)
    net.whiten = torch.nn.Linear(x.shape[1], len(w)).to(device)
    net.whiten.weight.data = torch.from_numpy(w).to(device)
    net.whiten.bias.data = torch.from_numpy(b).to(device)
    net.arch["whiten"] = [int(x.shape[1]), int(len(w))]


# -- training --------------------------------------------------------------------------------------------
def _conf_key(conf: TrainConf) -> str:
    """The options that determine each epoch's weights. The learning rate is constant, so `epochs` is not
    one of them: a finished run continues with a larger epochs= (the first N epochs are the same)."""
    d = asdict(conf)
    for k in ("out", "resume", "device", "val", "epochs", "whiten_dim"):
        d.pop(k)
    return json.dumps(d, sort_keys=True)


def export(net: MobileNetVLADNet, path: Path, meta: dict) -> None:
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in net.state_dict().items()}
    atomic_save({"format": SEMLOC_FORMAT, "model_state": state, "arch": dict(net.arch),
                  "resize_max": meta.pop("resize_max"), **meta}, path)


def triplet_loss(d: torch.Tensor, n_neg: int, margin: float) -> torch.Tensor:
    """d: (B * (2 + n_neg), D) descriptors ordered query, positive, negatives per triplet."""
    d = d.view(-1, 2 + n_neg, d.shape[-1])
    q, p, n = d[:, 0], d[:, 1], d[:, 2:]
    dp = ((q - p) ** 2).sum(-1, keepdim=True)
    dn = ((q[:, None] - n) ** 2).sum(-1)
    return F.relu(dp + margin - dn).sum(-1).mean()


def train(conf: TrainConf, on_epoch_end: Callable[[int, dict], None] | None = None) -> dict:
    """Train (or resume) into conf.out; returns {"report", "history", "model"}."""
    from semloc.core.devices import resolve_device
    from semloc.plugins.segmentation.deeplab_train import jitter

    out = Path(conf.out)
    out.mkdir(parents=True, exist_ok=True)
    device = resolve_device(conf.device)
    worlds = [load_world(p, conf.resize_max) for p in conf.data]
    vals = [load_world(p, conf.resize_max) for p in conf.val]
    overlap = {str(Path(p).resolve()) for p in conf.data} & {str(Path(p).resolve()) for p in conf.val}
    if overlap:
        raise SemlocError(f"val worlds {sorted(overlap)} are also training worlds: held-out recall needs other worlds")
    net = build(conf, worlds, device)
    params = trainable(net, conf)
    opt = torch.optim.Adam(params, lr=conf.lr, weight_decay=conf.weight_decay)
    rel = [w.relations(conf) for w in worlds]
    items = [(wi, qi) for wi, (pos, neg) in enumerate(rel) for qi in range(len(pos)) if pos[qi].any() and neg[qi].sum() >= conf.negatives]
    if not items:
        raise DatasetError("no training query has a potential positive and enough negatives; check the worlds' poses")
    skipped = sum(len(w.q_names) for w in worlds) - len(items)
    if skipped:
        logger.info("train-retrieval: %d queries without a potential positive (or negatives) are not used", skipped)
    steps = math.ceil(len(items) / conf.batch_size)
    start, history, best = 0, [], -1.0
    last = out / "last.pt"
    resumed = resume(last, net, opt, _conf_key(conf)) if conf.resume else None
    if resumed:
        start, history, best = resumed
    elif vals:
        rep = recall(net, vals, device, whiten=False)
        history.append({"epoch": 0, "held_out": rep})
        logger.info("epoch 0 (initialization): held-out %s", {c: r["@5"] for c, r in rep.items()})
    feats = []   # per world: (database, queries) x (plain, jittered) frozen-trunk outputs
    for wi, w in enumerate(worlds):
        jit = np.random.default_rng([conf.seed, 53, wi])
        pair = []
        for ims in (w.db_images, w.q_images):
            plain = trunk(net, ims, conf, device)
            pair.append((plain, trunk(net, [jitter(im, jit) for im in ims], conf, device) if conf.color_aug > 0 else plain))
        feats.append(pair)
    for epoch in range(start, conf.epochs):
        rng = np.random.default_rng([conf.seed, 29, epoch])
        torch.manual_seed(int(np.random.default_rng([conf.seed, 13, epoch]).integers(2**62)))
        cache = [(describe_cached(net, f[0][0], conf, device), describe_cached(net, f[1][0], conf, device)) for f in feats]
        net.train()
        freeze_bn(net)
        order = rng.permutation(len(items))
        losses = []
        bar = tqdm(range(steps), desc=f"epoch {epoch + 1}/{conf.epochs}", unit="step", leave=False)
        for s in bar:
            batch = []
            for k in order[s * conf.batch_size: (s + 1) * conf.batch_size]:
                wi, qi = items[k]
                (pos, neg), (f_db, f_q) = rel[wi], feats[wi]
                d_db, d_q = cache[wi]
                dist = ((d_db - d_q[qi]) ** 2).sum(1)
                p = np.flatnonzero(pos[qi])[np.argmin(dist[pos[qi]])]
                negs = np.flatnonzero(neg[qi])
                negs = negs[np.argsort(dist[negs])[: conf.negatives]]
                pick = rng.random(2 + len(negs)) < conf.color_aug
                batch.append(f_q[int(pick[0])][qi])
                batch += [f_db[int(j)][i] for j, i in zip(pick[1:], [p, *negs])]
            d = head(net, torch.stack(batch).to(device), conf)
            loss = triplet_loss(d, conf.negatives, conf.margin)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(loss.item())
            bar.set_postfix(loss=f"{losses[-1]:.3f}")
        stats = {"epoch": epoch + 1, "loss": round(float(np.mean(losses)), 5)}
        if vals:
            rep = recall(net, vals, device, whiten=False)
            stats["held_out"] = rep
            if score(rep) > best:
                best = score(rep)
                atomic_save({"model_state": net.state_dict(), "epoch": epoch + 1, "score": best}, out / "best.pt")
        history.append(stats)
        logger.info("epoch %d: loss %.4f, held-out @5 %s", epoch + 1, stats["loss"],
                    {c: r["@5"] for c, r in stats.get("held_out", {}).items()})
        save_last(last, net, opt, epoch, best, history, _conf_key(conf))
        if on_epoch_end is not None:
            on_epoch_end(epoch, stats)
    chosen = conf.epochs
    if vals and (out / "best.pt").exists():
        ck = torch.load(out / "best.pt", map_location="cpu", weights_only=True)
        net.load_state_dict(ck["model_state"])
        chosen = int(ck["epoch"])
    report = {"epoch": chosen}
    if vals:
        report["unwhitened"] = recall(net, vals, device, whiten=False)
    if conf.whiten_dim:
        fit_whitening(net, worlds, conf.whiten_dim, device)
        if vals:
            report["whitened"] = recall(net, vals, device, whiten=True)
    export(net, out / "model.pt", {"resize_max": conf.resize_max, "epoch": chosen, "trained_with": _conf_key(conf),
                                   "held_out": json.dumps(report)})
    doc = {"conf": asdict(conf), "history": history, "held_out": report,
           "worlds": {"train": list(conf.data), "held_out": list(conf.val)}}
    files.write_text(out / "report.json", json.dumps(doc, indent=1))
    return {"report": report, "history": history, "model": net}
