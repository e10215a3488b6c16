"""The report's pictures (matplotlib, Agg; no pyplot state): each function draws arrays it is given into
one PNG, written under a temporary name and renamed.

Pictures over an image are drawn at the image's pixel grid times `scale`: the axes fill the figure and
span the image in COLMAP's convention (pixel j covers [j, j + 1)), so a point (x, y) lands in the PNG's
pixel (floor(x * scale), floor(y * scale)). That is what the pixel checks of the tests rely on.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from semloc.core.io import files
from semloc.core.labels import colorize

#: Feature kinds' colours (RGB 0..255) in the inlier pictures, as the paper's Fig. 3 tells SIFT from R2D2;
#: other kinds take KIND_CYCLE in the order they come.
KIND_COLOURS: dict[str, tuple[int, int, int]] = {
    "sift": (0, 170, 255), "rootsift": (0, 170, 255),        # blue
    "r2d2": (255, 140, 0), "r2d2_paper": (255, 140, 0),      # orange
    "superpoint": (230, 0, 230), "d2net": (255, 230, 0),
}
KIND_CYCLE: tuple[tuple[int, int, int], ...] = ((0, 200, 120), (200, 60, 255), (255, 80, 80), (120, 255, 255))
AGREE, DISAGREE = (0, 230, 0), (255, 30, 30)            # semantic projection: map label = query label, or not
MARKER_RADIUS = 3.0                                       # px of the picture: an inlier's filled disc


def kind_colours(kinds: Sequence[str]) -> dict[str, tuple[int, int, int]]:
    """A colour per feature kind: KIND_COLOURS, then KIND_CYCLE for kinds it does not name."""
    out, cycle = {}, iter(KIND_CYCLE * (1 + len(kinds) // len(KIND_CYCLE)))
    for k in kinds:
        out[k] = KIND_COLOURS.get(k) or next(cycle)
    return out


def _rgb(c: tuple[int, int, int]) -> tuple[float, float, float]:
    return tuple(v / 255 for v in c)


def _save(fig, path: Path, dpi: float = 100) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    with files.atomic_path(path, ".tmp.png") as tmp:
        fig.savefig(tmp, dpi=dpi)
    return path


def _image_axes(width: int, height: int, scale: float, dpi: float = 100):
    """(figure, axes) whose axes fill a figure of round(width * scale) x round(height * scale) pixels and
    span the image's pixel coordinates [0, width] x [0, height] (y down)."""
    from matplotlib.figure import Figure

    w, h = max(1, round(width * scale)), max(1, round(height * scale))
    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.set_axis_off()
    return fig, ax


def _discs(ax, xy: np.ndarray, colour, scale: float, radius: float = MARKER_RADIUS, edge: bool = True) -> None:
    """Filled discs of `radius` picture pixels centred on image coordinates xy (N, 2). Drawn as ellipses in
    data units, not scatter markers: Agg places a marker on the nearest pixel centre (up to a pixel off)."""
    from matplotlib.collections import EllipseCollection

    if not len(xy):
        return
    d = np.full(len(xy), 2 * radius / scale)       # image units: one is `scale` picture pixels
    ax.add_collection(EllipseCollection(d, d, np.zeros(len(xy)), units="xy", offsets=xy, offset_transform=ax.transData,
                                        facecolors=[_rgb(colour)], edgecolors="black" if edge else "none",
                                        linewidths=0.6 if edge else 0))


def image_scale(width: int, height: int, max_side: int | None) -> float:
    """The factor that brings an image's longer side to at most max_side pixels (1: no larger)."""
    return 1.0 if not max_side else min(1.0, float(max_side) / max(width, height))


def inlier_picture(pixels: np.ndarray, inliers: Mapping[str, np.ndarray], path: Path, scale: float = 1.0) -> Path:
    """The query with the final pose's inlier keypoints as filled discs, one colour per feature kind
    (kind_colours); kinds drawn in the given order.

    Args:
        pixels: (H, W, 3) uint8 RGB query image.
        inliers: {kind: (N, 2) keypoints in px, COLMAP convention}.
    """
    h, w = pixels.shape[:2]
    fig, ax = _image_axes(w, h, scale)
    ax.imshow(pixels, extent=(0, w, h, 0), interpolation="antialiased" if scale < 1 else "nearest")
    for kind, colour in kind_colours(list(inliers)).items():
        _discs(ax, np.asarray(inliers[kind], np.float64).reshape(-1, 2), colour, scale)
    return _save(fig, path)


