"""A localization run's results on disk: RESULTS/poses.txt (the benchmark's submission format),
results.json (per-query diagnostics), RESULTS/segmentation/<query>.png (the query label maps a semantic
run scored with, for the report's figures), and the benchmark's own submission file on request."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from semloc.core import provenance
from semloc.core.io import files
from semloc.core.io.dataset import write_poses, write_submission
from semloc.core.types import Pose


@dataclass
class QueryResult:
    name: str
    condition: str | None
    localized: bool = False
    reason: str = ""
    cam_from_world: Pose | None = None
    num_matches: int = 0
    num_inliers: int = 0
    retrieved: list[dict] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    inliers_by_kind: dict[str, int] = field(default_factory=dict)
    inlier_hull_area: float = 0.0   # px^2: how much of the query image the inliers cover
    error: bool = False             # the query raised (reason says what); it counts as not localized
    fallback: str = ""              # a fallback the query took (uniform sampling: every semantic weight zero)
    confidence: dict[str, float] = field(default_factory=dict)   # what the run knows of the pose (localizer.confidence)
    accepted: bool = False          # the pose passes localize.accept (a benchmark still counts every pose)
    #: the final pose's inlier keypoints in the query, {kind: (N, 2) px, COLMAP convention}, for the report
    inliers: dict[str, np.ndarray] = field(default_factory=dict)
    #: the query's segmentation as the run used it (PNG bytes of train ids), None when the run segmented
    #: nothing; write_results puts it in RESULTS/segmentation/, results.json names the file
    segmentation_png: bytes | None = field(default=None, repr=False)

    def to_json(self, segmentation: str | None = None) -> dict[str, Any]:
        """The query's entry in results.json; `segmentation`: its label map's path relative to RESULTS."""
        pose = None if self.cam_from_world is None else [*self.cam_from_world.qvec.tolist(), *self.cam_from_world.tvec.tolist()]
        return {"name": self.name, "condition": self.condition, "localized": self.localized, "reason": self.reason,
                "error": self.error, "fallback": self.fallback, "accepted": self.accepted, "confidence": self.confidence,
                "cam_from_world": pose, "num_matches": self.num_matches, "num_inliers": self.num_inliers,
                "inliers_by_kind": self.inliers_by_kind, "inlier_hull_area": round(self.inlier_hull_area, 1),
                "retrieved": self.retrieved, "timings": {k: round(v, 4) for k, v in self.timings.items()},
                "inliers": {k: np.round(np.asarray(v, np.float64), 1).tolist() for k, v in self.inliers.items()},
                "segmentation": segmentation}


def run_provenance(results: list[QueryResult], static: dict) -> dict:
    """The provenance block of a run: the static part (Localizer.provenance) with the run's counts and
    the flags of both."""
    block = {**static, **provenance.counts(results)}
    block["flags"] = provenance.flags(block)
    return block


def write_results(out_dir, results: list[QueryResult], meta: dict, submission: str | None = None) -> dict:
    """RESULTS/poses.txt (visuallocalization.net format with the dataset's names, localized queries only),
    results.json, and with `submission` (aachen | robotcar | cmu) submission_<benchmark>.txt, named as
    that benchmark's submission page expects. meta["provenance"] (the static block) is completed with
    the run's counts and flags; returns the block."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    poses = {r.name: r.cam_from_world for r in results if r.localized}
    write_poses(out / "poses.txt", poses)
    if "provenance" not in meta:
        raise ValueError("write_results needs meta['provenance'] (Localizer.provenance(semantic)): "
                         "results never go to disk without what they rest on")
    block = run_provenance(results, meta["provenance"])
    labels = {r.name: write_segmentation(out, r.name, r.segmentation_png) for r in results if r.segmentation_png}
    doc = {**meta, "provenance": block, "num_queries": len(results), "num_localized": sum(r.localized for r in results),
           "num_accepted": sum(r.accepted for r in results), "num_failed": sum(r.error for r in results),
           "queries": [r.to_json(labels.get(r.name)) for r in results]}
    files.write_text(out / "results.json", dumps(doc))
    if submission:   # last: a name clash (raised) leaves poses.txt and results.json written
        write_submission(out / f"submission_{submission}.txt", poses, submission)
    return block


def segmentation_path(name: str) -> str:
    """RESULTS-relative path of a query's label map: segmentation/<name with .png> (DESIGN's per-image rule)."""
    return str(Path("segmentation") / Path(name).with_suffix(".png"))


def write_segmentation(out: Path, name: str, png: bytes) -> str:
    """RESULTS/segmentation/<query>.png (temporary name, then renamed); returns the relative path."""
    rel = segmentation_path(name)
    path = Path(out) / rel
    files.write_bytes(path, png)
    return rel


def dumps(doc: Any, indent: int = 1) -> str:
    """JSON as json.dumps(indent=1), except that a list of numbers (or of lists of numbers: a pose, the
    inlier keypoints) stays on one line: a query's 200 inliers take 3 kB instead of 6."""
    def flat(v: Any) -> bool:
        return isinstance(v, list) and all(isinstance(x, (int, float)) or x is None or flat(x) for x in v)

    def enc(v: Any, depth: int) -> str:
        if isinstance(v, float) and not math.isfinite(v):
            return json.dumps(v)                        # NaN / Infinity, as json.dumps writes them
        if isinstance(v, dict) and v:
            pad = "\n" + " " * (indent * (depth + 1))
            items = [json.dumps(str(k)) + ": " + enc(x, depth + 1) for k, x in v.items()]
            return "{" + pad + ("," + pad).join(items) + "\n" + " " * (indent * depth) + "}"
        if isinstance(v, (list, tuple)) and v and not flat(list(v)):
            pad = "\n" + " " * (indent * (depth + 1))
            return "[" + pad + ("," + pad).join(enc(x, depth + 1) for x in v) + "\n" + " " * (indent * depth) + "]"
        return json.dumps(v)

    return enc(doc, 0)
