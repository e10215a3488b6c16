"""The report's page per run (core.report): the run's flags, a bird's-eye view of its map, then per query,
failures first, the paper's Fig. 3-5: the query, its final inliers by feature kind, the map's points
projected by the final pose over the query's segmentation, its top retrieved images framed by ground truth."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from semloc.core.evaluation import metrics as evaluation
from semloc.core.io import files
from semloc.core.io.dataset import Dataset
from semloc.core.report import figures
from semloc.core.report import html as H
from semloc.core.types import Pose

if TYPE_CHECKING:
    from semloc.core.report.model import ReportConf, Run


def poses(doc: dict) -> dict[str, Pose]:
    """The localized queries' poses of a results.json."""
    return {q["name"]: Pose(np.array(q["cam_from_world"][:4]), np.array(q["cam_from_world"][4:]))
            for q in doc["queries"] if q.get("localized") and q.get("cam_from_world")}


def write_text(path: Path, text: str) -> None:
    """A page, under a temporary name, then renamed."""
    files.write_text(path, text)


def slug(name: str) -> str:
    """A file and anchor name for a run or query name (letters, digits, . _ -)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "_"


def _status(q: dict, err: list | None, thresholds) -> tuple[str, str, float]:
    """(css class, text, sort key): failed (no pose or an error), wrong (beyond the finest official
    threshold), right, unknown (no ground truth); within a class the larger position error first."""
    if not q.get("localized"):
        return "failed", "error" if q.get("error") else "not localized", 0.0
    if err is None or thresholds is None:
        return "unknown", "localized (no ground truth)", 0.0
    pos, rot = err
    t, r = thresholds[0]
    if pos <= t and rot <= r:
        return "right", f"within {t:g} m, {r:g}°", -pos
    return "wrong", f"beyond {t:g} m, {r:g}°", -pos


ORDER = {"failed": 0, "wrong": 1, "unknown": 2, "right": 3}


def thresholds(ev: dict | None, condition: str | None):
    if not ev:
        return None
    cond = ev["conditions"].get(condition or "all") or ev["conditions"]["all"]
    return ev["thresholds"][cond["thresholds"]]


@dataclass
class _Page:
    """What one run's page draws from."""

    run: Run
    ds: Dataset
    points: tuple | None            # (SemanticPoints, PointIndex) of the run's map, None without one
    out: Path
    conf: ReportConf

    def __post_init__(self) -> None:
        self.records = {r.name: r for r in (*self.ds.database, *self.ds.queries)}
        self.gt = self.ds.query_ground_truth()
        self.errors = (self.run.eval or {}).get("errors", {})
        self.localize = (self.run.doc.get("config") or {}).get("localize") or {}
        self.dir = slug(self.run.name)


def run_page(run: Run, ds: Dataset, points, map_dir: Path, out: Path, conf: ReportConf) -> str:
    """Writes <run>.html and its pictures; returns the page's file name."""
    pg = _Page(run, ds, points, out, conf)
    entries = []
    for q in run.doc["queries"]:
        st = _status(q, pg.errors.get(q["name"]), thresholds(run.eval, q.get("condition")))
        entries.append((ORDER[st[0]], st[2], q, st))
    entries.sort(key=lambda e: (e[0], e[1]))
    if conf.max_queries is not None:
        entries = entries[: int(conf.max_queries)]
    sections = [_query(pg, q, st) for _, _, q, st in tqdm(entries, desc=f"report {run.name}", unit="query")]
    body = [f"<p>{len(run.doc['queries'])} queries from <code>{H.esc(run.path)}</code>; "
            f"{run.doc.get('num_localized', '?')} localized, {run.doc.get('num_accepted', '?')} accepted; "
            f"{len(sections)} shown below, failures first. <a href=\"index.html\">index</a></p>"]
    if points is not None:
        from semloc.core.localization.localizer import map_up

        est = poses(run.doc)
        names = [q["name"] for q in run.doc["queries"]]
        figures.map_view(points[0].xyz, points[0].labels, map_up(ds.database), out / pg.dir / "map_view.png",
                         np.array([r.cam_from_world.center for r in ds.database if r.cam_from_world is not None]),
                         {n: (pg.gt[n].center if n in pg.gt else None, est[n].center if n in est else None) for n in names})
        body.append(H.figure(f"{pg.dir}/map_view.png", "bird's-eye view of the map",
                             f"the map {H.esc(map_dir)} from above (Cityscapes colours), database cameras (black), "
                             "queries: ground truth (green), estimate (red)", "mapview"))
    else:
        body.append(f"<p class=\"noflag\">no map points at {H.esc(map_dir / 'points.ply')}: no semantic projection "
                    "(pass map_dir=MAP)</p>")
    name = f"{pg.dir}.html"
    title = f"semloc report: {run.name}"
    write_text(out / name, H.page(title, H.header(title, [(run.name, run.flags)]), "\n".join(body + sections)))
    return name


