"""`semloc report RESULTS`: what a run did, as pictures (the paper's Fig. 3-5 for every query), in one
self-contained folder RESULTS/report/ (index.html, one page per run, PNGs), readable offline.

    runs     RESULTS itself (RESULTS/results.json), or its sub-folders holding one (`demo`: semantic/,
             no_semantic/; `compare`: results/<pipeline>/, with comparison.json beside)
    index    each run's flags, a recall table, recall-versus-threshold curves per condition (position
             and rotation), and for `compare` recall per condition and pipeline and time per stage
    run page the run's flags, a bird's-eye view of the map with the queries, then per query (failures
             first): the query, its final inliers coloured by feature kind, the map's points projected
             by the final pose over the query's segmentation (agreeing vs disagreeing), and its top
             retrieved database images framed green/red by ground truth

Everything drawn comes from results.json (poses, retrieved images, inlier keypoints), eval.json (or the
dataset's ground truth), RESULTS/segmentation/ and the map's points.ply: the report computes no pose.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from semloc.core.errors import SemlocError
from semloc.core.evaluation import metrics as evaluation
from semloc.core.io.dataset import Dataset
from semloc.core.report import figures
from semloc.core.report import html as H
from semloc.core.report.model import ReportConf, Run
from semloc.core.report.pages import poses, run_page, slug, thresholds, write_text

logger = logging.getLogger(__name__)


def find_runs(root: Path) -> list[Run]:
    """RESULTS itself when it holds results.json, else every sub-folder (and results/<name>/) that does."""
    root = Path(root)
    if (root / "results.json").is_file():
        found = [root]
    else:
        found = sorted(p.parent for p in [*root.glob("*/results.json"), *root.glob("results/*/results.json")])
    runs = []
    for path in found:
        try:
            doc = json.loads((path / "results.json").read_text())
        except (OSError, ValueError) as exc:
            raise SemlocError(f"{path / 'results.json'} does not read ({exc}); run `semloc localize` again") from None
        ev = json.loads((path / "eval.json").read_text()) if (path / "eval.json").is_file() else None
        name = path.name if path != root else (path.name or "run")
        flags = (doc.get("provenance") or {}).get("flags")
        runs.append(Run(name, path, doc, ev, list(flags) if flags is not None else ["provenance unknown (results.json has none)"]))
    return runs


def _config_path(run: Run, given: str | None, key: str, what: str) -> Path:
    if given:
        return Path(given)
    node = run.doc.get("config") or {}
    value = node.get("dataset", {}).get("path") if key == "dataset" else node.get(key)
    if not value:
        raise SemlocError(f"{run.path / 'results.json'} does not name its {what}; pass {key}={what.upper()} "
                          f"to `semloc report`")
    return Path(value)


class _Sources:
    """Datasets and maps by path, opened once for every run that uses them."""

    def __init__(self) -> None:
        self.datasets: dict[Path, Dataset] = {}
        self.maps: dict[Path, tuple | None] = {}

    def dataset(self, path: Path, run: Run) -> Dataset:
        if not path.is_dir():
            raise SemlocError(f"the dataset of {run.path} ({path}) is not there (a path relative to another folder?); "
                              "pass dataset=DATASET to `semloc report`")
        if path not in self.datasets:
            self.datasets[path] = Dataset.open(path)
        return self.datasets[path]

    def points(self, path: Path):
        """(SemanticPoints, PointIndex) of a map, or None when its points.ply is not there."""
        from semloc.core.io.mapdir import read_points_ply
        from semloc.core.semantic import PointIndex

        if path not in self.maps:
            ply = path / "points.ply"
            if ply.is_file():
                pts = read_points_ply(ply)
                self.maps[path] = (pts, PointIndex(pts))
            else:
                logger.warning("report: %s is missing; the pages show no semantic projection", ply)
                self.maps[path] = None
        return self.maps[path]


def write_report(results: str | Path, conf: ReportConf = ReportConf()) -> Path:
    """Write the report of RESULTS (a run or a folder of runs); returns the path of index.html."""
    root = Path(results)
    runs = find_runs(root)
    if not runs:
        raise SemlocError(f"{root} holds no results.json (nor do its sub-folders): run `semloc localize ... out={root}`")
    out = Path(conf.out) if conf.out else root / "report"
    out.mkdir(parents=True, exist_ok=True)
    src = _Sources()
    pages = []
    for run in runs:
        ds = src.dataset(_config_path(run, conf.dataset, "dataset", "dataset"), run)
        run.conditions = {q.name: q.condition or "all" for q in ds.queries}
        if run.eval is None and ds.query_ground_truth():      # an evaluation, not a pose: the poses are the run's
            evaluate_conf = ((run.doc.get("config") or {}).get("evaluate")) or None   # the run's evaluate.thresholds
            run.eval = evaluation.evaluate(poses(run.doc), ds.query_ground_truth(), run.conditions, ds.benchmark,
                                           evaluation.threshold_sets(ds.thresholds, evaluate_conf))
        map_dir = _config_path(run, conf.map_dir, "map_dir", "map")
        pages.append(run_page(run, ds, src.points(map_dir), map_dir, out, conf))
    _index(root, runs, pages, out)
    logger.info("report written to %s", out / "index.html")
    return out / "index.html"


# -- the index --------------------------------------------------------------------------------------------
STAGES = ("load", "features", "retrieval", "segmentation", "matching", "temporary_poses", "semantic_scoring",
          "semantic_weights", "final_pose")


def stage_seconds(doc: dict) -> dict[str, float]:
    """Mean seconds per query of each stage (results.json timings; a stage a query skipped counts 0), in
    pipeline order; their sum is the mean of the queries' totals up to the untimed steps between stages."""
    queries = doc.get("queries") or []
    keys = [s for s in STAGES if any(s in (q.get("timings") or {}) for q in queries)]
    keys += sorted({k for q in queries for k in (q.get("timings") or {})} - set(keys) - {"total"})
    return {k: float(np.mean([(q.get("timings") or {}).get(k, 0.0) for q in queries])) if queries else 0.0 for k in keys}


