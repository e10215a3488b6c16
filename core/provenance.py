"""What a result rests on (results.json's provenance block: docs/dataset.md).

The block is collected from what ran, not guessed afterwards: the map's depth and point sources (from
the map's config and the dataset it was built from), the segmenter (oracle label files, a model by
name, random weights), every component holding random weights, features a command left out, and from
the run itself the queries that fell back to uniform sampling or failed with an error. `flags` turns it
into the short notes every table, JSON file and report shows; an empty list means the result rests on
nothing but images, models with weights and the method as configured.
"""
from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any, Iterable

from omegaconf import DictConfig


def is_synthetic(dataset) -> bool:
    """A world written by `semloc synth`: its depth, labels and sparse points are the renderer's ground truth."""
    return is_synthetic_root(dataset.root)


def is_synthetic_root(root) -> bool:
    """is_synthetic for a dataset folder that need not be opened (or exist) yet."""
    return (Path(str(root)) / "synthetic.json").is_file()


def mvs_uses_dataset_points(sfm: str, dataset) -> bool:
    """map=mvs's SfM points (source views, depth ranges): `dataset` = the dataset's sparse/ points,
    `triangulate` = triangulated from the images with the known poses, `auto` = the dataset's points when
    it has some and they are not a synthetic world's (those come from its ground-truth depth)."""
    if sfm == "auto":
        return len(dataset.model.point_ids) > 0 and not is_synthetic(dataset)
    return sfm == "dataset"


def mvs_scale(scale: float, max_image_size: int | None, database) -> float:
    """The scale map=mvs's PatchMatch runs at: `scale`, or less where it would put more than `max_image_size`
    pixels on the database images' longest side (the builder runs at it; the provenance block reports it)."""
    if not max_image_size or not database:
        return scale
    return min(scale, max_image_size / max(max(r.camera.width, r.camera.height) for r in database))


def depth_source(cfg: DictConfig, dataset) -> dict[str, Any]:
    """{source, points, ground_truth: [...]} of the map: where the depth that lifts 2D-3D matches comes
    from, where the map's 3D points come from, and which of them are a synthetic world's ground truth."""
    m, synth = cfg.map, is_synthetic(dataset)
    gt = []
    if m.name == "mvs":
        uses_dataset_points = mvs_uses_dataset_points(m.get("sfm", "auto"), dataset)
        out = {"source": "mvs", "detail": "PatchMatch MVS depth maps from the database images",
               "sfm_points": "dataset sparse/" if uses_dataset_points else "triangulated from the images",
               "lift_fill": str(m.get("lift_fill", "none"))}
        pm = m.get("patchmatch") or {}
        cut = pm.get("max_cost")
        if cut is not None:      # not the paper's: a photometric cost cut before its filter
            out["max_cost"] = float(cut)
        if pm.get("filter_sample", "nearest") != "nearest":   # not the paper's: an interpolated neighbour depth
            out["filter_sample"] = str(pm.get("filter_sample"))
        if pm.get("upsample", "nearest") != "nearest":   # not the paper's: the filtered depth interpolated at the camera's pixels
            out["upsample"] = str(pm.get("upsample"))
        n, tau = int(pm.get("min_views", 1)), float(pm.get("tau", 0.01))
        if (n, tau) != (1, 0.01):       # the paper's filter is N = 1, tau = 0.01
            out["filter"] = {"min_views": n, "tau": tau}
        scale = mvs_scale(float(pm.get("scale", 1.0)), pm.get("max_image_size"), dataset.database)
        if scale != 1.0:      # depth maps at a fraction of the images' resolution (map=mvs_fast, large photos)
            out["mvs_scale"] = round(scale, 4)
        if synth and uses_dataset_points:
            gt.append("sfm_points")   # MVS source views and depth ranges come from them
    elif m.name in ("depth", "sparse") and m.get("depth_source", "dataset") == "dataset":
        out = {"source": "dataset", "detail": f"{dataset.root / 'depth'} depth files"}
        if synth:
            gt.append("depth")
        if m.name == "sparse":
            out["points"] = "dataset sparse/ points"
            if synth:
                gt.append("sparse_points")   # lifted from the ground-truth depth with ground-truth visibility
    elif m.name == "depth":
        out = {"source": "colmap", "detail": f"COLMAP dense workspace {m.get('colmap_workspace')}"}
    else:
        out = {"source": str(m.name), "detail": "third-party map builder"}
    out["ground_truth"] = gt
    return out


