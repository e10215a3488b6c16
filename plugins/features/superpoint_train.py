"""Training SuperPoint on synthetic worlds from ground-truth correspondences (`semloc train-features`).

SuperPoint's own recipe (DeTone et al. 2018) learns its detector from homographic adaptation of a
MagicPoint bootstrapped on synthetic shapes, and its descriptor from homography-warped pairs. A synthetic
world gives more: real viewpoint changes and every condition with exact geometry. Here:

    pairs        a database image A (it has depth) and an image B of the same place: a query of any
                 condition (day, dusk, night, snow, fog) or another database image, within pos_distance m
                 and pos_angle degrees (the query's depth is ray-cast from the world for the occlusion test)
    warp         each pixel of A with depth -> world -> B; kept where B's depth agrees (not occluded)
    detector     the 65-way cell classification of SuperPoint on keypoint labels: Shi-Tomasi corners of the
                 day database image A, and the same corners warped into B (visible ones), so the detector
                 learns to fire on those points at night, in snow and fog too
    descriptor   SuperPoint's dense cell hinge loss: cells of A and B correspond when A's cell centre warps
                 within 8 px of B's cell centre (lambda_d = 250, m_p = 1, m_n = 0.2 as the paper), averaged
                 over the cell pairs and weighted `desc_weight` against the detector loss
    crops        `crop` (H, W) of A at random, B's crop centred where A's crop lands
    OUT/last.pt after every epoch (resume), OUT/model.pt: a state dict in the official layout
      (magicleap's superpoint_v1.pth keys, float32) that features.superpoint.weights reads,
      OUT/report.json: held-out matching precision and repeatability per condition.

Held-out worlds (`val`) are never trained on. Evaluation per pair (A, B) at full resolution with the
plugin's own frontend (NMS, threshold, descriptor sampling): repeatability = share of A's keypoints
(visible in B) with a B keypoint within `eval_px` of their true position; matching precision = share of
mutual nearest-neighbour matches whose B keypoint lies within eval_px of the true position of A's.
Deterministic for a seed (pair order, crops and initialization derive from (seed, epoch)), so a resumed
run ends with the same weights.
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
from semloc.core.training import atomic_save, end_epoch, load_best, resume_or_start
from semloc.core.types import Camera, Pose
from semloc.plugins.features.superpoint import SuperPointConf, SuperPointNet, frontend

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConf:
    data: list[str] = field(default_factory=list)   # training worlds (synthetic, benchmark layout)
    val: list[str] = field(default_factory=list)    # held-out worlds for the report (never trained on)
    out: str = "superpoint"
    init: str | None = None         # a SuperPoint state dict to fine-tune (None = from scratch)
    crop: list[int] = field(default_factory=lambda: [160, 224])   # H, W (multiples of 8)
    pairs_per_epoch: int = 480
    epochs: int = 10
    batch_size: int = 4             # pairs per step
    lr: float = 1e-3
    corners: int = 600              # Shi-Tomasi corners per database image (detector labels)
    corner_quality: float = 0.01
    corner_distance: int = 4
    pos_distance: float = 10.0
    pos_angle: float = 45.0
    db_pairs: float = 0.25          # share of pairs with a database image as B (day-to-day viewpoint change)
    lambda_d: float = 250.0
    pos_margin: float = 1.0
    neg_margin: float = 0.2
    desc_weight: float = 1.0        # weight of the (mean) descriptor loss against the detector's cross-entropy
    occlusion_tol: float = 0.03     # relative depth agreement for a pixel of A to count as visible in B
    eval_px: float = 3.0
    eval_pairs: int = 40            # held-out pairs scored (spread over the conditions)
    seed: int = 0
    resume: bool = True
    device: str = "cpu"

    def __post_init__(self) -> None:
        if not self.data:
            raise ValueError("data=[WORLD,...] is required: synthetic worlds (synthetic.json, depth/, queries_gt.txt)")
        if len(self.crop) != 2 or min(self.crop) < 32 or any(c % 8 for c in self.crop):
            raise ValueError("crop=[H, W] with sides >= 32 and multiples of 8 is required")
        if self.epochs < 1 or self.batch_size < 1 or self.pairs_per_epoch < self.batch_size:
            raise ValueError("epochs >= 1, batch_size >= 1 and pairs_per_epoch >= batch_size are required")


# -- geometry ------------------------------------------------------------------------------------------------
def warp(depth_a: np.ndarray, cam_a: Camera, pose_a: Pose, depth_b: np.ndarray, cam_b: Camera, pose_b: Pose,
         tol: float) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 2) position in B (COLMAP pixels) of every pixel of A, and (H, W) whether it is visible there:
    A has depth, it projects in front of B and inside it, and B's depth agrees within `tol` (relative)."""
    h, w = depth_a.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    pix = np.stack([u.ravel() + 0.5, v.ravel() + 0.5, np.ones(h * w)])
    z = depth_a.ravel().astype(np.float64)
    xa = np.linalg.inv(cam_a.K) @ pix * z
    xw = pose_a.R.T @ (xa - pose_a.tvec[:, None])
    xb = pose_b.R @ xw + pose_b.tvec[:, None]
    zb = xb[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uvb = (cam_b.K @ xb)[:2] / zb
    uvb = np.nan_to_num(uvb, nan=-1e6, posinf=-1e6, neginf=-1e6)
    hb, wb = depth_b.shape
    col, row = np.floor(uvb[0]).astype(np.int64), np.floor(uvb[1]).astype(np.int64)
    inside = (z > 0) & (zb > 1e-3) & (col >= 0) & (col < wb) & (row >= 0) & (row < hb)
    ok = np.zeros(h * w, bool)
    db = depth_b[np.clip(row, 0, hb - 1), np.clip(col, 0, wb - 1)]
    ok[inside] = np.abs(db[inside] - zb[inside]) <= tol * zb[inside]
    return uvb.T.reshape(h, w, 2).astype(np.float32), ok.reshape(h, w)


def corners(rgb: np.ndarray, conf: TrainConf) -> np.ndarray:
    """(N, 2) Shi-Tomasi corners (COLMAP pixels) of an image: the detector's labels."""
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    pts = cv2.goodFeaturesToTrack(gray, conf.corners, conf.corner_quality, conf.corner_distance)
    return np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2) + 0.5


