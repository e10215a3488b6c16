"""The abstract interface of each kind of component. Each has one or two abstract methods.

Every implementation carries a `Conf` dataclass (its options, defaults and validation in
`__post_init__`) and is constructed as `Impl(conf)`. Optional capabilities (batching, GPU, fitting on
the database) are extra methods with defaults, never new interfaces.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Sequence

import numpy as np

from semloc.core.types import (
    Camera,
    Correspondences2D3D,
    Image,
    LabelMap,
    LocalFeatures,
    MapHandle,
    Matches,
    Pose,
    PoseEstimate,
)


@dataclass(frozen=True)
class NoOptions:
    """The Conf of a component without options."""


class Component(abc.ABC):
    """Base of all components: holds the validated `conf`."""

    Conf: ClassVar[type] = NoOptions

    def __init__(self, conf: Any | None = None) -> None:
        if conf is None:
            conf = self.Conf()
        elif not isinstance(conf, self.Conf):
            raise TypeError(f"{type(self).__name__} takes a {self.Conf.__name__}, got {type(conf).__name__}")
        self.conf = conf

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.conf!r})"


class FeatureExtractor(Component):
    """Detects keypoints and computes local descriptors."""

    @abc.abstractmethod
    def extract(self, image: Image) -> LocalFeatures:
        """Keypoints (N, 2) in COLMAP pixel convention, scores (N,), descriptors (N, D)."""

    def extract_batch(self, images: Sequence[Image]) -> list[LocalFeatures]:
        """Extract several images; override when the model batches."""
        return [self.extract(im) for im in images]


class Matcher(Component):
    """Matches the local features of a query to those of a database image (same kind)."""

    @abc.abstractmethod
    def match(self, feats_q: LocalFeatures, feats_db: LocalFeatures) -> Matches:
        """Index pairs (M, 2) of (query, database) keypoints and scores (M,)."""


class GlobalDescriptor(Component):
    """Computes one descriptor per image for retrieval."""

    @abc.abstractmethod
    def describe(self, image: Image) -> np.ndarray:
        """(D,) float32 descriptor, L2-normalized unless the implementation says otherwise."""

    def fit(self, images: Sequence[Image]) -> None:
        """Learn what the descriptor needs from database images (codebook, PCA). Default: nothing."""

    def fit_describe(self, images: Sequence[Image]) -> np.ndarray:
        """`fit`, then the (N, D) descriptors of the same images; override to share work between the two."""
        self.fit(images)
        return np.stack([self.describe(im) for im in images])

    # The database's descriptors on build-map's workers. A descriptor that learns nothing from the database
    # (fit and fit_describe not overridden: NetVLAD) is described image by image there. One that learns
    # (DenseVLAD) may split its fit in per-image steps and one step in this process; fit_describe should
    # then be these steps in a row, so that one process and N workers give the same map:
    #     fit_from_samples([fit_sample(im, i, n) ...]); finish_fit(np.stack([describe_unfinished(im) ...]))
    # Without them (vocabulary tree, hybrid) fit_describe runs in this process.

    #: fit_sample, fit_from_samples, describe_unfinished and finish_fit are implemented
    split_fit: ClassVar[bool] = False

    def fits_nothing(self) -> bool:
        """describe() needs nothing from the database (neither fit nor fit_describe is overridden)."""
        return type(self).fit is GlobalDescriptor.fit and type(self).fit_describe is GlobalDescriptor.fit_describe

    def fit_sample(self, image: Image, index: int, count: int) -> Any:
        """What the fit learns from one database image, the `index`-th of `count` (seeded per image, not
        by one stream, so that it does not depend on which worker computes it)."""
        raise NotImplementedError

    def fit_from_samples(self, samples: list) -> None:
        """Fit from every database image's fit_sample, in the database's order."""
        raise NotImplementedError

    def describe_unfinished(self, image: Image) -> np.ndarray:
        """A database image's descriptor before the last, whole-database step of the fit (whitening)."""
        raise NotImplementedError

    def finish_fit(self, unfinished: np.ndarray) -> np.ndarray:
        """The last step of the fit, from every database image's describe_unfinished: the (N, D) descriptors."""
        raise NotImplementedError

    def state(self) -> dict[str, np.ndarray]:
        """Arrays learned by `fit`, saved in the map. Default: none."""
        return {}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore what `state` returned."""


class Retriever(GlobalDescriptor):
    """A global descriptor with an index: `index` the database, then `query` the top k.

    The default index is inner-product search over L2-normalized descriptors (core.nn_index: faiss when
    installed, exact by default; numpy otherwise); implementations with their own index (vocabulary
    tree) override `index` and `query`.
    """

    def index(self, names: Sequence[str], descriptors: np.ndarray, kind: str = "exact") -> None:
        from semloc.core.nn_index import NNIndex

        descriptors = np.asarray(descriptors, dtype=np.float32)
        if descriptors.ndim != 2 or descriptors.shape[0] != len(names):
            raise ValueError(f"index: descriptors must be ({len(names)}, D), got {descriptors.shape}")
        self._names = list(names)
        self._nn = NNIndex(descriptors, kind)

    def query(self, descriptor: np.ndarray, k: int) -> list[tuple[str, float]]:
        """The k most similar database images as (name, similarity), best first."""
        if not hasattr(self, "_nn"):
            raise RuntimeError(f"{type(self).__name__}.query called before index(): index the database first")
        sims, idx = self._nn.search(np.asarray(descriptor, dtype=np.float32).reshape(1, -1), k)
        return [(self._names[i], float(s)) for s, i in zip(sims[0], idx[0])]

    def query_image(self, image: Image, k: int) -> list[tuple[str, float]]:
        """Retrieve for an image; override to use more than the global descriptor (spatial re-ranking)."""
        return self.query(self.describe(image), k)


class Segmenter(Component):
    """Semantic segmentation into Cityscapes train ids."""

    @abc.abstractmethod
    def segment(self, image: Image) -> LabelMap:
        """(H, W) uint8 train ids (255 = void) at the image's resolution."""


