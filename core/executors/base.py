"""What every executor shares: the cores this process may use, and how a remote worker rebuilds its state
from the config (`Recipe`, with the config's folders made absolute)."""
from __future__ import annotations

import os
from typing import Any, Callable


def cores() -> int:
    """The cores this process may use (its CPU affinity, which containers and `taskset` set)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:      # not Linux
        return os.cpu_count() or 1


class Recipe:
    """How a remote worker rebuilds a `state` from the config instead of receiving it pickled: `build(*args)`
    runs once per worker (components through the registry, so third-party plugins load there too). A
    state offers one by a `remote_recipe()` method; the local executor never needs it (it forks)."""

    def __init__(self, build: Callable, *args: Any) -> None:
        self.build, self.args = build, args


def absolute_paths(cfg: dict) -> dict:
    """A config for a remote worker: the dataset, map and output folders as absolute paths (a worker's
    working directory is wherever its node started)."""
    cfg = dict(cfg)
    for key in ("map_dir", "out"):
        if isinstance(cfg.get(key), str) and cfg[key] != "???":
            cfg[key] = os.path.abspath(cfg[key])
    if isinstance(cfg.get("dataset"), dict) and isinstance(cfg["dataset"].get("path"), str):
        cfg["dataset"] = {**cfg["dataset"], "path": os.path.abspath(cfg["dataset"]["path"])}
    return cfg
