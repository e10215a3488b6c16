"""StageClock: the seconds build-map spent on each stage of a part, in map.json (parts.<part>.stages.<stage>).
Time is a fake clock here, so every expected number is a hand sum; map.json is read back as JSON."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from semloc.core.io.mapdir import MapDir, StageClock
from semloc.core.io.mapdir import clock as clock_module


class FakeTime:
    def __init__(self) -> None:
        self.now = 1000.0

    def time(self) -> float:
        return self.now


@pytest.fixture
def t(monkeypatch) -> FakeTime:
    fake = FakeTime()
    monkeypatch.setattr(clock_module, "time", fake)
    return fake


def _stages(map_dir: Path, part: str = "map") -> dict:
    return json.loads((map_dir / "map.json").read_text())["parts"][part].get("stages", {})


def _md(path: Path, digest: str = "h", data: str | None = "d") -> MapDir:
    md = MapDir(path)
    md.begin_part("map", digest, data)
    return md


def test_seconds_add_up_over_two_uses_of_a_stage_and_total_sums_the_stages(tmp_path, t):
    md = _md(tmp_path)
    clock = StageClock(md, "map")
    with clock("depth"):
        t.now += 3.5
    assert _stages(tmp_path) == {"depth": {"seconds": 3.5}}
    with clock("depth"):
        t.now += 1.25
    with clock("fuse"):
        t.now += 2.0
    assert _stages(tmp_path) == {"depth": {"seconds": 4.75}, "fuse": {"seconds": 2.0}}
    assert clock.total() == 6.75


def test_seconds_are_rounded_to_hundredths(tmp_path, t):
    clock = StageClock(_md(tmp_path), "map")
    with clock("a"):
        t.now += 1.23456
    with clock("b"):
        t.now += 0.006
    assert _stages(tmp_path) == {"a": {"seconds": 1.23}, "b": {"seconds": 0.01}}
    assert clock.total() == 1.24


def test_reused_is_set_only_when_no_earlier_run_of_the_build_timed_the_stage(tmp_path, t):
    clock = StageClock(_md(tmp_path), "map")
    with clock("sfm") as st:            # found on disk from an earlier build
        st.reused()
        t.now += 0.5
    with clock("depth"):                 # computed by this build ...
        t.now += 4.0
    with clock("depth") as st:           # ... so finding it on disk in a resumed run is not "reused"
        st.reused()
        t.now += 1.0
    assert _stages(tmp_path) == {"sfm": {"seconds": 0.5, "reused": True}, "depth": {"seconds": 5.0}}


def test_a_resumed_build_keeps_the_earlier_runs_seconds_and_a_rebuild_starts_from_zero(tmp_path, t):
    with StageClock(_md(tmp_path), "map")("depth"):
        t.now += 3.0
    md = _md(tmp_path)                           # the next run of the same build (same config and data)
    with StageClock(md, "map")("depth") as st:
        st.reused()                              # an earlier run of this build computed it
        t.now += 2.0
    assert _stages(tmp_path) == {"depth": {"seconds": 5.0}}
    md = _md(tmp_path, data="other data")        # another build of the part: its time starts again
    assert _stages(tmp_path) == {}
    with StageClock(md, "map")("depth") as st:
        st.reused()
        t.now += 0.25
    assert _stages(tmp_path) == {"depth": {"seconds": 0.25, "reused": True}}


def test_tick_saves_at_most_every_tick_seconds_so_a_kill_keeps_the_time_to_the_last_save(tmp_path, t):
    assert StageClock.TICK_SECONDS == 10.0
    stage = StageClock(_md(tmp_path), "map")("depth")
    st = stage.__enter__()                                          # never left: the run is killed in this stage
    t.now += 5.0
    st.tick()
    assert _stages(tmp_path) == {}                                  # 5 s since the start: not saved yet
    t.now += 6.0
    st.tick()
    assert _stages(tmp_path) == {"depth": {"seconds": 11.0}}
    t.now += 4.0
    st.tick()
    assert _stages(tmp_path) == {"depth": {"seconds": 11.0}}         # 4 s since the last save
    t.now += 6.0
    st.tick()
    assert _stages(tmp_path) == {"depth": {"seconds": 21.0}}
    t.now += 3.0                                                    # killed 3 s after the last save
    with StageClock(_md(tmp_path), "map")("depth"):                # the next run resumes from map.json
        t.now += 1.0
    assert _stages(tmp_path) == {"depth": {"seconds": 22.0}}


def test_a_stage_that_raises_still_records_its_time(tmp_path, t):
    clock = StageClock(_md(tmp_path), "map")
    with pytest.raises(RuntimeError, match="boom"):
        with clock("fuse"):
            t.now += 2.5
            raise RuntimeError("boom")
    assert _stages(tmp_path) == {"fuse": {"seconds": 2.5}}


def test_clocks_of_two_parts_do_not_mix(tmp_path, t):
    md = _md(tmp_path)
    md.begin_part("semantics", "s")
    with StageClock(md, "map")("depth"):
        t.now += 1.0
    with StageClock(md, "semantics")("segment"):
        t.now += 2.0
    assert _stages(tmp_path, "map") == {"depth": {"seconds": 1.0}}
    assert _stages(tmp_path, "semantics") == {"segment": {"seconds": 2.0}}
    assert StageClock(md, "map").total() == 1.0 and StageClock(md, "semantics").total() == 2.0