class _Untimed:
    """The stage of a builder that no build-map times (a builder used on its own)."""

    def tick(self) -> None: ...

    def reused(self) -> None: ...


_UNTIMED = _Untimed()


class MapBuilder(Component):
    """Builds a (dense semantic) map of a dataset's database images into a directory."""

    #: set by build-map before `build`: where per-image work may run (core.executors; `map(fn, items, state)`);
    #: a builder that ignores it runs in the calling process
    executor: Any = None
    #: set by build-map: the database has no segmentation (segmentation=none), so the points stay unlabelled
    #: (void) and none is removed as void or dynamic
    unlabelled: bool = False
    #: set by build-map: times the builder's stages into map.json (core.io.mapdir.StageClock; `with self.stage(...)`)
    clock: Any = None

    def stage(self, name: str):
        """A context timing one stage of the build (map.json: parts.map.stages.<name>); yields an object with
        tick() (call it in long loops) and reused() (the stage's result was on disk already)."""
        from contextlib import nullcontext

        return self.clock(name) if self.clock is not None else nullcontext(_UNTIMED)

    @abc.abstractmethod
    def build(self, dataset: Any, out_dir: Path) -> MapHandle:
        """Write the map into `out_dir` (resumable) and return a handle to it."""


class PoseSolver(Component):
    """Absolute pose from 2D-3D correspondences."""

    @abc.abstractmethod
    def solve(
        self,
        points2d: np.ndarray,
        points3d: np.ndarray,
        camera: Camera,
        weights: np.ndarray | None = None,
    ) -> PoseEstimate | None:
        """cam_from_world and inliers, or None when no pose is supported by the data.

        Args:
            points2d: (N, 2) pixels, COLMAP convention.
            points3d: (N, 3) world points.
            camera: the query's intrinsics.
            weights: (N,) non-negative sampling weights; None = uniform.

        A solver may also take `depth_range=` ((N, 2): the depths in the query camera at which each match
        can be an inlier); localize.max_scale_change needs one that does (weighted_ransac); and `kinds=`
        ((N,) ints: each match's feature kind), which the localizer passes to a solver that declares it.
        """


@dataclass(frozen=True)
class RetrievedImage:
    """What the localizer knows of one retrieved database image when the matches are scored."""

    name: str
    visible: np.ndarray              # indices into ScoringInput.points of the map points this image sees
    temp_pose: Pose | None           # the temporary query pose from this image's matches (None: too weak)
    temp_inliers: int
    score: int                       # the paper's image score: label agreements from the temporary pose


@dataclass(frozen=True)
class ScoringInput:
    """A query's 2D-3D matches and what a semantic scorer may use; corr.db_ids index `images`."""

    corr: Correspondences2D3D
    camera: Camera                   # the query's intrinsics
    labels: np.ndarray               # (H, W) the query's segmentation, train ids (255 = void)
    points: Any                      # core.io.mapdir.SemanticPoints: the whole map (images index it)
    images: Sequence[RetrievedImage]
    up: np.ndarray                   # (3,) the map's up direction (unit), from its database cameras
    distance_margin: float = 0.0     # eq. (1)-(2) margins (localize.distance_margin, cone_margin_deg)
    cone_margin: float = 0.0         # radians
    visibility: str = "paper"        # the cone of eq. (2): paper | mean_cone (localize.visibility)


class SemanticScorer(Component):
    """Semantic weights of a query's 2D-3D matches for the final weighted RANSAC."""

    @abc.abstractmethod
    def score(self, inp: ScoringInput) -> np.ndarray:
        """(N,) non-negative weight per match of inp.corr (all zero: no semantic information)."""


#: The config group of each kind and the interface its components implement.
KINDS: dict[str, type[Component]] = {
    "features": FeatureExtractor,
    "matcher": Matcher,
    "retrieval": GlobalDescriptor,
    "segmentation": Segmenter,
    "map": MapBuilder,
    "solver": PoseSolver,
    "scorer": SemanticScorer,
}
