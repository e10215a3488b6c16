"""Comparative studies (`semloc compare`): several pipelines on one dataset, one table.

    for each pipeline: compose its config -> map directory OUT/maps/<pipeline>, seeded with every part
    (features per kind, retrieval, semantics, map) that an earlier pipeline built with the same config
    hash -> localize (pipelines that differ only in `semantic` share one run) -> evaluate
    -> rows: recall per condition x threshold set, median errors, per-query time, and the flags of
       each run's provenance (ground-truth depth, oracle labels, random weights, fallbacks, failures;
       core.provenance), or skipped with the reason

A pipeline that cannot run (missing weights, a failing stage) becomes a row saying why; the others run.
"""
from __future__ import annotations

import csv
import io
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from omegaconf import DictConfig, OmegaConf

from semloc.core import provenance
from semloc.core.errors import SemlocError
from semloc.core.io import files
from semloc.core.io.mapdir import MapDir, config_hash

logger = logging.getLogger(__name__)


@dataclass
class Row:
    pipeline: str
    description: str = ""
    result: dict | None = None          # evaluation.evaluate output
    seconds_per_query: float = float("nan")
    flags: list[str] = field(default_factory=list)   # provenance.flags of the run
    provenance: dict = field(default_factory=dict)
    skipped: str = ""                   # why it did not run


def _share_key(cfg: DictConfig) -> str:
    """Pipelines with the same key differ only in `semantic`: one localization run serves both."""
    node = OmegaConf.to_container(cfg, resolve=True)
    for k in ("semantic", "method", "out", "map_dir", "pipelines"):
        node.pop(k, None)
    return config_hash(node)


def run(configs: dict[str, DictConfig], dataset_path: str, out: str | Path,
        components: Callable[[DictConfig], object]) -> list[Row]:
    """Run every pipeline config ({name: composed config}); returns the rows in the given order."""
    from semloc.core.evaluation.metrics import evaluate, threshold_sets
    from semloc.core.io.dataset import Dataset
    from semloc.core.io.results import write_results
    from semloc.core.localization.localizer import Localizer
    from semloc.core.mapping.build import build_map
    from semloc.core.mapping.parts import part_hashes
    from semloc.core.provenance import method_of

    out = Path(out)
    ds = Dataset.open(dataset_path)
    gt = ds.query_ground_truth()
    if not gt:
        raise SemlocError(f"{dataset_path} has no query ground truth: `semloc compare` needs it to score the pipelines")
    conds = {q.name: q.condition or "all" for q in ds.queries}
    rows: dict[str, Row] = {}
    built: list[MapDir] = []
    groups: dict[str, list[str]] = {}
    cfgs: dict[str, DictConfig] = {}
    comps_of: dict[str, object] = {}
    for name, cfg in configs.items():
        row = rows[name] = Row(name, method_of(cfg, bool(cfg.semantic))["description"])
        cfg = cfg.copy()
        OmegaConf.update(cfg, "map_dir", str(out / "maps" / name), force_add=True)
        if not cfg.localize.get("query_cache"):   # pipelines with the same feature config extract each query once
            OmegaConf.update(cfg, "localize.query_cache", str(out / "query_features"), force_add=True)
        try:
            comps = components(cfg)
            md = MapDir(cfg.map_dir)
            with md.lock():              # one writer, as build-map
                for part, digest in part_hashes(cfg).items():
                    for other in built:
                        if other.meta["parts"].get(part, {}).get("hash") == digest and md.adopt_part(other, part):
                            logger.info("compare: %s reuses %s from %s", name, part, other.path.name)
                            break
            built.append(build_map(cfg, comps))
        except Exception as exc:  # the row says why; the other pipelines still run
            row.skipped = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            logger.warning("compare: %s skipped: %s", name, row.skipped)
            continue
        cfgs[name], comps_of[name] = cfg, comps
        row.provenance = provenance.of_components(cfg, comps, ds, bool(cfg.semantic))   # completed by the run
        row.flags = provenance.flags(row.provenance)
        groups.setdefault(_share_key(cfg), []).append(name)
    for names in groups.values():
        lead = names[0]
        try:
            loc = Localizer(cfgs[lead], comps_of[lead])
            runs = loc.run({n: bool(cfgs[n].semantic) for n in names})
        except Exception as exc:
            for n in names:
                rows[n].skipped = f"{type(exc).__name__}: {exc}"
            continue
        for n, res in runs.items():
            semantic = bool(cfgs[n].semantic)
            config = OmegaConf.to_container(cfgs[n], resolve=True)
            config["map_dir"] = str(cfgs[lead].map_dir)      # the map this run read (its group's lead's)
            block = write_results(out / "results" / n, res, {"pipeline": n, "semantic": semantic,
                                                                     "provenance": loc.provenance(semantic), "config": config})
            rows[n].flags = block["flags"]
            rows[n].provenance = block
            rows[n].result = evaluate({r.name: r.cam_from_world for r in res if r.localized}, gt, conds, ds.benchmark,
                                      threshold_sets(ds.thresholds, cfgs[n].get("evaluate")))
            rows[n].seconds_per_query = float(np.median([r.timings.get("total", np.nan) for r in res])) if res else float("nan")
    return [rows[n] for n in configs]


