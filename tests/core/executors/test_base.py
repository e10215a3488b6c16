"""What every executor shares (core/executors/base.py): the cores this process may use, the recipe a remote
worker rebuilds its state from, and the config's folders made absolute for a worker started elsewhere."""
from __future__ import annotations

import copy
import os
import pickle

from semloc.core.executors.base import Recipe, absolute_paths, cores


def test_absolute_paths_against_the_working_directory(tmp_path, monkeypatch):
    cwd = tmp_path.resolve() / "work"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    cfg = {"map_dir": "maps/tiny", "out": "../results", "dataset": {"path": "data/world", "name": "benchmark"},
           "seed": 3, "note": "relative/but/not/a/folder/key", "segmentation": {"name": "synth", "weights": "w.pt"}}
    before = copy.deepcopy(cfg)
    got = absolute_paths(cfg)
    assert got == {"map_dir": f"{cwd}/maps/tiny", "out": f"{tmp_path.resolve()}/results",
                   "dataset": {"path": f"{cwd}/data/world", "name": "benchmark"}, "seed": 3,
                   "note": "relative/but/not/a/folder/key", "segmentation": {"name": "synth", "weights": "w.pt"}}
    assert cfg == before                           # the input, nested dataset node included, is not modified
    assert got["dataset"] is not cfg["dataset"]


def test_absolute_paths_leaves_missing_values_absolute_paths_and_non_strings_alone(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = {"map_dir": "???", "out": "/abs/out", "dataset": {"path": "/abs/data/"}}
    assert absolute_paths(cfg) == {"map_dir": "???", "out": "/abs/out", "dataset": {"path": "/abs/data"}}
    odd = {"map_dir": None, "out": 5, "dataset": "not a node"}
    assert absolute_paths(odd) == {"map_dir": None, "out": 5, "dataset": "not a node"}
    assert absolute_paths({"dataset": {"path": None}}) == {"dataset": {"path": None}}
    assert absolute_paths({}) == {}


def test_absolute_paths_normalizes_dots(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    got = absolute_paths({"map_dir": "./a/../b", "dataset": {"path": "."}})
    assert got == {"map_dir": f"{tmp_path.resolve()}/b", "dataset": {"path": str(tmp_path.resolve())}}


def _build(a, b):
    return {"sum": a + b}


def test_a_recipe_keeps_its_build_and_args_and_travels_pickled():
    r = Recipe(_build, 2, 5)
    assert r.build is _build and r.args == (2, 5)
    assert r.build(*r.args) == {"sum": 7}
    back = pickle.loads(pickle.dumps(r))             # what a remote worker receives
    assert back.build is _build and back.args == (2, 5)
    assert Recipe(_build).args == ()


def test_cores_is_within_the_machine():
    n = cores()
    assert isinstance(n, int) and 1 <= n <= (os.cpu_count() or 1)


def test_cores_counts_the_affinity_not_the_machine(monkeypatch):
    if hasattr(os, "sched_getaffinity"):
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 3, 5})
        assert cores() == 3                               # e.g. `taskset -c 0,3,5`
        monkeypatch.delattr(os, "sched_getaffinity")       # not Linux: the machine's cores
    monkeypatch.setattr(os, "cpu_count", lambda: 6)
    assert cores() == 6
    monkeypatch.setattr(os, "cpu_count", lambda: None)     # unknown: one
    assert cores() == 1
