"""Hybrid retrieval: two retrievers, their rankings fused (the paper's NetVLAD + vocabulary tree test).

`fusion=union` interleaves the two top-k lists (first the best of each, then the second of each, ...,
without repeats) until k images; `fusion=rrf` ranks by reciprocal rank fusion, sum of 1 / (c + rank).
The two members are components named in this config, built through the registry."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import Retriever
from semloc.core.types import Image


@dataclass(frozen=True)
class HybridConf:
    first: dict[str, Any] = field(default_factory=lambda: {"name": "densevlad"})   # a retrieval config node
    second: dict[str, Any] = field(default_factory=lambda: {"name": "netvlad"})
    fusion: str = "union"            # union | rrf
    rrf_c: float = 60.0              # the constant of reciprocal rank fusion
    depth: int = 50                  # how deep each member's list is read before fusing

    def __post_init__(self) -> None:
        if self.fusion not in ("union", "rrf"):
            raise ValueError("fusion must be 'union' or 'rrf'")
        for m in (self.first, self.second):
            if "name" not in m or m["name"] == "hybrid":
                raise ValueError("first and second must each name a (non-hybrid) retrieval component")


def fuse(lists: Sequence[list[tuple[str, float]]], k: int, fusion: str, c: float = 60.0) -> list[tuple[str, float]]:
    """Fuse ranked lists of (name, score) into k names; the score returned is the fused score."""
    if fusion == "rrf":
        acc: dict[str, float] = {}
        for ranked in lists:
            for r, (name, _) in enumerate(ranked):
                acc[name] = acc.get(name, 0.0) + 1.0 / (c + r + 1)
        return sorted(acc.items(), key=lambda kv: (-kv[1], kv[0]))[:k]
    out, seen = [], set()
    for r in range(max((len(l) for l in lists), default=0)):
        for ranked in lists:
            if r < len(ranked) and ranked[r][0] not in seen:
                seen.add(ranked[r][0])
                out.append((ranked[r][0], 1.0 / (r + 1)))
    return out[:k]


class HybridRetrieval(Retriever):
    Conf = HybridConf

    def __init__(self, conf: HybridConf | None = None) -> None:
        super().__init__(conf)
        from semloc.core.components import build

        self.members = [build("retrieval", dict(self.conf.first)), build("retrieval", dict(self.conf.second))]
        self.random_weights = any(getattr(m, "random_weights", False) for m in self.members)

    def _split(self, desc: np.ndarray) -> list[np.ndarray]:
        return [desc[: self._dims[0]], desc[self._dims[0]:]]

    def fit_describe(self, images: Sequence[Image]) -> np.ndarray:
        parts = [m.fit_describe(images) for m in self.members]
        self._dims = [p.shape[1] for p in parts]
        return np.concatenate(parts, 1)

    def fit(self, images: Sequence[Image]) -> None:
        self.fit_describe(images)

    def describe(self, image: Image) -> np.ndarray:
        parts = [m.describe(image) for m in self.members]
        self._dims = [len(p) for p in parts]
        return np.concatenate(parts)

    def state(self) -> dict[str, np.ndarray]:
        out = {"dims": np.array(self._dims)}
        for i, m in enumerate(self.members):
            out.update({f"m{i}_{k}": v for k, v in m.state().items()})
        return out

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        self._dims = [int(d) for d in state["dims"]]
        for i, m in enumerate(self.members):
            m.load_state({k[3:]: v for k, v in state.items() if k.startswith(f"m{i}_")})

    def index(self, names: Sequence[str], descriptors: np.ndarray, kind: str = "exact") -> None:
        descriptors = np.asarray(descriptors, np.float32)
        for m, part in zip(self.members, self._split(descriptors.T)):
            m.index(names, np.ascontiguousarray(part.T), kind)

    def query(self, descriptor: np.ndarray, k: int) -> list[tuple[str, float]]:
        lists = [m.query(part, max(k, self.conf.depth)) for m, part in zip(self.members, self._split(np.asarray(descriptor)))]
        return fuse(lists, k, self.conf.fusion, self.conf.rrf_c)


@hookimpl
def semloc_register_retrieval(register):
    register("hybrid", HybridRetrieval)