def of_components(cfg: DictConfig, comps, dataset, semantic: bool) -> dict[str, Any]:
    """The static part of the block: depth, segmentation, random weights, dropped features."""
    seg = cfg.segmentation
    random = [f"retrieval {cfg.retrieval.name}"] if getattr(comps.retrieval, "random_weights", False) else []
    random += [f"features {label}" for label, ext in comps.features.items() if getattr(ext, "random_weights", False)]
    if getattr(comps.segmentation, "random_weights", False):
        random.append(f"segmentation {seg.name}")
    return {
        "depth": {**depth_source(cfg, dataset), "lift": str(cfg.localize.get("lift", "depth")),
                  "lift_radius": float(cfg.localize.get("lift_radius", 1.0))},
        "segmentation": {"name": str(seg.name), "oracle": bool(seg.get("oracle", False)),
                         "weights": str(seg.get("weights")) if seg.get("weights") else None,
                         "auto": bool(cfg.get("segmentation_auto", False)),   # none, picked for a run without labels
                         "used_for": "nothing (no labels)" if str(seg.name) == "none" else
                         ", ".join(["map labels"] + (["query scores"] if semantic else [])
                                   + (["dynamic-class filter"] if cfg.localize.get("drop_dynamic_matches") else []))},
        "adopted_from_map": [str(n) for n in (cfg.get("adopted_from_map") or [])],
        "retrieval": {"name": str(cfg.retrieval.name), "weights": _weights_of(cfg.retrieval)},
        "weights": str(cfg.get("weights", "default")),
        "auto": {str(k): str(v) for k, v in (cfg.get("auto_picked") or {}).items()},   # what each `auto` choice became
        "random_weights": random,
        "features": list(comps.features),
        "dropped_features": [str(f) for f in (cfg.get("dropped_features") or [])],
        "semantic": semantic,
        # not the paper's: the final RANSAC counts a match only at a plausible depth (core.localization.localizer.depth_bounds)
        "max_scale_change": None if cfg.localize.get("max_scale_change") is None else float(cfg.localize.max_scale_change),
        # the final solver's options that are not the paper's (plugins/solvers/weighted_ransac.py)
        "solver": {"name": str(cfg.solver.name), "local_optimization": bool(cfg.solver.get("local_optimization", False)),
                   "score": str(cfg.solver.get("score", "count")), "kind_score": str(cfg.solver.get("kind_score", "sum")),
                   "kind_sampling": str(cfg.solver.get("kind_sampling", "pooled")),
                   "preemptive": int(cfg.solver.get("preemptive", 0) or 0)},
    }


def _weights_of(node) -> str | None:
    """The weight file(s) a retrieval node names (retrieval=hybrid: its members')."""
    if node.get("weights"):
        return str(node.weights)
    inner = [w for k in ("first", "second") if k in node and (w := _weights_of(node[k]))]
    return ", ".join(inner) or None


def counts(results: Iterable) -> dict[str, Any]:
    """The run's part: per condition (and `all`), queries, failures with an error, uniform-sampling fallbacks."""
    n, failed, fallback = Counter(), Counter(), Counter()
    for r in results:
        for key in ("all", r.condition) if r.condition and r.condition != "all" else ("all",):
            n[key] += 1
            failed[key] += bool(r.error)
            fallback[key] += bool(r.fallback)
    return {"queries": dict(n), "failed": dict(failed), "uniform_fallback": dict(fallback)}


