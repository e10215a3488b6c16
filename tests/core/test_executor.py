"""executor=local: queries spread over worker processes give the results of one process."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core import executor, pipeline
from semloc.core.errors import ConfigError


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


def test_a_worker_exception_reaches_the_caller_and_results_keep_their_order():
    ex = executor.LocalExecutor(2)
    assert list(ex.map(lambda state, x: state * x, range(20), 3)) == [3 * x for x in range(20)]

    def boom(state, x):
        raise RuntimeError(f"item {x}")

    with pytest.raises(RuntimeError, match="item 0"):
        list(ex.map(boom, range(4), None))
