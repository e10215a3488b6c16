"""The method, stage by stage, for scripts and notebooks: `build_map` (the map-building half,
core.mapping.build) then a `Localizer` per run (the query half, core.localization.localizer), and
`write_results`. The components come from `semloc.api.components(cfg)`.

    >>> cfg = semloc.api.command_config("localize", ["dataset.path=data/world", "map_dir=maps/world", "out=res"])
    >>> comps = semloc.api.components(cfg)
    >>> pipeline.build_map(cfg, comps)
    >>> results = pipeline.Localizer(cfg, comps).run({"run": True})["run"]
"""
from __future__ import annotations

from semloc.core.components import Components
from semloc.core.io.results import QueryResult, write_results
from semloc.core.localization.localizer import Localizer, hull_area, map_up
from semloc.core.mapping.build import build_map
from semloc.core.mapping.parts import part_hashes

__all__ = ["Components", "Localizer", "QueryResult", "build_map", "hull_area", "map_up", "part_hashes", "write_results"]