# -- data ------------------------------------------------------------------------------------------------------
@dataclass
class View:
    name: str
    condition: str
    rgb: np.ndarray
    depth: np.ndarray
    camera: Camera
    pose: Pose


@dataclass
class Pair:
    a: int          # index of the database view
    b: int          # index of the other view
    condition: str  # B's condition ("db" for a database image)


def query_depth(root: Path, names: list[str], poses: dict[str, Pose]) -> dict[str, np.ndarray]:
    """Ray-cast depth of a synthetic world's queries (the benchmark layout stores database depth only)."""
    from semloc.core.synth import world as W

    meta = json.loads((root / "synthetic.json").read_text())
    wd = W.make_world(meta["preset"], int(meta["seed"]), meta.get("night_condition"))
    cam = W.query_camera(wd.preset)
    out, renderers = {}, {}
    for name in names:
        cond = meta["queries"][name]["condition"]
        if cond not in renderers:
            renderers[cond] = wd.renderer(cond)
        out[name] = renderers[cond].cast(cam, poses[name])["depth"].reshape(cam.height, cam.width).astype(np.float32)
    return out


def load_world(path: str, conf: TrainConf) -> tuple[list[View], list[Pair]]:
    root = Path(path)
    if not (root / "synthetic.json").exists():
        raise DatasetError(f"{root} is not a synthetic world (no synthetic.json): train-features ray-casts query depth")
    ds = Dataset.open(root)
    gt = ds.query_ground_truth()
    views = []
    for r in ds.database:
        d = ds.depth(r.name)
        if d is None:
            raise DatasetError(f"{root}: database image {r.name} has no depth")
        views.append(View(r.name, "db", ds.image(r.name).pixels, d, r.camera, r.cam_from_world))
    qs = [q for q in ds.queries if q.name in gt]
    qd = query_depth(root, [q.name for q in qs], gt)
    views += [View(q.name, q.condition or "query", ds.image(q.name).pixels, qd[q.name], q.camera, gt[q.name]) for q in qs]
    n_db = len(ds.database)
    centers = np.array([v.pose.center for v in views])
    axes = np.array([v.pose.R[2] for v in views])
    pairs = []
    for b in range(len(views)):
        dist = np.linalg.norm(centers[:n_db] - centers[b], axis=1)
        ok = (dist <= conf.pos_distance) & (axes[:n_db] @ axes[b] >= np.cos(np.radians(conf.pos_angle)))
        for a in np.flatnonzero(ok):
            if a != b:
                pairs.append(Pair(int(a), b, views[b].condition))
    logger.info("feature data %s: %d views, %d pairs", path, len(views), len(pairs))
    return views, pairs