# -- the table ---------------------------------------------------------------------------------------------
def _conditions(rows: list[Row]) -> list[str]:
    seen: list[str] = []
    for r in rows:
        for c in (r.result or {}).get("conditions", {}):
            if c not in seen:
                seen.append(c)
    return seen


def table(rows: list[Row], threshold_sets: tuple[str, ...] = ("official",)) -> tuple[list[str], list[list[str]]]:
    """Header and cells: method, one column per condition x threshold set (recall % at the set's three
    thresholds; `official`: the set the condition's benchmark uses), median position / rotation error over
    all queries, seconds per query, flags."""
    conds = _conditions(rows)
    header = ["method"] + [f"{c} ({ts})" if len(threshold_sets) > 1 else c for c in conds for ts in threshold_sets]
    header += ["med. pos (m)", "med. rot (deg)", "s/query", "notes"]
    body = []
    for r in rows:
        if r.result is None:
            body.append([r.pipeline] + ["-"] * (len(header) - 2) + [f"skipped: {r.skipped}"])
            continue
        cells = [r.pipeline]
        for c in conds:
            for ts in threshold_sets:
                cond = r.result["conditions"].get(c, {})
                rec = cond.get("official") if ts == "official" else cond.get("recall", {}).get(ts)
                cells.append("-" if rec is None else " / ".join(f"{100 * x:.1f}" for x in rec))
        allc = r.result["conditions"]["all"]
        cells += [f"{allc['median_position']:.3f}", f"{allc['median_rotation']:.2f}", f"{r.seconds_per_query:.2f}",
                  ", ".join(r.flags)]
        body.append(cells)
    return header, body


def to_console(header: list[str], body: list[list[str]]) -> str:
    widths = [max(len(x) for x in col) for col in zip(header, *body)]
    line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, body)])


def to_markdown(header: list[str], body: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(c.replace("|", "/") for c in row) + " |" for row in body]
    return "\n".join(out)


def to_csv(header: list[str], body: list[list[str]]) -> str:
    buf = io.StringIO()
    csv.writer(buf).writerows([header, *body])
    return buf.getvalue()


def write_tables(rows: list[Row], out: str | Path, threshold_sets: tuple[str, ...] = ("official",)) -> str:
    """OUT/comparison.{md,csv,json} (each written to a temporary name, then renamed); returns the console table."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    header, body = table(rows, threshold_sets)
    docs = {"comparison.md": to_markdown(header, body) + "\n", "comparison.csv": to_csv(header, body),
            "comparison.json": json.dumps([{"pipeline": r.pipeline, "description": r.description, "flags": r.flags,
                                            "provenance": r.provenance, "skipped": r.skipped,
                                            "seconds_per_query": r.seconds_per_query, "result": r.result}
                                           for r in rows], indent=1)}
    for name, text in docs.items():
        files.write_text(out / name, text)
    return to_console(header, body)