def semantic_picture(pixels: np.ndarray, labels: np.ndarray, uv: np.ndarray, agree: np.ndarray, path: Path,
                     scale: float = 1.0, alpha: float = 0.55) -> Path:
    """The query's segmentation (Cityscapes colours, `alpha` over the image) with the map's points projected
    by the final pose: AGREE where the point's label is the query's there, DISAGREE where not."""
    h, w = pixels.shape[:2]
    base = (alpha * colorize(labels) + (1 - alpha) * pixels).astype(np.uint8)
    fig, ax = _image_axes(w, h, scale)
    ax.imshow(base, extent=(0, w, h, 0), interpolation="nearest")
    agree = np.asarray(agree, bool)
    for mask, colour in ((~agree, DISAGREE), (agree, AGREE)):
        _discs(ax, np.asarray(uv, np.float64)[mask], colour, scale, radius=1.6, edge=False)
    return _save(fig, path)


def thumbnail(pixels: np.ndarray, path: Path, width: int = 200) -> Path:
    """A database or query image at `width` px (never enlarged), as PNG."""
    import cv2

    h, w = pixels.shape[:2]
    if w > width:
        pixels = cv2.resize(pixels, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(pixels[..., ::-1]))
    files.write_bytes(path, buf.tobytes())
    return path


def error_cdfs(errors: Mapping[str, tuple[np.ndarray, np.ndarray]], thresholds: Sequence[tuple[float, float]],
               path: Path, title: str = "") -> Path:
    """Recall (% of queries) against the position and the rotation error threshold, one line per run
    ({run: (position errors m, rotation errors deg)}, inf = not localized), the benchmark's three
    thresholds marked."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, NullFormatter

    fig = Figure(figsize=(10, 3.6), dpi=100)       # margins by hand: constrained layout of log axes costs 1-2 s
    axes = fig.subplots(1, 2)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.14, top=0.84, wspace=0.22)
    styles = ["-", "--", "-.", ":"]
    for k, (unit, lo, hi, col) in enumerate((("m", 0.01, 100.0, 0), ("deg", 0.1, 180.0, 1))):
        ax = axes[k]
        grid = np.geomspace(lo, hi, 400)
        for i, (run, errs) in enumerate(errors.items()):
            e = np.asarray(errs[col], np.float64)
            rec = 100 * (e[None] <= grid[:, None]).mean(1) if len(e) else np.zeros_like(grid)
            ax.plot(grid, rec, styles[i % len(styles)], label=f"{run} ({len(e)})", color=f"C{i}")
        for t in thresholds:
            ax.axvline(t[col], color="0.5", lw=0.8, ls=":")
            ax.text(t[col], 101, f"{t[col]:g}", ha="center", va="bottom", fontsize=8, color="0.35")
        ax.set_xscale("log")
        ax.set_xlim(lo, hi)
        ax.xaxis.set_major_locator(FixedLocator([v for v in (0.01, 0.1, 1, 10, 100) if lo <= v <= hi]))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))   # plain text: mathtext's 10^x is slow
        ax.xaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))              # 2 and 5 per decade, not 8 (ticks cost)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_ylim(0, 100)
        ax.set_xlabel(f"{'position' if col == 0 else 'rotation'} error threshold ({unit})")
        ax.set_ylabel("queries within (%)")
        ax.grid(alpha=0.3, lw=0.4)
    axes[0].legend(fontsize=8, loc="upper left")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def grouped_bars(groups: Sequence[str], series: Mapping[str, Sequence[float]], path: Path, ylabel: str,
                 title: str = "") -> Path:
    """Bars per group (x: conditions) and series (colours: pipelines); NaN bars are left out."""
    from matplotlib.figure import Figure

    n = max(1, len(series))
    fig = Figure(figsize=(max(6, 1.2 * len(groups) * n / 2 + 2), 3.8), dpi=100, layout="constrained")
    ax = fig.subplots()
    x = np.arange(len(groups))
    width = 0.8 / n
    for i, (name, vals) in enumerate(series.items()):
        vals = np.asarray(vals, np.float64)
        bars = ax.bar(x + (i - (n - 1) / 2) * width, np.nan_to_num(vals), width, label=name, color=f"C{i}")
        for b, v in zip(bars, vals):
            if np.isfinite(v):
                ax.text(b.get_x() + b.get_width() / 2, b.get_height() + 1, f"{v:.0f}", ha="center", fontsize=6)
    ax.set_xticks(x, groups)
    ax.set_ylim(0, 105)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8, ncols=min(n, 4), loc="upper center", bbox_to_anchor=(0.5, -0.12))
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)


def stacked_bars(names: Sequence[str], parts: Mapping[str, Sequence[float]], path: Path, ylabel: str,
                 title: str = "") -> Path:
    """One bar per name (pipelines) stacked by part (stages), in the given orders."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(max(5, 1.0 * len(names) + 3), 3.8), dpi=100, layout="constrained")
    ax = fig.subplots()
    bottom = np.zeros(len(names))
    for i, (part, vals) in enumerate(parts.items()):
        vals = np.nan_to_num(np.asarray(vals, np.float64))
        ax.bar(names, vals, 0.6, bottom=bottom, label=part, color=f"C{i % 10}")
        bottom += vals
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1))
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)


