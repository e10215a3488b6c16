"""The query half's options (`localize:` in every command that localizes): one dataclass, the only place
their defaults live. The config tree composes them as `localize:` (conf/common.yaml's defaults list);
the Localizer checks a run's values here (unknown keys, types and ranges are errors naming the key)."""
from __future__ import annotations

from dataclasses import dataclass, field

from semloc.core.semantic import VISIBILITY

PROJECTED_POINTS = ("all", "retrieved_image")
LIFT = ("depth", "sfm_then_depth", "sfm")
CLUSTERING = ("none", "covisibility")


@dataclass(frozen=True)
class AcceptConf:
    """When a pose is `accepted` (results.json; `semloc evaluate` reports how often that is right). Calibrated
    on the default world, seed 1 (docs/paper.md)."""

    min_inliers: int = 12             # at least this many final inliers,
    min_hull_fraction: float = 0.08   # their convex hull covers at least this share of the image,
    min_image_score: int = 1          # and (semantic runs) the image giving most of them has this semantic score


@dataclass(frozen=True)
class LocalizeConf:
    top_k: int = 20                   # retrieved database images per query (paper: 20 day)
    # per-condition k (conditions.txt): exact name, else the longest key that is a prefix up to - or _
    # (night-rain takes night's k), else top_k
    top_k_by_condition: dict[str, int] = field(default_factory=lambda: {"night": 30})
    min_matches: int = 12             # 2D-3D matches a retrieved image needs for its temporary pose
    min_temp_inliers: int = 10        # a temporary pose with fewer inliers is not scored (score 0)
    depth_tolerance: float = 0.1      # neighbours within this relative inverse depth are interpolated (else left out)
    # 2D-3D of a database keypoint: depth (the paper: its image's depth map) | sfm_then_depth (the map's
    # triangulated SfM point of an observation within lift_radius px, else the depth map; map=mvs maps;
    # docs/mvs_log.md) | sfm (the triangulated point only: hloc's triangulated map, as a reference; docs/real.md)
    lift: str = "depth"
    lift_radius: float = 1.0          # pixels (sfm_then_depth)
    distance_margin: float = 0.0      # widen eq. (1): d_min (1 - m) < |C_Q - X| < d_max (1 + m)
    cone_margin_deg: float = 0.0      # widen eq. (2) by this many degrees
    # eq. (2)'s cone: paper (bisector of the extreme lines of sight, half-angle = their angle) | mean_cone
    # (mean direction, largest deviation, map.min_cone_deg floor)
    visibility: str = "paper"
    projected_points: str = "all"     # semantic score projects: all visible map points (paper) | retrieved_image (its points)
    # s: the final RANSAC counts a match only where the pose puts its point within s times (1/s) the depth its
    # database image saw it at (None: the paper, any depth in front; pipeline hybrid_superpoint_robust;
    # docs/features.md)
    max_scale_change: float | None = None
    drop_dynamic_matches: bool = True  # no 2D-3D match on a dynamic class of the database segmentation (paper: none in the map)
    max_queries: int | None = None    # localize only the first N queries (quick looks)
    # localize only the queries of these conditions (conditions.txt; night also takes night-rain), e.g. [night]
    conditions: list[str] | None = None
    cache_images: int = 64            # database images (features, depth, visibility) kept in memory
    query_cache: str | None = None    # DIR: keep query features there, by feature config (`compare` sets it)
    # covisibility: one pose per covisibility cluster of the retrieved images, most inliers wins (hloc)
    clustering: str = "none"
    # a pose with most of its inliers behind the camera, or farther from every database camera than the
    # scene's extent (the box around the database cameras and the map's points), is recorded as failed with
    # that reason instead of as localized (docs/speed.md; a right pose fails only for a query farther from
    # every database camera than the scene is wide)
    reject_implausible: bool = True
    accept: AcceptConf = field(default_factory=AcceptConf)

    def __post_init__(self) -> None:
        for key, allowed in (("visibility", VISIBILITY), ("projected_points", PROJECTED_POINTS), ("lift", LIFT),
                             ("clustering", CLUSTERING)):
            if getattr(self, key) not in allowed:
                raise ValueError(f"localize.{key} must be one of {allowed}, got {getattr(self, key)!r}")
        if self.max_scale_change is not None and not float(self.max_scale_change) > 1:
            raise ValueError(f"localize.max_scale_change must be > 1 (a ratio of depths) or null, got {self.max_scale_change}")
        if self.lift_radius < 0:
            raise ValueError(f"localize.lift_radius must be >= 0 pixels, got {self.lift_radius}")
        if self.top_k < 1 or any(int(k) < 1 for k in self.top_k_by_condition.values()):
            raise ValueError(f"localize.top_k and top_k_by_condition need k >= 1, got {self.top_k}, {dict(self.top_k_by_condition)}")


def default_node() -> dict:
    """The `localize:` node the config tree composes (plain values: a run's keys are checked by the Localizer)."""
    from omegaconf import OmegaConf

    return OmegaConf.to_container(OmegaConf.structured(LocalizeConf), resolve=True)
