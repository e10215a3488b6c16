"""executor=local: queries spread over worker processes give the results of one process."""
from __future__ import annotations

import numpy as np
import pytest

from semloc import pipeline
from semloc.core import executors as executor
from semloc.core.errors import ConfigError


@pytest.mark.slow
def test_two_workers_give_the_poses_of_one(tiny_map):
    cfg, comps = tiny_map
    runs = {}
    for workers in (1, 2):
        c = cfg.copy()
        c.executor.workers = workers
        c.localize.max_queries = 6             # three queries per worker
        runs[workers] = pipeline.Localizer(c, comps).run({"semantic": True, "plain": False})
    for variant in ("semantic", "plain"):
        one, two = runs[1][variant], runs[2][variant]
        assert [r.name for r in one] == [r.name for r in two] and len(one) == 6
        for a, b in zip(one, two):
            assert (a.localized, a.num_inliers, a.reason) == (b.localized, b.num_inliers, b.reason), a.name
            if a.localized:
                assert np.array_equal(a.cam_from_world.qvec, b.cam_from_world.qvec)
                assert np.array_equal(a.cam_from_world.tvec, b.cam_from_world.tvec)


def test_workers_option_and_auto():
    with pytest.raises(ConfigError, match="executor.workers must be a positive integer or auto"):
        executor.LocalExecutor(0)
    with pytest.raises(ConfigError, match="executor='nowhere' is not one of"):
        executor.make({"name": "nowhere"})
    auto = executor.LocalExecutor("auto")
    assert auto.workers_for(1) == 1 and auto.workers_for(1000) == executor.cores()
    assert executor.LocalExecutor(3).workers_for(1) == 3


def test_no_fork_while_cuda_is_in_use(monkeypatch):
    """CUDA does not survive a fork: with CUDA initialized in this process the items run here."""
    import os

    monkeypatch.setattr(executor.local, "_cuda_initialized", lambda: True)
    assert executor.LocalExecutor(2).workers_for(4) == 1      # what the Localizer asks before opening the map
    assert set(executor.LocalExecutor(2).map(lambda state, x: os.getpid(), range(4), None)) == {os.getpid()}
    monkeypatch.setattr(executor.local, "_cuda_initialized", lambda: False)
    assert os.getpid() not in set(executor.LocalExecutor(2).map(lambda state, x: os.getpid(), range(4), None))


def test_a_worker_exception_reaches_the_caller_and_results_keep_their_order():
    ex = executor.LocalExecutor(2)
    assert list(ex.map(lambda state, x: state * x, range(20), 3)) == [3 * x for x in range(20)]

    def boom(state, x):
        raise RuntimeError(f"item {x}")

    with pytest.raises(RuntimeError, match="item 0"):
        list(ex.map(boom, range(4), None))


@pytest.mark.slow
def test_build_map_on_two_workers_and_on_ray_writes_the_map_of_one(tiny_world, tmp_path):
    """The per-image work of build-map (features, DenseVLAD's samples and VLADs, the shipped segmenter's
    labels, PatchMatch's photometric and geometric depth maps) on two local workers, then on two Ray actors
    of a local Ray instance (ray.init(num_cpus=2)): every array of the map equals a one-process build's
    (the retrieval descriptors up to float rounding), and the Ray map equals the local workers' exactly."""
    import semloc
    from tests.conftest import map_arrays
    from tests.test_kill_resume import FAST  # map=mvs at coarse settings, segmentation=synth

    def build(name, *over):
        cfg = semloc.compose("build_map", [f"dataset.path={tiny_world}", f"map_dir={tmp_path / name}", *FAST, *over])
        pipeline.build_map(cfg, semloc.api.components(cfg))
        return map_arrays(tmp_path / name)

    one = build("one", "executor.workers=1")
    assert any(k.startswith("semantics.h5") for k in one) and any(k.startswith("mvs_raw/geometric") for k in one)

    def same(a, b, rounding=()):
        assert a.keys() == b.keys()
        for k in a:
            if k in rounding:       # float sums of numpy's BLAS on two threads (this process) or one (a worker)
                d = float(np.max(np.abs(a[k] - b[k])))
                # the whitening's rows are scaled by 1 / singular value (up to ~1e3 here): relative there
                tol = 1e-6 if "pca_proj" not in k else 1e-4 * float(np.max(np.abs(a[k])))
                assert d <= tol, (k, d)
            else:
                assert np.array_equal(a[k], b[k]), k

    two = build("two", "executor.workers=2")
    # DenseVLAD's VLADs are computed on the workers at one BLAS thread: the last bits of the database's
    # descriptors (and the whitening learned from them) differ from this process's, about 1e-7
    same(one, two, rounding={k for k in one if k.startswith("retrieval.npz/") and "codebook" not in k and "names" not in k})
    ray = pytest.importorskip("ray", reason="executor=ray needs the optional extra: pip install 'semloc[ray]'")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        same(two, build("ray", "executor=ray", "executor.workers=2"))    # one thread per worker on both: equal
    finally:
        ray.shutdown()


@pytest.mark.slow
def test_netvlad_describes_the_database_on_workers(tiny_world, tmp_path):
    """A descriptor that learns nothing from the database (the shipped NetVLAD) describes it on two workers:
    retrieval.npz holds, image by image, what describe() gives for that image in this process (at one torch
    thread, as a worker: on two, the last bits of a descriptor differ, about 1e-8)."""
    import semloc
    from semloc.core.io.dataset import Dataset

    cfg = semloc.compose("build_map", [f"dataset.path={tiny_world}", f"map_dir={tmp_path}", "retrieval=netvlad_synth",
                                       "map=depth", "segmentation=synth", "executor.workers=2"])
    comps = semloc.api.components(cfg)
    assert comps.retrieval.fits_nothing() and executor.make(cfg.executor).workers_for(len(Dataset.open(tiny_world).database)) == 2
    pipeline.build_map(cfg, comps)
    ds = Dataset.open(tiny_world)
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)        # as in a worker: torch's convolutions sum in another order on 2 threads
    try:
        with np.load(tmp_path / "retrieval.npz") as z:
            assert list(z["names"]) == [r.name for r in ds.database]
            for name, d in zip(z["names"], z["descriptors"]):
                assert np.array_equal(d, comps.retrieval.describe(ds.image(str(name)))), name
    finally:
        torch.set_num_threads(threads)


def test_a_forked_worker_does_not_keep_the_map_locked(tmp_path):
    """A build forks its workers while it holds MAP/.lock; when the build dies and a worker lives on,
    the next build must get the lock (the worker let go of its copy of the lock file at the fork)."""
    import subprocess
    import sys
    import time

    from semloc.core.errors import SemlocError
    from semloc.core.io.mapdir import MapDir

    script = (
        "import os, sys, time\n"
        "from semloc.core.io.mapdir import MapDir\n"
        f"md = MapDir({str(tmp_path)!r})\n"
        "with md.lock():\n"
        "    child = os.fork()\n"
        "    if child == 0:\n"
        "        time.sleep(60); os._exit(0)\n"     # the worker outlives its parent
        "    print('locked', child, flush=True); time.sleep(60)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        word, child = p.stdout.readline().split()
        assert word == "locked"
        with pytest.raises(SemlocError, match="is being built by semloc pid"):
            with MapDir(tmp_path).lock():
                pass
        p.kill()
        p.wait()
        time.sleep(0.2)
        with MapDir(tmp_path).lock():                  # the orphaned worker still sleeps
            pass
    finally:
        p.kill()
        if "child" in locals():
            import os
            import signal

            try:
                os.kill(int(child), signal.SIGKILL)
            except ProcessLookupError:
                pass
