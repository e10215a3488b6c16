"""`executor=ray`: the same `map(fn, items, state)` on a Ray cluster (or a local Ray instance).

Each worker is a Ray actor that builds `state` once: from its `remote_recipe()` (the config, through the
registry: models load once per worker, third-party plugins load there too), or, for a state without one,
from a pickled copy. Items go to the actors as they free up (ray.util.ActorPool) and results come back in
the items' order to the calling process, which alone writes the map or the results. An actor that dies
is restarted and its item run again (`max_retries`); an exception raised by `fn` is the caller's, as
with the local executor.

    semloc build-map ... executor=ray                        # a local Ray instance with this machine's cores
    RAY_ADDRESS=ray://head:10001 semloc build-map ... executor=ray executor.num_gpus=1
"""
from __future__ import annotations

import logging
import os
from typing import Any, Callable, Iterable, Iterator

from semloc.core.errors import ConfigError
from semloc.core.executors.base import Recipe

logger = logging.getLogger(__name__)


def _ray():
    try:
        import ray
    except ImportError:
        raise ConfigError("executor=ray needs Ray: pip install 'semloc[ray]' (or pip install ray)") from None
    return ray


class _Worker:
    """A Ray actor holding one rebuilt state."""

    def __init__(self, recipe: Any, threads: int) -> None:
        import cv2
        import torch
        from threadpoolctl import threadpool_limits

        threads = max(1, threads)           # the actor's CPUs: torch, OpenCV, faiss and BLAS use that many
        torch.set_num_threads(threads)
        cv2.setNumThreads(threads)
        threadpool_limits(threads)
        try:
            import faiss

            faiss.omp_set_num_threads(threads)
        except ImportError:
            pass
        self.state = recipe.build(*recipe.args) if isinstance(recipe, Recipe) else recipe
        setup = getattr(self.state, "worker_setup", None)
        if setup is not None:
            setup()

    def run(self, fn: Callable, item: Any) -> Any:
        return fn(self.state, item)


class RayExecutor:
    """`executor=ray`: `workers` Ray actors (auto: the cluster's CPUs / num_cpus, at most one per item),
    each with `num_cpus` CPUs (its torch threads) and `num_gpus` GPUs. `address`: a running cluster
    (default: $RAY_ADDRESS, else a local instance started here with `local_cpus` CPUs, default all)."""

    def __init__(self, workers: int | str = "auto", address: str | None = None, num_cpus: float = 1,
                 num_gpus: float = 0, max_retries: int = 3, local_cpus: int | None = None) -> None:
        if workers != "auto" and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
            raise ConfigError(f"executor.workers must be a positive integer or auto, got {workers!r}")
        if num_cpus <= 0 or num_gpus < 0 or max_retries < 0:
            raise ConfigError("executor=ray needs num_cpus > 0, num_gpus >= 0 and max_retries >= 0")
        self.workers, self.address, self.num_cpus, self.num_gpus = workers, address, num_cpus, num_gpus
        self.max_retries, self.local_cpus = max_retries, local_cpus

    def _init(self):
        ray = _ray()
        if not ray.is_initialized():
            address = self.address or os.environ.get("RAY_ADDRESS")
            if address:
                ray.init(address=address, logging_level=logging.WARNING)
            else:
                ray.init(num_cpus=self.local_cpus, include_dashboard=False, logging_level=logging.WARNING)
        return ray

    def workers_for(self, n_items: int) -> int:
        if self.workers != "auto":
            return max(1, min(int(self.workers), n_items))
        res = self._init().cluster_resources()
        n = int(res.get("CPU", 1) // self.num_cpus)
        if self.num_gpus > 0:       # an actor that can never be placed would hold its item forever
            n = min(n, int(res.get("GPU", 0) // self.num_gpus))
            if n < 1:
                raise ConfigError(f"executor.num_gpus={self.num_gpus}: the Ray cluster has {res.get('GPU', 0)} GPU(s)")
        return max(1, min(n, n_items))

    def map(self, fn: Callable, items: Iterable, state: Any) -> Iterator:
        items = list(items)
        if not items:
            return
        ray = self._init()
        from ray.util import ActorPool

        n = self.workers_for(len(items))
        recipe = state.remote_recipe() if hasattr(state, "remote_recipe") else state
        actor = ray.remote(num_cpus=self.num_cpus, num_gpus=self.num_gpus, max_restarts=self.max_retries,
                           max_task_retries=self.max_retries)(_Worker)
        actors = [actor.remote(recipe, int(self.num_cpus)) for _ in range(n)]
        logger.info("executor=ray: %d items on %d actors", len(items), n)
        fn_ref = ray.put(fn)              # sent once, not with every item
        try:
            for out in ActorPool(actors).map(lambda a, item: a.run.remote(fn_ref, item), items):
                yield out
        except ray.exceptions.RayTaskError as exc:
            cause = getattr(exc, "cause", None)
            if isinstance(cause, BaseException):
                raise cause from None     # fn's own exception, as with the local executor
            raise
        finally:
            for a in actors:
                ray.kill(a)