def map_box(points: np.ndarray, *others: np.ndarray | None, margin: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """The bird's-eye view's axes: the box around the map's points (1st to 99th percentile per axis) and
    `others` (the database cameras, the ground-truth query centres; None skipped), widened by `margin` of
    its larger side on each side."""
    pts = [np.percentile(points, [1, 99], axis=0)] if points is not None and len(points) else []
    pts += [np.atleast_2d(q) for q in others if q is not None and len(q)]
    allp = np.concatenate(pts) if pts else np.zeros((1, 2))
    lo, hi = allp.min(0), allp.max(0)
    pad = margin * np.maximum(hi - lo, 1e-6).max()
    return lo - pad, hi + pad


def border_point(start: np.ndarray, end: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """Where the segment from `start` (inside the box lo..hi) to `end` leaves the box; None when `end` is inside."""
    start, end = np.asarray(start, np.float64), np.asarray(end, np.float64)
    if np.all(end >= lo) and np.all(end <= hi):
        return None
    d = end - start
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (hi - start) / d, np.where(d < 0, (lo - start) / d, np.inf))
    return start + max(0.0, float(t.min())) * d


def map_view(xyz: np.ndarray, labels: np.ndarray, up: np.ndarray, path: Path, cameras: np.ndarray | None = None,
             queries: Mapping[str, tuple[np.ndarray | None, np.ndarray | None]] | None = None,
             max_points: int = 200_000, seed: int = 0) -> Path:
    """A bird's-eye view of the semantic map (points in Cityscapes colours, seen along -up), database
    camera centres (black), and per query its ground-truth centre (green) and estimated centre (red),
    joined by a line. The axes stay on the map (map_box); an estimate off it is an arrow at the border,
    labelled with its distance from the ground truth (so one pose a million metres off does not shrink
    the map to a dot)."""
    from matplotlib.figure import Figure

    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    a = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    plane = np.stack([a, b], 1)                              # world -> (a, b) ground-plane coordinates
    idx = np.arange(len(xyz))
    if len(idx) > max_points:
        idx = np.sort(np.random.default_rng(seed).choice(len(idx), max_points, replace=False))
    p = np.asarray(xyz)[idx] @ plane
    c = None if cameras is None or not len(cameras) else np.asarray(cameras) @ plane
    flat = {name: (None if gt is None else np.asarray(gt) @ plane, None if est is None else np.asarray(est) @ plane)
            for name, (gt, est) in (queries or {}).items()}
    lo, hi = map_box(p, c, *(g for g, _ in flat.values()))
    fig = Figure(figsize=(6, 6), dpi=100, layout="constrained")
    ax = fig.subplots()
    ax.scatter(p[:, 0], p[:, 1], s=1.0, c=colorize(np.asarray(labels)[idx]) / 255, linewidths=0, rasterized=True)
    if c is not None:
        ax.scatter(c[:, 0], c[:, 1], s=6, c="black", marker="s", label="database cameras")
    first = {"gt": True, "on": True, "off": True}    # each legend entry once

    def label(key: str, text: str) -> str | None:
        was, first[key] = first[key], False
        return text if was else None

    for g, e in flat.values():
        if g is not None:
            ax.scatter(*g, s=18, c="lime", edgecolors="black", linewidths=0.5, label=label("gt", "query (ground truth)"))
        if e is None:
            continue
        start = g if g is not None else (lo + hi) / 2
        edge = border_point(start, e, lo, hi)
        if edge is None:
            ax.scatter(*e, s=18, c="red", marker="X", linewidths=0.3, label=label("on", "query (estimate)"))
            if g is not None:
                ax.plot([g[0], e[0]], [g[1], e[1]], color="red", lw=0.6)
            continue
        # off the map: an arrow to the border towards it, with its distance (from the ground truth, else the map's centre)
        ax.annotate("", xy=edge, xytext=start, arrowprops={"arrowstyle": "-|>", "color": "red", "lw": 0.8})
        inward = -(edge - start) / max(float(np.linalg.norm(edge - start)), 1e-12) * 16     # points, off the arrow head
        ax.annotate(f"{float(np.linalg.norm(e - start)):.3g}", xy=edge, fontsize=7, color="red", ha="center", va="center",
                    xytext=(inward[0] - 8 * (abs(inward[1]) > abs(inward[0])), inward[1]), textcoords="offset points",
                    bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.7})
        if first["off"]:
            ax.plot([], [], color="red", marker=">", lw=0.8, label=label("off", "estimate off the map (distance)"))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("map units (ground plane)")
    if cameras is not None or queries:
        ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path)
