"""Training and fine-tuning DeepLabv3+ on label maps in the benchmark layout (`semloc train-segmenter`);
fine-tuning ESPNetv2 too (init = the authors' Cityscapes file or a semloc export of it).

    images/<name>, semantics/<name>.png (uint8 train ids) of one or more datasets
      -> per-condition selection and held-out split -> augmented crops (scale, flip, colour, night-like)
      -> class-balanced cross-entropy, AdamW with polynomial decay
      -> OUT/last.pt after every epoch (resume), OUT/best.pt (best held-out mIoU), OUT/model.pt (float16,
         weights + architecture only: the file to ship), OUT/report.json (mIoU per condition, per class)

Runs are deterministic for a seed: model init, the epoch's sample order and augmentations, and dropout
all derive from (seed, epoch), so a run resumed from last.pt ends with the same weights as one that was
never interrupted (same machine and thread count).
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

from semloc.core import labels as L
from semloc.core.errors import DatasetError
from semloc.core.io import files
from semloc.core.io.dataset import Dataset
from semloc.core.training import atomic_save, resume_or_start, save_last
from semloc.plugins.segmentation.deeplab import Arch, DeepLabV3Plus, load_model, normalize, predict_logits

logger = logging.getLogger(__name__)

DB_CONDITION = "db"   # condition of database images (conditions.txt covers queries only)


@dataclass(frozen=True)
class TrainConf:
    data: list[str] = field(default_factory=list)             # benchmark-layout dataset folders
    out: str = "segmenter"
    select: dict[str, int | None] = field(default_factory=dict)   # condition -> max train images (None = all); required
    val_fraction: float = 0.15      # held out per condition (at least one image when a condition has two or more)
    init: str | None = None         # checkpoint to fine-tune (None = train from scratch)
    arch: dict = field(default_factory=dict)                  # Arch options (ignored when init is given)
    epochs: int = 30
    batch_size: int = 8
    crop: list[int] = field(default_factory=lambda: [240, 320])        # H, W of training crops
    scale_range: list[float] = field(default_factory=lambda: [0.5, 1.0])
    lr: float = 3e-3
    weight_decay: float = 1e-4
    class_balanced: bool = True     # square-root median-frequency class weights, clipped to [0.5, class_weight_max]
    class_weight_max: float = 5.0
    night_aug: float = 0.3          # probability of the night-like photometric change per crop
    color_aug: float = 0.8          # probability of brightness/contrast/saturation jitter
    rare_crop: float = 0.0          # probability that a crop is centred on a pixel of a rare class
    rare_crop_power: float = 4.0    # the crop's class is drawn with probability ~ class weight ** power
                                    # (poles, signs, people get seen)
    seed: int = 0
    resume: bool = True
    eval_every: int = 1
    device: str = "cpu"

    def __post_init__(self) -> None:
        if not self.data:
            raise ValueError("data=[DATASET,...] is required: folders with images/ and semantics/")
        if not self.select:
            raise ValueError("select={condition: max images or null} is required, e.g. {db: null, day: null}")
        if not 0 <= self.val_fraction < 1:
            raise ValueError("val_fraction must be in [0, 1)")
        if self.epochs < 1 or self.batch_size < 1 or len(self.crop) != 2 or min(self.crop) < 32:
            raise ValueError("epochs >= 1, batch_size >= 1 and crop=[H, W] with sides >= 32 are required")
        if not (0 < self.scale_range[0] <= self.scale_range[1]):
            raise ValueError("scale_range=[lo, hi] with 0 < lo <= hi is required")
        if self.class_weight_max < 0.5 or self.rare_crop_power < 0:
            raise ValueError("class_weight_max >= 0.5 and rare_crop_power >= 0 are required")


@dataclass
class Sample:
    name: str
    condition: str
    rgb: np.ndarray
    labels: np.ndarray


def load_samples(conf: TrainConf) -> tuple[list[Sample], list[Sample]]:
    """(train, held out) samples of the selected conditions, split per condition with the seed."""
    by_cond: dict[str, list[tuple[Dataset, str]]] = {}
    for path in conf.data:
        ds = Dataset.open(path)
        records = [(r.name, DB_CONDITION) for r in ds.database] + [(r.name, r.condition or "query") for r in ds.queries]
        for name, cond in records:
            if cond in conf.select:
                by_cond.setdefault(cond, []).append((ds, name))
    missing = [c for c in conf.select if c not in by_cond]
    if missing:
        raise DatasetError(f"no image of condition(s) {missing} in {conf.data} (database images are '{DB_CONDITION}', "
                           "queries take their condition from conditions.txt)")
    train, val = [], []
    for cond, items in sorted(by_cond.items()):
        order = np.random.default_rng([conf.seed, 97, *cond.encode()]).permutation(len(items))
        n_val = 0 if conf.val_fraction == 0 or len(items) < 2 else max(1, round(conf.val_fraction * len(items)))
        cap = conf.select[cond]
        val_idx, train_idx = order[:n_val], order[n_val:]
        if cap is not None:
            train_idx = train_idx[: int(cap)]
        for idx, dest in ((train_idx, train), (val_idx, val)):
            for i in sorted(idx):
                ds, name = items[i]
                lab = ds.semantics(name)
                if lab is None:
                    raise DatasetError(f"no label map for {name!r}: expected {ds.root}/semantics/{Path(name).with_suffix('.png')}")
                rgb = ds.image(name).pixels
                if lab.shape != rgb.shape[:2]:
                    raise DatasetError(f"label map of {name!r} is {lab.shape[::-1]}, its image {rgb.shape[1::-1]}")
                dest.append(Sample(name, cond, rgb, lab))
    if not train:
        raise DatasetError("the selection leaves no training image; widen `select`")
    logger.info("segmenter data: %d train, %d held out (%s)", len(train), len(val),
                ", ".join(f"{c}: {sum(s.condition == c for s in train)}+{sum(s.condition == c for s in val)}" for c in by_cond))
    return train, val


# -- augmentation ----------------------------------------------------------------------------------------
def night_like(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A photometric night: darker with a gamma, a warm or cold cast, a few lamp-like glows, sensor noise
    amplified by the gain a camera would apply, and a slight blur."""
    x = (rgb.astype(np.float32) / 255.0) ** rng.uniform(1.4, 2.6) * rng.uniform(0.03, 0.35)
    x *= np.array([rng.uniform(0.8, 1.3), rng.uniform(0.8, 1.1), rng.uniform(0.6, 1.3)], np.float32)
    h, w = x.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    for _ in range(int(rng.integers(0, 4))):
        cy, cx, r = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(0.05, 0.3) * max(h, w)
        glow = np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * r * r))[..., None]
        x += glow * rng.uniform(0.05, 0.4) * np.array([1.0, 0.8, 0.5], np.float32) * (x + 0.05)
    gain = rng.uniform(1.0, 3.0)
    x = x * gain + rng.normal(0, rng.uniform(0.005, 0.03), x.shape).astype(np.float32)
    if rng.random() < 0.5:
        x = cv2.GaussianBlur(x, (3, 3), 0)
    return (np.clip(x, 0, 1) * 255).astype(np.uint8)


