"""executor=ray on a local Ray instance (ray.init(num_cpus=2)): the same poses as the local executor (the
same map files: tests/core/executors/test_local.py), a worker that dies is restarted and its item run again, and fn's exceptions
reach the caller."""
from __future__ import annotations

import os

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="executor=ray needs the optional extra: pip install 'semloc[ray]'")

from semloc import pipeline  # noqa: E402
from semloc.core import executors as executor  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_localize_on_ray_gives_the_poses_of_one_process(local_ray, tiny_map):
    cfg, comps = tiny_map
    runs = {}
    for name, node in (("local", {"name": "local", "workers": 1}), ("ray", {"name": "ray", "workers": 2})):
        c = cfg.copy()
        c.executor = node
        c.localize.max_queries = 6
        runs[name] = pipeline.Localizer(c, comps).run({"semantic": True})["semantic"]
    assert [r.name for r in runs["local"]] == [r.name for r in runs["ray"]] and len(runs["ray"]) == 6
    for a, b in zip(runs["local"], runs["ray"]):
        assert (a.localized, a.num_inliers, a.reason) == (b.localized, b.num_inliers, b.reason), a.name
        if a.localized:
            assert np.array_equal(a.cam_from_world.qvec, b.cam_from_world.qvec)
            assert np.array_equal(a.cam_from_world.tvec, b.cam_from_world.tvec)


def _dies_once(marker_dir, x):
    """Item 3 kills its worker process the first time it runs (a crashed node), then succeeds."""
    marker = os.path.join(marker_dir, f"{x}.died")
    if x == 3 and not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)
    return x * x


def test_a_dead_worker_is_restarted_and_its_item_run_again(local_ray, tmp_path):
    ex = executor.make({"name": "ray", "workers": 2, "max_retries": 2})
    assert list(ex.map(_dies_once, range(8), str(tmp_path))) == [x * x for x in range(8)]
    assert (tmp_path / "3.died").exists()


def _boom(state, x):
    raise RuntimeError(f"item {x}")


def test_errors_reach_the_caller_and_options_are_checked(local_ray):
    with pytest.raises(RuntimeError, match="item 0") as info:
        list(executor.make({"name": "ray", "workers": 2}).map(_boom, range(3), None))
    assert info.type is RuntimeError          # fn's own exception, not Ray's wrapper
    from semloc.core.errors import ConfigError

    with pytest.raises(ConfigError, match="executor.workers must be a positive integer or auto"):
        executor.make({"name": "ray", "workers": 0})
