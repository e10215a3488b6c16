"""`executor=local`: worker processes forked from this one (core.executors explains the interface)."""
from __future__ import annotations

import logging
from contextlib import contextmanager
from typing import Any, Callable, Iterable, Iterator

from semloc.core.errors import ConfigError
from semloc.core.executors.base import cores

logger = logging.getLogger(__name__)

_STATE: Any = None          # what a forked worker inherited (set by the parent before the fork)
_FN: Callable | None = None
_INIT_ERROR: BaseException | None = None   # a worker whose setup failed reports it with its first item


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
