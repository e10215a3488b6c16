"""Evaluation as in the Long-Term Visual Localization benchmark: recall at (position, rotation) thresholds
per condition, plus median errors. Queries without a pose count as failures.

Each condition is reported at every threshold set and at the benchmark's own (`official_set`): Aachen
Day-Night's night queries at (0.5 m, 2 deg) / (1 m, 5 deg) / (5 m, 10 deg), everything else at
(0.25 m, 2 deg) / (0.5 m, 5 deg) / (5 m, 10 deg). Which benchmark a dataset is comes from
DATASET/benchmark.txt, written by the importers. A scene in other units (an object-centred capture) sets its
own: DATASET/thresholds.txt (lines `CONDITION p1 r1 p2 r2 p3 r3`, `*` for every condition) or the config's
evaluate.thresholds / evaluate.thresholds_by_condition, which come first; those sets are named `custom`
(`custom:CONDITION`) and become the conditions' official sets."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semloc.core.io.dataset import condition_matches
from semloc.core.types import Pose

#: Threshold sets (metres, degrees). Aachen day and RobotCar/CMU use the benchmark's standard set.
THRESHOLDS: dict[str, tuple[tuple[float, float], ...]] = {
    "benchmark": ((0.25, 2.0), (0.5, 5.0), (5.0, 10.0)),
    "aachen_day": ((0.25, 2.0), (0.5, 5.0), (5.0, 10.0)),
    "aachen_night": ((0.5, 2.0), (1.0, 5.0), (5.0, 10.0)),
    "robotcar": ((0.25, 2.0), (0.5, 5.0), (5.0, 10.0)),
}


@dataclass(frozen=True)
class QueryError:
    name: str
    condition: str
    position: float   # metres (inf when not localized)
    rotation: float   # degrees (inf when not localized)


def pose_errors(estimates: dict[str, Pose], ground_truth: dict[str, Pose], conditions: dict[str, str]) -> list[QueryError]:
    out = []
    for name, gt in sorted(ground_truth.items()):
        est = estimates.get(name)
        dp, dr = est.errors_to(gt) if est is not None else (np.inf, np.inf)
        out.append(QueryError(name, conditions.get(name, "all"), dp, dr))
    return out


def recall(errors: list[QueryError], thresholds: tuple[tuple[float, float], ...]) -> list[float]:
    if not errors:
        return [0.0] * len(thresholds)
    return [float(np.mean([e.position <= t and e.rotation <= r for e in errors])) for t, r in thresholds]


Thresholds = tuple[tuple[float, float], ...]


def custom_set_name(key: str) -> str:
    return "custom" if key == "*" else f"custom:{key}"


def official_set(condition: str, benchmark: str | None, custom: dict[str, Thresholds] | None = None) -> str:
    """The threshold set `condition` is scored with: a custom set for it (exact or prefix match, as
    condition_matches; `*` for any), else the benchmark's: Aachen's night (night, night-*, night_*) at
    aachen_night, everything else at the standard set. `all` of Aachen mixes both: standard."""
    for key in sorted(custom or {}, key=lambda k: (k == "*", -len(k))):   # the most specific key first
        if key == "*" or condition_matches(condition, key):
            return custom_set_name(key)
    if benchmark == "aachen" and condition_matches(condition, "night"):
        return "aachen_night"
    return "benchmark"


def threshold_sets(dataset_file: dict[str, Thresholds] | None, conf=None) -> dict[str, Thresholds]:
    """The custom threshold sets: the config's `evaluate` node first (thresholds: for every condition, which
    replaces DATASET/thresholds.txt as a whole; thresholds_by_condition: {condition: set} on top of either),
    else DATASET/thresholds.txt."""
    out = dict(dataset_file or {})
    if conf is not None:
        if conf.get("thresholds"):
            out = {"*": _as_set(conf.thresholds, "evaluate.thresholds")}
        for cond, th in (conf.get("thresholds_by_condition") or {}).items():
            out[str(cond)] = _as_set(th, f"evaluate.thresholds_by_condition.{cond}")
    return out


def _as_set(value, where: str) -> Thresholds:
    from semloc.core.errors import ConfigError

    try:
        th = tuple((float(p), float(r)) for p, r in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where} must be a list of [position, degrees] pairs, e.g. [[0.01,1],[0.02,2],[0.05,5]]; "
                          f"got {value!r}") from None
    if not th or any(p <= 0 or r <= 0 for p, r in th):
        raise ConfigError(f"{where}: every threshold must be positive, got {value!r}")
    if list(th) != sorted(th):
        raise ConfigError(f"{where}: thresholds go from the finest to the coarsest, got {value!r}")
    return th


def evaluate(estimates: dict[str, Pose], ground_truth: dict[str, Pose], conditions: dict[str, str],
             benchmark: str | None = None, custom: dict[str, Thresholds] | None = None) -> dict:
    """{condition: {num_queries, localized, recall: {set: [r1, r2, r3]}, thresholds (the official set's
    name), official (its recall), median_position, median_rotation}}; condition `all` pools every query.
    `custom` ({condition or "*": set}, threshold_sets) adds sets that are their conditions' official ones."""
    sets = {**THRESHOLDS, **{custom_set_name(k): tuple(v) for k, v in (custom or {}).items()}}
    errors = pose_errors(estimates, ground_truth, conditions)
    groups: dict[str, list[QueryError]] = {"all": list(errors)}
    for e in errors:
        if e.condition != "all":  # queries without a condition are only in `all` (appending there looped forever)
            groups.setdefault(e.condition, []).append(e)
    table = {}
    for cond, errs in groups.items():
        pos = np.array([e.position for e in errs])
        rot = np.array([e.rotation for e in errs])
        table[cond] = {
            "num_queries": len(errs),
            "localized": int(np.isfinite(pos).sum()),
            "recall": {name: recall(errs, th) for name, th in sets.items()},
            "thresholds": official_set(cond, benchmark, custom),
            "median_position": float(np.median(pos)) if len(pos) else float("nan"),
            "median_rotation": float(np.median(rot)) if len(rot) else float("nan"),
        }
    for v in table.values():
        v["official"] = v["recall"][v["thresholds"]]
    return {"benchmark": benchmark, "thresholds": {k: [list(t) for t in v] for k, v in sets.items()},
            "conditions": table, "errors": {e.name: [e.position, e.rotation] for e in errors}}