def _conditions(runs: list[Run]) -> list[str]:
    seen = ["all"]
    for r in runs:
        seen += [c for c in (r.eval or {}).get("conditions", {}) if c not in seen]
    return seen


def _errors_by_condition(run: Run, cond: str) -> tuple[np.ndarray, np.ndarray]:
    errs = [e for n, e in run.eval["errors"].items() if cond == "all" or run.conditions.get(n, "all") == cond]
    arr = np.array(errs, np.float64).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


def _index(root: Path, runs: list[Run], pages: list[str], out: Path) -> None:
    evaluated = [r for r in runs if r.eval]
    conds = _conditions(evaluated)
    body = [f"<p>Results in <code>{H.esc(root)}</code>. Pages: "
            + ", ".join(f"<a href=\"{H.src(p)}\">{H.esc(r.name)}</a> ({len(r.doc['queries'])} queries)" for r, p in zip(runs, pages))
            + ".</p>"]
    head = ["run", "queries", "localized", "accepted"] + [f"{c} (%)" for c in conds] + ["med. pos (m)", "med. rot (°)"]
    rows = []
    for r in runs:
        cells = [r.name, len(r.doc["queries"]), r.doc.get("num_localized", "?"), r.doc.get("num_accepted", "?")]
        for c in conds:
            v = (r.eval or {}).get("conditions", {}).get(c)
            cells.append(" / ".join(f"{100 * x:.1f}" for x in v["official"]) if v else "-")
        allc = (r.eval or {}).get("conditions", {}).get("all")
        cells += [f"{allc['median_position']:.3f}", f"{allc['median_rotation']:.2f}"] if allc else ["-", "-"]
        rows.append(cells)
    body.append("<h2>Recall</h2><p>Recall at the benchmark's three thresholds of each condition (Aachen night: "
                "0.5 m / 1 m / 5 m; otherwise 0.25 m / 0.5 m / 5 m).</p>" + H.table(head, rows))
    charts = []
    if evaluated:
        for c in conds:
            th = thresholds(evaluated[0].eval, c)
            errs = {r.name: _errors_by_condition(r, c) for r in evaluated if c in r.eval["conditions"]}
            path = f"charts/recall_{slug(c)}.png"
            figures.error_cdfs(errs, th, out / path, f"{c}: queries within a position / rotation error "
                               f"(thresholds {' / '.join(f'{t:g} m, {a:g}°' for t, a in th)})")
            charts.append(H.img(path, f"recall curves, {c}", lazy=False))
    else:
        body.append("<p class=\"noflag\">no ground truth: no recall curves</p>")
    if len(evaluated) > 1:
        for level, word in enumerate(("finest", "middle", "coarsest")):
            series = {r.name: [100 * r.eval["conditions"][c]["official"][level] if c in r.eval["conditions"] else np.nan
                               for c in conds] for r in evaluated}
            path = f"charts/recall_bars_{word}.png"
            figures.grouped_bars(conds, series, out / path, "recall (%)",
                                 f"recall at each condition's {word} benchmark threshold")
            charts.append(H.img(path, f"recall per condition and run, {word} threshold", lazy=False))
    times = {r.name: stage_seconds(r.doc) for r in runs}
    order = {s: i for i, s in enumerate(STAGES)}
    stages = sorted(dict.fromkeys(k for t in times.values() for k in t), key=lambda s: (order.get(s, len(order)), s))
    figures.stacked_bars(list(times), {s: [times[r].get(s, 0.0) for r in times] for s in stages}, out / "charts/time.png",
                         "seconds per query (mean)", "time per query by stage")
    charts.append(H.img("charts/time.png", "time per query by stage", lazy=False))
    body.append("<h2>Curves and charts</h2><div class=\"charts\">" + "".join(charts) + "</div>")
    body.append(_comparison(root))
    title = f"semloc report: {root.name or root}"
    write_text(out / "index.html", H.page(title, H.header(title, [(r.name, r.flags) for r in runs]), "\n".join(body)))


def _comparison(root: Path) -> str:
    """`compare`'s rows (comparison.json): what each pipeline is, and why a skipped one did not run."""
    path = root / "comparison.json"
    if not path.is_file():
        return ""
    rows = json.loads(path.read_text())
    cells = [[r["pipeline"], r.get("description", ""), f"{r['seconds_per_query']:.2f}" if r.get("result") else "-",
              ", ".join(r.get("flags") or []) if not r.get("skipped") else f"skipped: {r['skipped']}"] for r in rows]
    return "<h2>Pipelines compared</h2>" + H.table(["pipeline", "description", "s/query (median)", "notes"], cells)