def jitter(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    x = rgb.astype(np.float32)
    x = (x - 128) * rng.uniform(0.7, 1.3) + 128 + rng.uniform(-30, 30)
    grey = x.mean(2, keepdims=True)
    x = grey + (x - grey) * rng.uniform(0.6, 1.4)
    return np.clip(x, 0, 255).astype(np.uint8)


def augment(s: Sample, conf: TrainConf, rng: np.random.Generator,
            weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A random crop (scaled, maybe flipped) of a sample; labels are resized with nearest neighbour and
    padded with void where the crop leaves the image. With probability conf.rare_crop (and class
    `weights`), the crop is centred on a pixel of a class drawn with probability proportional to its weight."""
    ch, cw = conf.crop
    scale = rng.uniform(*conf.scale_range)
    h, w = s.labels.shape
    nh, nw = max(1, round(h * scale)), max(1, round(w * scale))
    rgb = cv2.resize(s.rgb, (nw, nh), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    lab = cv2.resize(s.labels, (nw, nh), interpolation=cv2.INTER_NEAREST)
    out_rgb = np.zeros((ch, cw, 3), np.uint8)
    out_lab = np.full((ch, cw), L.VOID, np.uint8)
    y0, x0 = int(rng.integers(0, max(1, nh - ch + 1))), int(rng.integers(0, max(1, nw - cw + 1)))
    if weights is not None and conf.rare_crop > 0 and rng.random() < conf.rare_crop:
        present = np.unique(lab)
        present = present[present < len(weights)]
        if len(present):
            p = weights[present] / weights[present].sum()
            cls = int(rng.choice(present, p=p))
            rows, cols = np.nonzero(lab == cls)
            i = int(rng.integers(len(rows)))
            y0 = int(np.clip(rows[i] - ch // 2, 0, max(0, nh - ch)))
            x0 = int(np.clip(cols[i] - cw // 2, 0, max(0, nw - cw)))
    crop_rgb, crop_lab = rgb[y0: y0 + ch, x0: x0 + cw], lab[y0: y0 + ch, x0: x0 + cw]
    out_rgb[: crop_rgb.shape[0], : crop_rgb.shape[1]] = crop_rgb
    out_lab[: crop_lab.shape[0], : crop_lab.shape[1]] = crop_lab
    if rng.random() < 0.5:
        out_rgb, out_lab = out_rgb[:, ::-1], out_lab[:, ::-1]
    if rng.random() < conf.color_aug:
        out_rgb = jitter(out_rgb, rng)
    if rng.random() < conf.night_aug:
        out_rgb = night_like(out_rgb, rng)
    return np.ascontiguousarray(out_rgb), np.ascontiguousarray(out_lab)


def class_weights(samples: list[Sample], num_classes: int, max_weight: float = 5.0) -> torch.Tensor:
    """Softened median frequency balancing (Eigen & Fergus 2015): w_c = sqrt(median(f) / f_c) over
    present classes, clipped to [0.5, max_weight]; absent classes get weight 1. The square root keeps the
    large classes (road, building, sky) from being given up for the rare ones; rare_crop shows those more
    often. A large max_weight buys recall of the rare classes with false positives (lower IoU)."""
    counts = np.zeros(num_classes, np.float64)
    for s in samples:
        counts += np.bincount(s.labels.ravel(), minlength=256)[:num_classes]
    freq = counts / max(counts.sum(), 1)
    w = np.ones(num_classes)
    present = freq > 0
    w[present] = np.clip(np.sqrt(np.median(freq[present]) / freq[present]), 0.5, max_weight)
    return torch.tensor(w, dtype=torch.float32)


# -- evaluation ------------------------------------------------------------------------------------------
@torch.no_grad()
def evaluate(model: torch.nn.Module, samples: list[Sample], device: torch.device, window: int | None = None) -> dict:
    """mIoU per condition (and over all samples) with per-class IoU; the model runs on whole images."""
    model.eval()
    confs: dict[str, np.ndarray] = {}
    # a class beyond the 19 (ESPNetv2's background) is a predicted void: an error for the true class
    n = min(model.arch.num_classes, L.NUM_CLASSES) if hasattr(model, "arch") else L.NUM_CLASSES
    for s in samples:
        pred = predict_logits(model, normalize(s.rgb).to(device), window).argmax(1)[0].cpu().numpy()
        c = L.confusion(pred, s.labels, n)
        confs[s.condition] = confs.get(s.condition, 0) + c
        confs["all"] = confs.get("all", 0) + c
    report = {}
    for cond, c in confs.items():
        per_class = L.iou(c)
        report[cond] = {"miou": L.mean_iou(c), "images": sum(s.condition == cond for s in samples) if cond != "all" else len(samples),
                        "iou": {L.NAMES[i]: round(float(v), 4) for i, v in enumerate(per_class) if c[i].sum() > 0}}
    return report


def format_report(report: dict, title: str) -> str:
    lines = [title, f"{'condition':<10} {'images':>6} {'mIoU':>6}"]
    for cond, r in report.items():
        lines.append(f"{cond:<10} {r['images']:>6} {100 * r['miou']:6.1f}")
    return "\n".join(lines)


# -- training --------------------------------------------------------------------------------------------
def _initial_model(path: str) -> torch.nn.Module:
    """The model to fine-tune: DeepLabv3+ (VainF's or semloc's checkpoint) or ESPNetv2 (its authors' or
    semloc's), told apart by the file's contents."""
    from semloc.plugins.segmentation import deeplab, espnetv2

    ckpt = deeplab.load_checkpoint(path)
    if espnetv2.is_checkpoint(ckpt):
        return espnetv2.load_model(path)
    return load_model(path, ckpt=ckpt)[0]


def _epoch_seed(seed: int, epoch: int) -> int:
    return int(np.random.default_rng([seed, 13, epoch]).integers(2**62))


def export(model: torch.nn.Module, path: Path, meta: dict) -> None:
    """The shippable file: float16 weights (loaded back into float32) + architecture + label set."""
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    atomic_save({"model_state": state, "arch": model.arch.to_dict(), "label_set": "train_id", **meta}, path)


def train(conf: TrainConf, on_epoch_end: Callable[[int, dict], None] | None = None) -> dict:
    """Train (or resume) into conf.out; returns the final report. `on_epoch_end(epoch, stats)` runs after
    each epoch's checkpoint is written (progress hooks; raising there interrupts the run)."""
    from semloc.core.devices import resolve_device

    out = Path(conf.out)
    out.mkdir(parents=True, exist_ok=True)
    device = resolve_device(conf.device)
    train_set, val_set = load_samples(conf)
    torch.manual_seed(conf.seed)
    if conf.init:
        model = _initial_model(conf.init)
        model.train()
    else:
        model = DeepLabV3Plus(Arch(**conf.arch))
    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=conf.lr, weight_decay=conf.weight_decay)
    iters_per_epoch = math.ceil(len(train_set) / conf.batch_size)
    total = conf.epochs * iters_per_epoch
    balanced = class_weights(train_set, model.arch.num_classes, conf.class_weight_max)
    weights = balanced.to(device) if conf.class_balanced else None
    crop_weights = balanced.numpy() ** conf.rare_crop_power if conf.rare_crop > 0 else None
    last = out / "last.pt"
    start, history, best = resume_or_start(last, model, opt, _conf_key(conf), conf.resume)
    for epoch in range(start, conf.epochs):
        model.train()
        rng = np.random.default_rng([conf.seed, 29, epoch])
        torch.manual_seed(_epoch_seed(conf.seed, epoch))
        order = rng.permutation(len(train_set))
        losses = []
        bar = tqdm(range(iters_per_epoch), desc=f"epoch {epoch + 1}/{conf.epochs}", unit="batch", leave=False)
        for it in bar:
            step = epoch * iters_per_epoch + it
            for g in opt.param_groups:
                g["lr"] = conf.lr * (1 - step / total) ** 0.9
            batch = [augment(train_set[i], conf, rng, crop_weights) for i in order[it * conf.batch_size: (it + 1) * conf.batch_size]]
            x = torch.cat([normalize(b[0]) for b in batch]).to(device)
            y = torch.from_numpy(np.stack([b[1] for b in batch]).astype(np.int64)).to(device)
            if len(batch) == 1 and model.training:   # BatchNorm needs two values per channel
                x, y = torch.cat([x, x.flip(-1)]), torch.cat([y, y.flip(-1)])
            loss = F.cross_entropy(model(x), y, weight=weights, ignore_index=L.VOID)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(loss.item())
            bar.set_postfix(loss=f"{losses[-1]:.3f}")
        stats = {"epoch": epoch + 1, "loss": float(np.mean(losses))}
        if val_set and ((epoch + 1) % conf.eval_every == 0 or epoch + 1 == conf.epochs):
            rep = evaluate(model, val_set, device)
            stats["miou"] = {c: round(r["miou"], 4) for c, r in rep.items()}
            if rep["all"]["miou"] > best:
                best = rep["all"]["miou"]
                export(model, out / "best.pt", {"best_score": best, "epoch": epoch + 1})
        history.append(stats)
        logger.info("epoch %d: %s", epoch + 1, stats)
        save_last(last, model, opt, epoch, best, history, _conf_key(conf), cur_itrs=(epoch + 1) * iters_per_epoch,
                  arch=model.arch.to_dict())
        if on_epoch_end is not None:
            on_epoch_end(epoch, stats)
    report = evaluate(model, val_set, device) if val_set else {}
    export(model, out / "model.pt", {"best_score": report.get("all", {}).get("miou", float("nan")), "epoch": conf.epochs,
                                     "trained_with": _conf_key(conf)})
    doc = {"conf": asdict(conf), "history": history, "held_out": report,
           "split": {"train": [s.name for s in train_set], "held_out": [s.name for s in val_set]}}
    files.write_text(out / "report.json", json.dumps(doc, indent=1))
    return {"report": report, "history": history, "model": model}


def _conf_key(conf: TrainConf) -> str:
    """The options that determine the weights (not where they go or whether to resume)."""
    d = asdict(conf)
    for k in ("out", "resume", "device"):
        d.pop(k)
    return json.dumps(d, sort_keys=True)