def format_table(result: dict, threshold_set: str | None = None, title: str = "") -> str:
    """Recall table (percent) per condition, in the benchmark's style: each condition at `threshold_set`,
    or (None) at the set its benchmark scores it with, named in the row."""
    rows = [title] if title else []
    rows.append(f"{'condition':<10} {'queries':>7}  {'recall %':<21} {'thresholds':<24} {'med. pos':>9} {'med. rot':>9}")
    for cond, v in result["conditions"].items():
        name = threshold_set or v.get("thresholds", "benchmark")
        rec = " / ".join(f"{100 * x:5.1f}" for x in v["recall"][name])
        unit = "m" if name in THRESHOLDS else ""     # a custom set is in the scene's units
        head = " / ".join(f"{t:g}{unit},{r:g}°" for t, r in result.get("thresholds", {}).get(name, THRESHOLDS.get(name, ())))
        rows.append(f"{cond:<10} {v['num_queries']:>7}  {rec:<21} {head:<24} {v['median_position']:>8.3f}{unit or ' '} "
                    f"{v['median_rotation']:>8.2f}°")
    return "\n".join(rows)


def acceptance(accepted: dict[str, bool], estimates: dict[str, Pose], ground_truth: dict[str, Pose],
               conditions: dict[str, str], benchmark: str | None = None, custom: dict[str, Thresholds] | None = None) -> dict:
    """How well the run's acceptance flag predicts a right pose (within the finest threshold of the
    condition's official set), per condition: precision = right among accepted, rejected_wrong = wrong
    among rejected (a query without a pose counts as rejected and wrong), recall = accepted among right."""
    sets = {**THRESHOLDS, **{custom_set_name(k): tuple(v) for k, v in (custom or {}).items()}}
    groups: dict[str, list[tuple[bool, bool]]] = {}
    for name, gt in ground_truth.items():
        cond = conditions.get(name, "all")
        t, r = sets[official_set(cond, benchmark, custom)][0]
        est = estimates.get(name)
        right = est is not None and (lambda e: e[0] <= t and e[1] <= r)(est.errors_to(gt))
        for key in ("all", cond) if cond != "all" else ("all",):
            groups.setdefault(key, []).append((bool(accepted.get(name, False)), right))
    out = {}
    for cond, pairs in groups.items():
        acc = [right for a, right in pairs if a]
        rej = [right for a, right in pairs if not a]
        rights = [a for a, right in pairs if right]
        out[cond] = {"queries": len(pairs), "accepted": len(acc), "right": len(rights),
                     "precision": float(np.mean(acc)) if acc else float("nan"),
                     "rejected_wrong": float(1 - np.mean(rej)) if rej else float("nan"),
                     "recall": float(np.mean(rights)) if rights else float("nan")}
    return out


def format_acceptance(acc: dict) -> str:
    """The acceptance flag against the benchmark's finest threshold, per condition (percent)."""
    rows = ["acceptance flag vs. the finest threshold: precision = right among accepted, "
            "rejected wrong = wrong among rejected, recall = accepted among right",
            f"{'condition':<10} {'queries':>7} {'accepted':>8} {'precision':>9} {'rej. wrong':>10} {'recall':>7}"]
    pct = lambda x: "    -" if x != x else f"{100 * x:5.1f}"  # noqa: E731  (nan: no such query)
    for cond, v in acc.items():
        rows.append(f"{cond:<10} {v['queries']:>7} {v['accepted']:>8} {pct(v['precision']):>9} "
                    f"{pct(v['rejected_wrong']):>10} {pct(v['recall']):>7}")
    return "\n".join(rows)


def retrieval_recall(retrieved: dict[str, list[str]], db_poses: dict[str, Pose], ground_truth: dict[str, Pose],
                     conditions: dict[str, str], ks=(1, 5, 10, 20, 30), max_distance: float = 10.0,
                     max_angle: float = 45.0) -> dict:
    """Recall@k of retrieval per condition: a query counts at k when one of its first k retrieved database
    images sees the same scene: camera centres within `max_distance` and viewing directions within
    `max_angle` degrees. Queries with no correct database image at all are counted (as misses)."""
    groups: dict[str, list[list[bool]]] = {}
    for name, gt in ground_truth.items():
        hits = [same_scene(db_poses[db], gt, max_distance, max_angle) for db in retrieved.get(name, [])]
        for cond in ("all", conditions.get(name, "all")):
            groups.setdefault(cond, []).append(hits)
    return {cond: {f"@{k}": float(np.mean([any(h[:k]) for h in hs])) for k in ks} for cond, hs in groups.items()}


def same_scene(db_pose: Pose, query_pose: Pose, max_distance: float = 10.0, max_angle: float = 45.0) -> bool:
    """A database image is a true neighbour of a query (retrieval_recall; the report's green frames): camera
    centres within `max_distance` and viewing directions within `max_angle` degrees."""
    near = np.linalg.norm(db_pose.center - query_pose.center) <= max_distance
    return bool(near and float(np.clip(db_pose.R[2] @ query_pose.R[2], -1, 1)) >= np.cos(np.radians(max_angle)))
