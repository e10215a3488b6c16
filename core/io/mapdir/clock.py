"""Stage times of a map part in map.json (what build-map spent where, over the runs of one build)."""
from __future__ import annotations

import time
from contextlib import contextmanager
from typing import TYPE_CHECKING, Iterator

if TYPE_CHECKING:
    from semloc.core.io.mapdir.directory import MapDir


class StageClock:
    """Times the stages of a part into map.json: parts.<part>.stages.<stage> = {seconds, [reused]}. Seconds
    add up over the runs of one build (a killed build's resume keeps what the earlier runs spent; a stage
    interrupted by a kill keeps its time up to its last tick); `reused` marks a stage whose result was
    already on disk from an earlier build (its seconds are this build's, not what the result cost)."""

    TICK_SECONDS = 10.0

    def __init__(self, md: "MapDir", part: str) -> None:
        self.md, self.part = md, part

    def _stages(self) -> dict:
        return self.md.meta["parts"][self.part].setdefault("stages", {})

    @contextmanager
    def __call__(self, stage: str) -> Iterator["_Stage"]:
        st = _Stage(self, self._stages().setdefault(stage, {"seconds": 0.0}))
        try:
            yield st
        finally:
            st.save()

    def total(self) -> float:
        return round(sum(v.get("seconds", 0.0) for v in self._stages().values()), 2)


class _Stage:
    def __init__(self, clock: StageClock, rec: dict) -> None:
        self.clock, self.rec, self.base = clock, rec, float(rec.get("seconds", 0.0))
        self.t0 = self.last = time.time()

    def reused(self) -> None:
        """The stage found its result on disk; `reused` unless an earlier run of this build computed it."""
        if self.base == 0:
            self.rec["reused"] = True

    def tick(self) -> None:
        """Save the time so far (at most every TICK_SECONDS): a kill loses less than that."""
        if time.time() - self.last >= StageClock.TICK_SECONDS:
            self.save()

    def save(self) -> None:
        self.last = time.time()
        self.rec["seconds"] = round(self.base + self.last - self.t0, 2)
        self.clock.md._save()
