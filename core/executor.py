"""Where per-item work runs: `executor=local` spreads it over worker processes on this machine.

One small interface, so that another engine (a cluster) is another executor and the stages do not change:

    executor.map(fn, items, state) -> iterator of fn(state, item), in the order of `items`

`state` is what every item's work needs (a ready Localizer: its components, the retrieval index, the
map's points). The local executor forks its workers from the process that built `state`, so each worker
starts with the components already built from the config (models loaded once, third-party plugins
included) and no copy is sent; each worker opens the map's files itself and uses one thread for torch,
OpenCV, faiss and BLAS (numba's kernels are single-threaded), so N workers use N cores and do not oversubscribe the machine. Results come back in
order; what a worker computes does not depend on which worker computes it (the work of an item is
seeded by the config, not by a shared random stream), so N workers give the results of one, bit for bit,
except float sums whose order follows the thread count: a worker runs at one BLAS / torch thread, so
learned or BLAS-made descriptors (NetVLAD's, DenseVLAD's VLADs) differ from a multi-threaded process's in
the last bits (about 1e-7), and a segmenter's argmax can flip at a near-tie (measured: 1 pixel of the default
world's 37 M database pixels); the tiny world's map and every pose tested are the same bit for bit.
"""
from __future__ import annotations

import logging
import os
from contextlib import contextmanager
from typing import Any, Callable, Iterable, Iterator

from .errors import ConfigError

logger = logging.getLogger(__name__)

_STATE: Any = None          # what a forked worker inherited (set by the parent before the fork)
_FN: Callable | None = None
_INIT_ERROR: BaseException | None = None   # a worker whose setup failed reports it with its first item


def cores() -> int:
    """The cores this process may use (its CPU affinity, which containers and `taskset` set)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:      # not Linux
        return os.cpu_count() or 1


@contextmanager
def _one_thread_pools():
    """OpenCV, faiss (OpenMP) and numpy's BLAS (the matcher's matrix products) at one thread while workers
    are forked and run. Their thread pools do not survive a fork, and resizing them in the child waits for
    the parent's threads forever (cv2.setNumThreads hangs there), so the size is set in the parent before
    the fork and restored after."""
    import cv2
    from threadpoolctl import threadpool_limits

    try:
        import faiss
    except ImportError:
        faiss = None
    cv_threads = cv2.getNumThreads()
    omp_threads = faiss.omp_get_max_threads() if faiss is not None else None
    cv2.setNumThreads(1)
    if faiss is not None:
        faiss.omp_set_num_threads(1)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
    finally:
        cv2.setNumThreads(cv_threads)
        if faiss is not None:
            faiss.omp_set_num_threads(omp_threads)


def _cuda_initialized() -> bool:
    import sys

    torch = sys.modules.get("torch")
    return bool(torch is not None and torch.cuda.is_initialized())


def _worker_init() -> None:
    global _INIT_ERROR
    try:              # an exception here would make the pool start the worker again, forever
        import signal

        import torch

        # a worker stopped by the pool (after an error) ends quietly: the failure handler pycolmap's glog
        # installs in the parent would print a stack trace for each worker
        signal.signal(signal.SIGTERM, signal.SIG_DFL)

        torch.set_num_threads(1)        # torch's own pool is rebuilt after a fork
        setup = getattr(_STATE, "worker_setup", None)
        if setup is not None:
            setup()
    except Exception as exc:
        _INIT_ERROR = exc


def _call(item):
    if _INIT_ERROR is not None:
        raise _INIT_ERROR
    return _FN(_STATE, item)


class LocalExecutor:
    """`executor=local`: `workers` processes on this machine (auto: one per core the process may use,
    fewer when there are fewer items than twice that; 1: in this process, no pool)."""

    def __init__(self, workers: int | str = "auto") -> None:
        if workers != "auto" and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
            raise ConfigError(f"executor.workers must be a positive integer or auto, got {workers!r}")
        self.workers = workers

    def workers_for(self, n_items: int) -> int:
        """The processes `map` uses for n_items (1: in this process). Callers that prepare for workers
        (the Localizer opens the map's files per worker) ask here, so they agree with `map`."""
        import multiprocessing

        n = max(1, min(cores(), n_items // 2)) if self.workers == "auto" else int(self.workers)
        if n > 1 and "fork" not in multiprocessing.get_all_start_methods():
            logger.warning("executor=local: this platform cannot fork worker processes; the items run in this process")
            return 1
        if n > 1 and _cuda_initialized():
            logger.info("executor=local: CUDA is in use in this process and does not survive a fork; the items "
                        "run here (executor=ray gives each worker its own GPU)")
            return 1
        return n

    def map(self, fn: Callable, items: Iterable, state: Any) -> Iterator:
        import multiprocessing

        items = list(items)
        n = self.workers_for(len(items))
        if n <= 1:
            for item in items:
                yield fn(state, item)
            return
        global _STATE, _FN
        _STATE, _FN = state, fn
        logger.info("executor=local: %d items on %d worker processes", len(items), n)
        try:
            with _one_thread_pools():
                pool = multiprocessing.get_context("fork").Pool(n, initializer=_worker_init)
                try:
                    yield from pool.imap(_call, items, chunksize=1)
                    pool.close()        # the workers finish and exit by themselves
                    pool.join()
                finally:
                    pool.terminate()    # only stops what is left after an error or an early stop
        finally:
            _STATE, _FN = None, None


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


def _ray_executor(**kw):
    from .ray_executor import RayExecutor      # Ray is imported only when executor=ray is chosen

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
