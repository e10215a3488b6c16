"""Segmentation: inference time, mIoU per condition, and what the segmenter does to localization.

    python benchmarks/segmentation.py speed                      # s per 640x480 image, each backbone
    python benchmarks/segmentation.py miou WORLD                 # shipped models on a written world
    python benchmarks/segmentation.py localization WORLD OUT     # recall: oracle labels vs shipped model vs none
    python benchmarks/segmentation.py real [own]                 # segmentation=espnetv2's classes on real photos

WORLD is a synthetic world the shipped models were not trained on, e.g. the demo's
(`semloc synth preset=default seed=0 out=WORLD`; the models were trained on seed 1).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch


def speed(repeats: int = 5) -> None:
    from semloc.plugins.segmentation import deeplab as D

    torch.set_num_threads(2)
    rows = [("mobilenetv2 x1.0 os16 (VainF)", D.Arch("mobilenetv2")), ("mobilenetv2 x1.0 os8", D.Arch("mobilenetv2", output_stride=8)),
            ("resnet101 os16 (VainF)", D.Arch("resnet101")),
            ("shipped: mobilenetv2 x0.5, ASPP 64", D.Arch("mobilenetv2", width_mult=0.5, aspp_channels=64, low_project=32))]
    x = torch.randn(1, 3, 480, 640)
    print(f"DeepLabv3+ inference on one 640x480 image, {torch.get_num_threads()} CPU threads (median of {repeats})")
    print(f"{'model':<36} {'params M':>9} {'s/image':>8}")
    for name, arch in rows:
        net = D.DeepLabV3Plus(arch).eval()
        print(f"{name:<36} {sum(p.numel() for p in net.parameters()) / 1e6:>9.2f} {_median_time(net, x, repeats):>8.3f}")
    espnetv2_speed(repeats)


@torch.no_grad()
def _median_time(net, x: torch.Tensor, repeats: int) -> float:
    """Median seconds of net(x) over `repeats` runs after one warm-up run."""
    net(x)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        net(x)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def espnetv2_speed(repeats: int = 5) -> None:
    """ESPNetv2 (s = 2, the authors' Cityscapes architecture, random weights: the time does not depend on
    them) at its authors' 1024 x 512 and at a 640 x 480 image's own size, on 1 and 2 threads."""
    from semloc.plugins.segmentation import espnetv2 as E

    net = E.ESPNetv2Seg().eval().to(memory_format=torch.channels_last)     # as segmentation=espnetv2 runs it
    print(f"\nESPNetv2 s=2.0 ({sum(p.numel() for p in net.parameters()) / 1e6:.2f} M params), median of {repeats}")
    print(f"{'input (W x H)':<16} {'threads':>7} {'s/image':>8}")
    for w, h in ((1024, 512), (640, 480)):
        x = torch.randn(1, 3, h, w).to(memory_format=torch.channels_last)
        for threads in (1, 2):
            torch.set_num_threads(threads)
            print(f"{f'{w} x {h}':<16} {threads:>7} {_median_time(net, x, repeats):>8.3f}")


def miou(world: str) -> None:
    from semloc.core import labels as L
    from semloc.core.io.dataset import Dataset
    from semloc.plugins.segmentation import deeplab as D

    ds = Dataset.open(world)
    items = [(r.name, "db") for r in ds.database] + [(r.name, r.condition or "query") for r in ds.queries]
    models = {name: D.load_model(D.shipped_model_path(name))[0] for name in D.shipped_models()}
    conds = sorted({c for _, c in items})
    confs = {m: {c: 0 for c in conds} for m in models}
    for name, cond in items:
        x = D.normalize(ds.image(name).pixels)
        gt = ds.semantics(name)
        for m, net in models.items():
            with torch.no_grad():
                confs[m][cond] = confs[m][cond] + L.confusion(net(x).argmax(1)[0].numpy(), gt)
    print(f"mIoU (%) of the shipped segmenters on {world}")
    print(f"{'condition':<10} {'images':>6} " + " ".join(f"{m:>12}" for m in models))
    for c in conds:
        n = sum(cc == c for _, cc in items)
        print(f"{c:<10} {n:>6} " + " ".join(f"{100 * L.mean_iou(confs[m][c]):>12.1f}" for m in models))


def localization(world: str, out: str) -> None:
    import semloc
    from semloc import pipeline
    from semloc.commands import evaluate_results

    root = Path(out)
    table = {}
    for seg in ("label_files", "synth"):
        cfg = semloc.compose("localize", [f"dataset.path={world}", f"map_dir={root / ('map_' + seg)}", "out=unused",
                                          f"segmentation={seg}"])
        comps = semloc.api.components(cfg)
        pipeline.build_map(cfg, comps)
        variants = {"semantic": True, "no_semantic": False} if seg == "synth" else {"semantic": True}
        loc = pipeline.Localizer(cfg, comps)
        for variant, res in loc.run(variants).items():
            key = "no semantics" if variant == "no_semantic" else ("oracle labels" if seg == "label_files" else "shipped model")
            pipeline.write_results(root / key.replace(" ", "_"), res, {"segmentation": seg, "semantic": variant == "semantic",
                                                                        "provenance": loc.provenance(variant == "semantic")})
            table[key] = evaluate_results(world, root / key.replace(" ", "_"))
    conds = list(next(iter(table.values()))["conditions"])
    print(f"recall (%) at (0.25 m, 2 deg) / (0.5 m, 5 deg) / (5 m, 10 deg), default pipeline, {world}")
    print(f"{'segmentation':<16} " + " ".join(f"{c:>18}" for c in conds))
    for key, res in table.items():
        cells = ["/".join(f"{100 * v:.0f}" for v in res["conditions"][c]["recall"]["benchmark"]) for c in conds]
        print(f"{key:<16} " + " ".join(f"{x:>18}" for x in cells))


REAL_PHOTOS = {   # ../shared/data folders and file patterns
    "Sceaux castle": "sceaux_castle/images/*.JPG",
    "Sacre Coeur (day)": "hloc_sacre_coeur/mapping/*.jpg",
    "Sacre Coeur (night)": "hloc_sacre_coeur/fork_extra_query/night.jpg",
    "Aachen (3 database, 4 day queries)": "kapture_samples/Aachen-Day-Night/images_upright/*/*.jpg,"
                                          "kapture_samples/Aachen-Day-Night/images_upright/query/day/*/*.jpg",
}


def real(weights: str = "official:espnetv2_city", own_size: bool = False) -> None:
    """Class shares (% of pixels) of segmentation=espnetv2 on the real photos of ../shared/data."""
    import glob

    import cv2

    import semloc
    from semloc.core import labels as L
    from semloc.core.types import Camera, Image

    shared = Path(__file__).resolve().parents[2] / "shared" / "data"
    seg = semloc.create("segmentation", "espnetv2", weights=weights, **({"input_size": None} if own_size else {}))
    print(f"segmentation=espnetv2 ({'own size / 32' if own_size else '1024 x 512'}), % of pixels")
    print("| photos | images | largest classes | sky | vehicles | person + rider |\n|---|---|---|---|---|---|")
    for name, patterns in REAL_PHOTOS.items():
        files = sorted(f for p in patterns.split(",") for f in glob.glob(str(shared / p)))
        counts = np.zeros(256)
        for f in files:
            px = cv2.imread(f, cv2.IMREAD_COLOR)[:, :, ::-1].copy()
            cam = Camera("SIMPLE_PINHOLE", px.shape[1], px.shape[0], [1000.0, px.shape[1] / 2, px.shape[0] / 2])
            counts += np.bincount(seg.segment(Image(f, px, cam)).labels.ravel(), minlength=256)
        share = 100 * counts / counts.sum()
        top = ", ".join(f"{L.NAMES[i] if i < 19 else 'void'} {share[i]:.1f}" for i in np.argsort(-share)[:6])
        print(f"| {name} | {len(files)} | {top} | {share[10]:.1f} | {share[13:19].sum():.1f} | {share[[11, 12]].sum():.1f} |")


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in ("speed", "miou", "localization", "real"):
        sys.exit(__doc__)
    {"speed": lambda: speed(), "miou": lambda: miou(sys.argv[2]), "localization": lambda: localization(sys.argv[2], sys.argv[3]),
     "real": lambda: real(own_size="own" in sys.argv[2:])}[sys.argv[1]]()