def flags(block: dict[str, Any]) -> list[str]:
    """Short notes for tables and report headers (empty: nothing to flag)."""
    out = []
    gt = block.get("depth", {}).get("ground_truth", [])
    if "depth" in gt:
        out.append("GT depth")
    if "sparse_points" in gt:
        out.append("GT sparse points")
    if "sfm_points" in gt:
        out.append("MVS seeded by GT SfM points")
    if block.get("depth", {}).get("lift", "depth") != "depth":   # not the paper's depth lookup
        out.append(f"lift={block['depth']['lift']} (r={block['depth'].get('lift_radius', 1.0):g} px)")
        if "sfm_points" in gt:
            out.append("lifted on GT SfM points")
    if block.get("max_scale_change") is not None:
        out.append(f"max scale change {block['max_scale_change']:g} (not the paper's)")
    if block.get("solver", {}).get("local_optimization"):
        out.append("LO-RANSAC (not the paper's)")
    if block.get("solver", {}).get("score", "count") != "count":
        out.append(f"RANSAC score {block['solver']['score']} (not the paper's)")
    if block.get("solver", {}).get("kind_score", "sum") != "sum":
        out.append(f"RANSAC kind score {block['solver']['kind_score']} (not the paper's)")
    if block.get("solver", {}).get("kind_sampling", "pooled") != "pooled":
        out.append(f"RANSAC kind sampling {block['solver']['kind_sampling']} (not the paper's)")
    if block.get("depth", {}).get("max_cost") is not None:
        out.append(f"MVS cost cut {block['depth']['max_cost']:g} (not the paper's)")
    if block.get("depth", {}).get("filter") is not None:
        f = block["depth"]["filter"]
        out.append(f"MVS filter N={f['min_views']} tau={f['tau']:g} (the paper's: N=1 tau=0.01)")
    if block.get("depth", {}).get("filter_sample") is not None:
        out.append(f"MVS filter {block['depth']['filter_sample']} (not the paper's)")
    if block.get("depth", {}).get("upsample") is not None:
        out.append(f"MVS upsample {block['depth']['upsample']} (not the paper's)")
    if block.get("depth", {}).get("mvs_scale") is not None:
        out.append(f"MVS at scale {block['depth']['mvs_scale']:g} (not the paper's)")
    if block.get("solver", {}).get("preemptive"):
        out.append(f"RANSAC preemptive {block['solver']['preemptive']} (not the paper's)")
    if block.get("depth", {}).get("lift_fill", "none") != "none":   # not the paper's filtered depth for lifting
        out.append(f"lift fill={block['depth']['lift_fill']}")
    seg = block.get("segmentation", {})
    if seg.get("oracle"):
        out.append("oracle labels")
    if seg.get("name") == "none":
        out.append("unlabelled map (segmentation=none" + (", picked: the run uses no label)" if seg.get("auto") else ")"))
    for what in block.get("random_weights", []):
        out.append(f"random weights: {what}")
    for f in block.get("dropped_features", []):
        out.append(f"{f} left out")
    if block.get("semantic") is False:
        out.append("no semantics")
    total = block.get("queries", {}).get("all", 0)
    if block.get("uniform_fallback", {}).get("all"):
        out.append(f"uniform fallback {block['uniform_fallback']['all']}/{total}")
    if block.get("failed", {}).get("all"):
        out.append(f"failed {block['failed']['all']}/{total}")
    return out


def title(base: str, block: dict[str, Any]) -> str:
    """A table title that carries the flags: `base [flag, flag]` (a run's block has them already)."""
    f = block["flags"] if "flags" in block else flags(block)
    return f"{base} [{', '.join(f)}]" if f else base


def method_of(cfg: DictConfig, semantic: bool) -> dict:
    """The pipeline's method block as this run ran it. A pipeline file names two parts of its description
    as fields: `weighting` (how its final RANSAC weights the matches, when the pipeline weights them
    semantically) and `map` (its dense semantic map). A run with semantic=false gets uniform RANSAC as its
    weighting, and one whose map has no labels (segmentation=none) an unlabelled map; the description
    interpolates both."""
    from omegaconf import OmegaConf

    node = OmegaConf.create(OmegaConf.to_container(cfg.method, resolve=False))
    if not semantic and node.get("weighting"):
        node.weighting = "uniform RANSAC (semantic=false: no semantic score)"
    if str(cfg.segmentation.name) == "none" and node.get("map"):
        node.map = str(node.map).replace("dense semantic map", "dense map without labels (segmentation=none)")
    return {**OmegaConf.to_container(node, resolve=True), "semantic": semantic}