def _query(pg: _Page, q: dict, st) -> str:
    """One query's section: facts, the query, its inliers, its semantic projection, its retrieved images."""
    from semloc.core.io.dataset import DatasetError

    name, rec, err = q["name"], pg.records.get(q["name"]), pg.errors.get(q["name"])
    qs = slug(name)
    facts = [H.esc(q.get("reason") or ""), f"{q.get('num_matches', 0)} matches, {q.get('num_inliers', 0)} inliers ("
             + ", ".join(f"{H.esc(k)} {v}" for k, v in (q.get("inliers_by_kind") or {}).items()) + ")"]
    if err is not None and np.isfinite(err[0]):
        facts.append(f"error {err[0]:.3f} m, {err[1]:.2f}°")
    if q.get("accepted"):
        facts.append("accepted")
    if q.get("fallback"):
        facts.append(f"<span class=\"flag\">{H.esc(q['fallback'])}</span>")
    if "total" in (q.get("timings") or {}):
        facts.append(f"{q['timings']['total']:.2f} s")
    figs = []
    try:
        image = None if rec is None else pg.ds.image(name, rec.camera).pixels
        if rec is None:
            facts.append("not a query of the dataset: no pictures")
    except DatasetError as exc:
        image = None
        facts.append(f"image not readable: {H.esc(exc)}")
    if image is not None:
        h, w = image.shape[:2]
        scale = figures.image_scale(w, h, pg.conf.max_side)
        thumb = f"images/{Path(name).with_suffix('.png')}"
        if not (pg.out / thumb).exists():
            figures.thumbnail(image, pg.out / thumb, pg.conf.thumb_width)
        figs.append(H.figure(thumb, name, "query"))
        inl = {k: np.asarray(v, np.float64).reshape(-1, 2) for k, v in (q.get("inliers") or {}).items()}
        path = f"{pg.dir}/{qs}.inliers.png"
        figures.inlier_picture(image, inl, pg.out / path, scale)
        colours = figures.kind_colours(list(inl))
        legend = ", ".join(f"{H.swatch(colours[k])} {H.esc(k)} {len(v)}" for k, v in inl.items()) or "none (no pose)"
        if "inliers" not in q:
            legend = "not in results.json (written before semloc kept them: localize again)"
        figs.append(H.figure(path, f"final inliers of {name}", f"final inliers: {legend}"))
        figs.append(_semantic(pg, q, image, rec, f"{pg.dir}/{qs}.semantic.png", scale))
    retrieved = [_retrieved(pg, rank, d, pg.gt.get(name)) for rank, d in enumerate((q.get("retrieved") or [])[: pg.conf.top_k], 1)]
    return H.query_section(f"q-{qs}", name, q.get("condition"), st[0], st[1], " · ".join(f for f in facts if f),
                           figs, retrieved)


def _semantic(pg: _Page, q: dict, image: np.ndarray, rec, path: str, scale: float) -> str:
    """The map's points projected by the final pose over the query's segmentation (the run's own label
    map), with the run's visibility options (eq. 1-2)."""
    import cv2

    from semloc.core.semantic import semantic_projection

    if not q.get("segmentation"):
        why = "this run segmented no query (semantic=false)" if "segmentation" in q else \
            "results.json names no segmentation (written before semloc kept it: localize again)"
        return H.figure(None, "", f"{why}: no semantic projection")
    labels = cv2.imread(str(pg.run.path / q["segmentation"]), cv2.IMREAD_UNCHANGED)
    if labels is None or labels.shape != image.shape[:2]:
        return H.figure(None, "", f"{H.esc(q['segmentation'])} missing or not the image's size")
    uv, agree, note = np.zeros((0, 2)), np.zeros(0, bool), "the query's segmentation; no pose: nothing projected"
    if pg.points is None:
        note = "the query's segmentation; no map points: nothing projected"
    elif q.get("cam_from_world"):
        pose = Pose(np.array(q["cam_from_world"][:4]), np.array(q["cam_from_world"][4:]))
        pts, index = pg.points
        margin = float(pg.localize.get("distance_margin", 0.0))
        cand = index.candidates(pose.center, margin)
        proj = semantic_projection(pts if cand is None else pts.subset(cand), pose, rec.camera, labels, margin,
                                   np.radians(float(pg.localize.get("cone_margin_deg", 0.0))),
                                   str(pg.localize.get("visibility", "paper")))
        uv, agree = proj.uv, proj.agree
        note = (f"map points by the final pose over the query's segmentation: {H.swatch(figures.AGREE)} "
                f"{int(agree.sum())} agree, {H.swatch(figures.DISAGREE)} {int((~agree).sum())} disagree")
    figures.semantic_picture(image, labels, uv, agree, pg.out / path, scale)
    return H.figure(path, f"semantic projection of {q['name']}", note)


def _retrieved(pg: _Page, rank: int, d: dict, query_gt: Pose | None) -> str:
    """One retrieved database image: green frame a true neighbour (evaluation.same_scene), red not."""
    name = d["name"]
    rec = pg.records.get(name)
    truth, mark = "unknown", ""
    if query_gt is not None and rec is not None and rec.cam_from_world is not None:
        truth, mark = ("true", " ✓") if evaluation.same_scene(rec.cam_from_world, query_gt) else ("false", " ✗")
    thumb = f"db/{Path(name).with_suffix('.png')}"
    if not (pg.out / thumb).exists():
        figures.thumbnail(pg.ds.image(name).pixels, pg.out / thumb, pg.conf.thumb_width)
    cap = (f"#{rank} {H.esc(name)}{mark}<br>sim {d.get('similarity', 0):.3f} · {d.get('matches', 0)} matches · "
           f"{d.get('temp_inliers', 0)} temp. inliers · score {d.get('semantic_score', 0)}")
    return H.figure(thumb, name, cap, truth)
