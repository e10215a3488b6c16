"""The report's data: its options and the runs it draws (one folder with results.json each)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from semloc.core.errors import ConfigError


@dataclass(frozen=True)
class ReportConf:
    out: str | None = None          # the report folder; None = RESULTS/report
    dataset: str | None = None      # the dataset (images, ground truth); None = the one results.json names
    map_dir: str | None = None      # the map (semantic points); None = the one results.json names
    top_k: int = 10                 # retrieved database images shown per query
    max_queries: int | None = None  # per run, the first N in the page's order (failures first); None = all
    max_side: int = 640             # longer side of the per-query pictures, px (never enlarged)
    thumb_width: int = 200          # width of the query and database thumbnails, px

    def __post_init__(self) -> None:
        if self.top_k < 0 or self.max_side < 16 or self.thumb_width < 16 or (self.max_queries or 0) < 0:
            raise ConfigError(f"report needs top_k >= 0, max_queries >= 0, max_side >= 16 and thumb_width >= 16 px; "
                              f"got top_k={self.top_k}, max_queries={self.max_queries}, max_side={self.max_side}, "
                              f"thumb_width={self.thumb_width}")


@dataclass
class Run:
    """One localization run: its folder, results.json, and its evaluation (eval.json, or None)."""

    name: str
    path: Path
    doc: dict
    eval: dict | None = None
    flags: list[str] = field(default_factory=list)
    conditions: dict[str, str] = field(default_factory=dict)   # the dataset's {query: condition}
