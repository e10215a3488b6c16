"""core.report.model: ReportConf's defaults and checks (each invalid value a ConfigError naming it), Run's defaults."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from semloc.core.errors import ConfigError, SemlocError
from semloc.core.report.model import ReportConf, Run


def test_report_conf_defaults_are_the_documented_ones():
    c = ReportConf()
    assert (c.out, c.dataset, c.map_dir) == (None, None, None)
    assert (c.top_k, c.max_queries, c.max_side, c.thumb_width) == (10, None, 640, 200)


@pytest.mark.parametrize("field, value, named", [
    ("top_k", -1, "top_k=-1"),
    ("max_queries", -3, "max_queries=-3"),
    ("max_side", 15, "max_side=15"),
    ("max_side", 0, "max_side=0"),
    ("thumb_width", 15, "thumb_width=15"),
    ("thumb_width", -200, "thumb_width=-200"),
])
def test_an_invalid_value_is_a_config_error_naming_it(field, value, named):
    with pytest.raises(ConfigError) as info:
        ReportConf(**{field: value})
    message = str(info.value)
    assert named in message
    assert field in message.split("got")[0]       # the rule names the option too
    assert isinstance(info.value, SemlocError) and isinstance(info.value, ValueError)


def test_the_message_shows_every_value_given():
    with pytest.raises(ConfigError) as info:
        ReportConf(top_k=-2, max_queries=5, max_side=100, thumb_width=3)
    for part in ("top_k=-2", "max_queries=5", "max_side=100", "thumb_width=3"):
        assert part in str(info.value)


@pytest.mark.parametrize("kwargs", [
    {"top_k": 0}, {"max_queries": 0}, {"max_queries": None}, {"max_side": 16}, {"thumb_width": 16},
    {"top_k": 0, "max_queries": 0, "max_side": 16, "thumb_width": 16},
    {"out": "r", "dataset": "d", "map_dir": "m", "top_k": 3, "max_queries": 7, "max_side": 4096, "thumb_width": 64},
])
def test_the_boundary_values_are_accepted(kwargs):
    c = ReportConf(**kwargs)
    for k, v in kwargs.items():
        assert getattr(c, k) == v


def test_report_conf_is_frozen():
    c = ReportConf()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.top_k = -1  # type: ignore[misc]
    assert c.top_k == 10


def test_run_defaults_and_fresh_containers_per_run():
    a = Run("semantic", Path("r/semantic"), {"queries": []})
    b = Run("no_semantic", Path("r/no_semantic"), {"queries": []})
    assert a.eval is None and a.flags == [] and a.conditions == {}
    a.flags.append("no weights")
    a.conditions["q.jpg"] = "night"
    assert b.flags == [] and b.conditions == {}          # each run its own list and dict
    assert (a.name, a.path, a.doc) == ("semantic", Path("r/semantic"), {"queries": []})


def test_run_keeps_what_it_is_given():
    ev = {"conditions": {}}
    r = Run("x", Path("x"), {}, ev, ["f"], {"q": "day"})
    assert r.eval is ev and r.flags == ["f"] and r.conditions == {"q": "day"}
