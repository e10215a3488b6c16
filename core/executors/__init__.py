"""Where per-item work runs: `executor=local` spreads it over worker processes on this machine.

One small interface, so that another engine (a cluster) is another executor and the stages do not change:

    executor.map(fn, items, state) -> iterator of fn(state, item), in the order of `items`

`state` is what every item's work needs (a ready Localizer: its components, the retrieval index, the
map's points). The local executor forks its workers from the process that built `state` (components
built once, no copy sent); each worker opens the map's files itself and runs torch, OpenCV, faiss and BLAS
at one thread, so N workers use N cores. Results come back in the items' order, and an item's work is
seeded by the config, so N workers give the results of one (float sums aside: docs/scaling.md, "Workers").
"""
from __future__ import annotations

from semloc.core.errors import ConfigError
from semloc.core.executors import local
from semloc.core.executors.base import Recipe, absolute_paths, cores
from semloc.core.executors.local import LocalExecutor

__all__ = ["EXECUTORS", "LocalExecutor", "Recipe", "absolute_paths", "cores", "local", "make"]


def _ray_executor(**kw):
    from semloc.core.executors.ray import RayExecutor  # Ray is imported only when executor=ray is chosen

    return RayExecutor(**kw)


EXECUTORS = {"local": LocalExecutor, "ray": _ray_executor}


def make(conf):
    """The executor an `executor` config node names (executor=local by default)."""
    if conf is None:
        return LocalExecutor()
    name = conf.get("name", "local")
    if name not in EXECUTORS:
        raise ConfigError(f"executor={name!r} is not one of {sorted(EXECUTORS)}")
    return EXECUTORS[name](**{k: v for k, v in dict(conf).items() if k != "name"})