# -- batches ---------------------------------------------------------------------------------------------------
def _gray(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0


def cell_labels(points: np.ndarray, h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """(h/8, w/8) int64 class per cell: 0..63 = the position of a keypoint in the cell (row-major, one at
    random when several), 64 = no keypoint (SuperPoint's dustbin)."""
    lab = np.full((h // 8, w // 8), 64, np.int64)
    if len(points):
        p = np.floor(points - 0.5).astype(np.int64)   # COLMAP pixels -> array indices
        p = p[(p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)]
        for i in rng.permutation(len(p)):
            x, y = p[i]
            lab[y // 8, x // 8] = (y % 8) * 8 + (x % 8)
    return lab


def covisible_crops(va: View, vb: View, conf, rng: np.random.Generator, tries: int = 8):
    """(warp of A into B (H, W, 2) pixels, its validity (H, W), A crop origin (y0, x0), B crop origin
    (by0, bx0)) for a random `conf.crop` of A of which at least 30 % lands in B, B's crop centred on where
    it lands; None after `tries` crops (shared by the SuperPoint and D2-Net trainers)."""
    uv, ok = warp(va.depth, va.camera, va.pose, vb.depth, vb.camera, vb.pose, conf.occlusion_tol)
    ch, cw = conf.crop
    h, w = va.depth.shape
    hb, wb = vb.depth.shape
    for _ in range(tries):
        y0, x0 = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
        m = ok[y0: y0 + ch, x0: x0 + cw]
        if m.mean() < 0.3:
            continue
        centre = np.median(uv[y0: y0 + ch, x0: x0 + cw][m], axis=0)
        by0 = int(np.clip(round(centre[1] - ch / 2), 0, hb - ch))
        bx0 = int(np.clip(round(centre[0] - cw / 2), 0, wb - cw))
        return uv, ok, (y0, x0), (by0, bx0)
    return None


def make_sample(views: list[View], pair: Pair, kps: dict[int, np.ndarray], conf: TrainConf, rng: np.random.Generator,
                tries: int = 8):
    """(gray A crop, gray B crop, labels A, labels B, (hc*wc, 2) A cell centres in B-crop pixels, (hc*wc,)
    valid) or None when no crop of A sees enough of B."""
    va, vb = views[pair.a], views[pair.b]
    ch, cw = conf.crop
    found = covisible_crops(va, vb, conf, rng, tries)
    if found is None:
        return None
    uv, ok, (y0, x0), (by0, bx0) = found
    off_a, off_b = np.array([x0, y0], np.float32), np.array([bx0, by0], np.float32)
    k = kps[pair.a]
    idx = np.floor(k - 0.5).astype(np.int64)
    vis = ok[idx[:, 1], idx[:, 0]]
    lab_a = cell_labels(k - off_a, ch, cw, rng)
    lab_b = cell_labels(uv[idx[vis, 1], idx[vis, 0]] - off_b, ch, cw, rng)
    cy, cx = np.mgrid[0: ch // 8, 0: cw // 8]
    ci, cj = (cy * 8 + 4 + y0).ravel(), (cx * 8 + 4 + x0).ravel()   # A cell centres (array index; +0.5 below)
    target = uv[ci, cj] - off_b
    valid = ok[ci, cj]
    return (_gray(va.rgb[y0: y0 + ch, x0: x0 + cw]), _gray(vb.rgb[by0: by0 + ch, bx0: bx0 + cw]), lab_a, lab_b,
            target.astype(np.float32), valid)


def detector_loss(semi: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    return F.cross_entropy(semi, labels)


def descriptor_loss(da: torch.Tensor, db: torch.Tensor, target: torch.Tensor, valid: torch.Tensor,
                    conf: TrainConf) -> torch.Tensor:
    """SuperPoint's hinge loss over all cell pairs of one image pair. da, db: (D, hc, wc) unit descriptors;
    target: (hc*wc, 2) where each A cell centre lands in B (pixels of B's crop); valid: (hc*wc,)."""
    d, hc, wc = da.shape
    a = da.reshape(d, -1).T[valid]
    b = db.reshape(d, -1).T
    cy, cx = torch.meshgrid(torch.arange(hc), torch.arange(wc), indexing="ij")
    centres = torch.stack([cx.ravel() * 8 + 4.5, cy.ravel() * 8 + 4.5], 1).to(target)
    s = (torch.cdist(target[valid], centres) <= 8).float()
    dot = a @ b.T
    loss = conf.lambda_d * s * F.relu(conf.pos_margin - dot) + (1 - s) * F.relu(dot - conf.neg_margin)
    return loss.mean() if len(a) else dot.sum() * 0


# -- evaluation ------------------------------------------------------------------------------------------------
@torch.no_grad()
def evaluate(net: SuperPointNet, worlds: list[tuple[list[View], list[Pair]]], conf: TrainConf, device) -> dict:
    """Repeatability and mutual-NN matching precision per condition of B, at full resolution with the
    plugin's frontend (evaluate_matching)."""
    net.eval()
    fc = SuperPointConf()

    def extract(view: View):
        pts, desc, _ = frontend(net, _gray(view.rgb), fc, device)
        return pts[:2].T + 0.5, desc.T
    return evaluate_matching(extract, worlds, conf)


@torch.no_grad()
def evaluate_matching(extract: Callable, worlds: list[tuple[list[View], list[Pair]]], conf) -> dict:
    """Repeatability and mutual-NN matching precision per condition of B for a feature extractor
    (view -> ((N, 2) COLMAP keypoints, (N, D) unit descriptors)), at full resolution; pairs chosen evenly
    over each world's pairs (the same ones every time). Repeatability: share of A's keypoints visible in B
    with a B keypoint within eval_px of their true position; precision: share of mutual nearest-neighbour
    matches whose B keypoint lies within eval_px of the true position of A's."""
    stats: dict[str, dict[str, list]] = {}
    for views, pairs in worlds:
        by_cond: dict[str, list[Pair]] = {}
        for p in pairs:
            by_cond.setdefault(p.condition, []).append(p)
        per = max(1, conf.eval_pairs // max(1, len(by_cond)))
        for cond, ps in sorted(by_cond.items()):
            for p in [ps[i] for i in np.linspace(0, len(ps) - 1, min(per, len(ps))).astype(int)]:
                va, vb = views[p.a], views[p.b]
                uv, ok = warp(va.depth, va.camera, va.pose, vb.depth, vb.camera, vb.pose, conf.occlusion_tol)
                ka, da = extract(va)
                kb, dbb = extract(vb)
                h, w = ok.shape
                ia = np.floor(ka).astype(np.int64)
                ia[:, 0], ia[:, 1] = np.clip(ia[:, 0], 0, w - 1), np.clip(ia[:, 1], 0, h - 1)
                vis = ok[ia[:, 1], ia[:, 0]]
                true = uv[ia[:, 1], ia[:, 0]]                      # COLMAP pixels in B
                s = stats.setdefault(cond, {"repeatable": [], "visible": [], "correct": [], "matches": []})
                if vis.any() and len(kb):
                    dmin = np.min(np.linalg.norm(true[vis][:, None] - kb[None], axis=-1), axis=1)
                    s["repeatable"].append(int((dmin <= conf.eval_px).sum()))
                s["visible"].append(int(vis.sum()))
                if len(da) and len(dbb):
                    sim = da @ dbb.T
                    ab, ba = sim.argmax(1), sim.argmax(0)
                    mutual = np.flatnonzero(ba[ab] == np.arange(len(ab)))
                    good = vis[mutual] & (np.linalg.norm(true[mutual] - kb[ab[mutual]], axis=1) <= conf.eval_px)
                    s["correct"].append(int(good.sum()))
                    s["matches"].append(len(mutual))
    out = {}
    for cond, s in sorted(stats.items()):
        out[cond] = {"pairs": len(s["visible"]),
                     "repeatability": round(sum(s["repeatable"]) / max(1, sum(s["visible"])), 4),
                     "precision": round(sum(s["correct"]) / max(1, sum(s["matches"])), 4),
                     "correct_matches": round(float(np.mean(s["correct"])) if s["correct"] else 0.0, 1)}
    allc = [o for o in out.values()]
    if allc:
        out["all"] = {k: round(float(np.mean([o[k] for o in allc])), 4) for k in ("repeatability", "precision", "correct_matches")}
        out["all"]["pairs"] = sum(o["pairs"] for o in allc)
    return out


def score(rep: dict) -> float:
    return float(rep["all"]["correct_matches"]) if rep else float("nan")


def format_report(rep: dict, title: str) -> str:
    lines = [title, f"{'condition':<10} {'pairs':>5} {'repeat.':>8} {'precision':>9} {'correct/pair':>12}"]
    for cond, r in rep.items():
        lines.append(f"{cond:<10} {r['pairs']:>5} {100 * r['repeatability']:8.1f} {100 * r['precision']:9.1f} "
                     f"{r['correct_matches']:12.1f}")
    return "\n".join(lines)


# -- what both feature trainers share (d2net_train uses these too) ---------------------------------------------
def load_worlds(conf) -> tuple[list, list]:
    """(training worlds, held-out worlds) as load_world gives them; a world in both is an error."""
    overlap = {str(Path(p).resolve()) for p in conf.data} & {str(Path(p).resolve()) for p in conf.val}
    if overlap:
        raise SemlocError(f"val worlds {sorted(overlap)} are also training worlds: the held-out report needs other worlds")
    return [load_world(p, conf) for p in conf.data], [load_world(p, conf) for p in conf.val]


def training_pairs(worlds: list) -> list[tuple[int, Pair]]:
    items = [(wi, p) for wi, (_, pairs) in enumerate(worlds) for p in pairs]
    if not items:
        raise DatasetError("no training pair: no query or database image sees a database image's place")
    return items


def epoch_pairs(items: list[tuple[int, Pair]], conf, rng: np.random.Generator) -> list[int]:
    """One epoch's pairs (indices into items): a share db_pairs with a database image as B, the rest
    queries, in random order."""
    q_items = [i for i, (_, p) in enumerate(items) if p.condition != "db"]
    d_items = [i for i, (_, p) in enumerate(items) if p.condition == "db"]
    n_db = int(round(conf.db_pairs * conf.pairs_per_epoch)) if d_items else 0
    chosen = list(rng.choice(q_items or d_items, conf.pairs_per_epoch - n_db)) + (list(rng.choice(d_items, n_db)) if n_db else [])
    return [chosen[i] for i in rng.permutation(len(chosen))]


def write_report(out: Path, conf, history: list, report: dict) -> None:
    doc = {"conf": asdict(conf), "history": history, "held_out": report,
           "worlds": {"train": list(conf.data), "held_out": list(conf.val)}}
    files.write_text(out / "report.json", json.dumps(doc, indent=1))


# -- training --------------------------------------------------------------------------------------------------
def _conf_key(conf: TrainConf) -> str:
    """The options that determine each epoch's weights; the learning rate is constant, so a finished run
    continues with a larger epochs= (its first epochs are the same)."""
    d = asdict(conf)
    for k in ("out", "resume", "device", "val", "eval_pairs", "eval_px", "epochs"):
        d.pop(k)
    return json.dumps(d, sort_keys=True)


def train(conf: TrainConf, on_epoch_end: Callable[[int, dict], None] | None = None) -> dict:
    """Train (or resume) into conf.out; returns {"report", "history", "model"}."""
    from semloc.core.devices import resolve_device
    from semloc.plugins.features.superpoint import load_superpoint

    out = Path(conf.out)
    out.mkdir(parents=True, exist_ok=True)
    device = resolve_device(conf.device)
    worlds, vals = load_worlds(conf)
    kps = [{i: corners(v.rgb, conf) for i, v in enumerate(views) if v.condition == "db"} for views, _ in worlds]
    torch.manual_seed(conf.seed)
    net = load_superpoint(conf.init) if conf.init else SuperPointNet()
    net.to(device).train()
    opt = torch.optim.Adam(net.parameters(), lr=conf.lr)
    items = training_pairs(worlds)
    steps = math.ceil(conf.pairs_per_epoch / conf.batch_size)
    last = out / "last.pt"
    start, history, best = resume_or_start(last, net, opt, _conf_key(conf), conf.resume)
    for epoch in range(start, conf.epochs):
        rng = np.random.default_rng([conf.seed, 29, epoch])
        torch.manual_seed(int(np.random.default_rng([conf.seed, 13, epoch]).integers(2**62)))
        chosen = epoch_pairs(items, conf, rng)
        net.train()
        losses = []
        bar = tqdm(range(steps), desc=f"epoch {epoch + 1}/{conf.epochs}", unit="step", leave=False)
        for s in bar:
            samples = []
            for k in chosen[s * conf.batch_size: (s + 1) * conf.batch_size]:
                wi, pair = items[k]
                smp = make_sample(worlds[wi][0], pair, kps[wi], conf, rng)
                if smp is not None:
                    samples.append(smp)
            if not samples:
                continue
            x = torch.from_numpy(np.stack([g for smp in samples for g in smp[:2]]))[:, None].to(device)
            semi, desc = net(x)
            labels = torch.from_numpy(np.stack([l for smp in samples for l in smp[2:4]])).to(device)
            det = detector_loss(semi, labels)
            dl = torch.stack([descriptor_loss(desc[2 * i], desc[2 * i + 1], torch.from_numpy(smp[4]).to(device),
                                              torch.from_numpy(smp[5]).to(device), conf) for i, smp in enumerate(samples)]).mean()
            loss = det + conf.desc_weight * dl
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append((det.item(), dl.item()))
            bar.set_postfix(det=f"{losses[-1][0]:.3f}", desc=f"{losses[-1][1]:.3f}")
        stats = {"epoch": epoch + 1, "detector_loss": round(float(np.mean([l[0] for l in losses])), 5),
                 "descriptor_loss": round(float(np.mean([l[1] for l in losses])), 5)}
        rep = evaluate(net, vals, conf, device) if vals else None
        best = end_epoch(net, opt, epoch, stats, rep, score(rep) if vals else None, best, out, history, _conf_key(conf),
                         on_epoch_end)
    if vals:
        load_best(net, out)
    report = evaluate(net, vals, conf, device) if vals else {}
    atomic_save({k: v.float() for k, v in net.state_dict().items()}, out / "model.pt")   # the official layout
    write_report(out, conf, history, report)
    return {"report": report, "history": history, "model": net}
