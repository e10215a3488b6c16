"""DenseVLAD (Torii et al., "24/7 place recognition by view synthesis", CVPR 2015), without learned weights.

Dense RootSIFT on a regular grid at several patch sizes, VLAD over a codebook learned on the database
(hard assignment, residuals, intra-normalization, L2), then PCA-whitening learned on the database VLADs
and a final L2. `fit` learns codebook and whitening; `state`/`load_state` persist them in the map.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import Retriever
from semloc.core.types import Image

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DenseVLADConf:
    bin_sizes: list[int] = field(default_factory=lambda: [2, 3, 4, 6])  # SIFT spatial bin sizes, px (4x4 bins)
    step: int = 4                    # grid step in pixels (at the resized image)
    max_side: int = 640              # images are resized so that their longer side is at most this
    clusters: int = 64               # codebook size (Torii et al. use 128)
    train_descriptors: int = 30000   # local descriptors sampled from the database to learn the codebook
    kmeans_iterations: int = 15
    pca_dim: int = 256               # whitened dimension (capped at #database images - 1)
    seed: int = 0                    # codebook initialization and descriptor sampling

    def __post_init__(self) -> None:
        if not self.bin_sizes or min(self.bin_sizes) <= 0 or self.step < 1 or self.clusters < 2:
            raise ValueError("bin_sizes must be > 0, step >= 1 and clusters >= 2")


def dense_sift(gray: np.ndarray, bin_size: int, step: int) -> np.ndarray:
    """SIFT descriptors (N, 128) on a regular grid (as VLFeat's dsift): 8 orientation channels of the
    gradient magnitude, each pooled with a bilinear (triangular) window of the bin size, sampled at 4x4
    bin centres around every grid point; L2-normalized, clipped at 0.2, renormalized."""
    g = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), max(0.5, bin_size / 3.0))
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=1)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=1)
    mag, ang = np.hypot(gx, gy), np.mod(np.arctan2(gy, gx), 2 * np.pi) / (2 * np.pi) * 8
    lo = np.floor(ang).astype(np.int64) % 8
    frac = (ang - np.floor(ang)).astype(np.float32)
    chans = np.zeros((8, *gray.shape), np.float32)
    for o in range(8):
        chans[o] = mag * np.where(lo == o, 1 - frac, 0) + mag * np.where((lo + 1) % 8 == o, frac, 0)
    tri = np.concatenate([np.arange(1, bin_size + 1), np.arange(bin_size - 1, 0, -1)]).astype(np.float32)
    tri /= tri.sum()
    pooled = np.stack([cv2.sepFilter2D(c, -1, tri, tri) for c in chans])
    h, w = gray.shape
    half = 2 * bin_size
    ys = np.arange(half, h - half, step)
    xs = np.arange(half, w - half, step)
    if not len(ys) or not len(xs):
        return np.zeros((0, 128), np.float32)
    offs = (np.arange(4) - 1.5) * bin_size
    yy = np.rint(ys[:, None] + offs[None]).astype(np.int64)  # (ny, 4)
    xx = np.rint(xs[:, None] + offs[None]).astype(np.int64)  # (nx, 4)
    d = pooled[:, yy[:, None, :, None], xx[None, :, None, :]]  # (8, ny, nx, 4, 4)
    d = np.transpose(d, (1, 2, 3, 4, 0)).reshape(len(ys) * len(xs), 128)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    d = np.minimum(d, 0.2)
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)


def kmeans(x: np.ndarray, k: int, iterations: int, rng: np.random.Generator) -> np.ndarray:
    """Lloyd's k-means with k-means++ seeding; (k, D) float32 centres."""
    x = np.asarray(x, np.float32)
    centers = [x[rng.integers(len(x))]]
    d2 = np.sum((x - centers[0]) ** 2, 1)
    for _ in range(1, k):
        centers.append(x[rng.choice(len(x), p=d2 / d2.sum())] if d2.sum() > 0 else x[rng.integers(len(x))])
        d2 = np.minimum(d2, np.sum((x - centers[-1]) ** 2, 1))
    c = np.stack(centers)
    for _ in range(iterations):
        assign = assign_nearest(x, c)
        for j in range(k):
            members = x[assign == j]
            if len(members):
                c[j] = members.mean(0)
    return c


def assign_nearest(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    d = np.sum(x * x, 1)[:, None] + np.sum(c * c, 1)[None] - 2 * x @ c.T
    return np.argmin(d, 1)


class DenseVLAD(Retriever):
    Conf = DenseVLADConf

    def __init__(self, conf: DenseVLADConf | None = None) -> None:
        super().__init__(conf)
        self.codebook: np.ndarray | None = None
        self.pca_mean = self.pca_proj = None

    def local_descriptors(self, image: Image) -> np.ndarray:
        """Dense RootSIFT (N, 128) at every grid point and patch size."""
        gray = cv2.cvtColor(image.pixels, cv2.COLOR_RGB2GRAY)
        scale = min(1.0, self.conf.max_side / max(gray.shape))
        if scale < 1:
            gray = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        d = np.concatenate([dense_sift(gray, int(b), self.conf.step) for b in self.conf.bin_sizes])
        d = d[np.linalg.norm(d, axis=1) > 0]  # flat patches have no descriptor
        d /= np.maximum(d.sum(1, keepdims=True), 1e-12)
        return np.sqrt(d).astype(np.float32)

    def vlad(self, desc: np.ndarray) -> np.ndarray:
        k, dim = self.codebook.shape
        v = np.zeros((k, dim), np.float32)
        if len(desc):
            assign = assign_nearest(desc, self.codebook)
            onehot = np.zeros((k, len(desc)), np.float32)
            onehot[assign, np.arange(len(desc))] = 1.0
            v = onehot @ desc - onehot.sum(1, keepdims=True) * self.codebook  # sum of residuals per cluster
        v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)  # intra-normalization
        v = v.ravel()
        return v / max(float(np.linalg.norm(v)), 1e-12)

    def fit(self, images: Sequence[Image]) -> None:
        self.fit_describe(images)

    split_fit = True   # build-map computes the local descriptors and VLADs on its workers

    def fit_describe(self, images: Sequence[Image]) -> np.ndarray:
        """Learn codebook and whitening on the database and return its descriptors (one pass of local
        descriptors for the codebook sample, one for the VLADs): the split fit's steps in a row."""
        self.fit_from_samples([self.fit_sample(im, i, len(images)) for i, im in enumerate(images)])
        return self.finish_fit(np.stack([self.describe_unfinished(im) for im in images]))

    def fit_sample(self, image: Image, index: int, count: int) -> np.ndarray:
        """The codebook's share of this image's local descriptors (train_descriptors / count of them,
        drawn with a generator seeded by (seed, index))."""
        c = self.conf
        d = self.local_descriptors(image)
        if not len(d):
            return d
        rng = np.random.default_rng([c.seed, index])
        return d[rng.choice(len(d), min(max(1, c.train_descriptors // max(1, count)), len(d)), replace=False)]

    def fit_from_samples(self, samples: list) -> None:
        c = self.conf
        train = np.concatenate(samples) if samples else np.zeros((0, 128), np.float32)
        if len(train) < c.clusters:
            raise ValueError(f"DenseVLAD needs at least {c.clusters} local descriptors to learn its codebook, got {len(train)}")
        self.codebook = kmeans(train, c.clusters, c.kmeans_iterations, np.random.default_rng(c.seed))
        self.pca_mean = self.pca_proj = None

    def describe_unfinished(self, image: Image) -> np.ndarray:
        """The VLAD before whitening."""
        if self.codebook is None:
            raise RuntimeError("DenseVLAD.describe_unfinished before fit_from_samples(): learn the codebook first")
        return self.vlad(self.local_descriptors(image))

    def finish_fit(self, unfinished: np.ndarray) -> np.ndarray:
        """PCA whitening learned on the database's VLADs; returns their whitened descriptors."""
        c, vlads = self.conf, unfinished
        self.pca_mean = vlads.mean(0)
        u, s, vt = np.linalg.svd(vlads - self.pca_mean, full_matrices=False)
        dim = max(1, min(c.pca_dim, len(vlads) - 1, int(np.sum(s > 1e-6 * s[0]))))
        self.pca_proj = (vt[:dim] / (s[:dim, None] / np.sqrt(max(1, len(vlads) - 1)) + 1e-6)).astype(np.float32)
        logger.info("DenseVLAD fitted: %d clusters, %d-D whitened from %d images", c.clusters, dim, len(vlads))
        return self._whiten(vlads)

    def _whiten(self, vlads: np.ndarray) -> np.ndarray:
        v = (vlads - self.pca_mean) @ self.pca_proj.T
        return (v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)).astype(np.float32)

    def describe(self, image: Image) -> np.ndarray:
        if self.codebook is None:
            raise RuntimeError("DenseVLAD.describe before fit(): fit the codebook on the database (semloc build-map does)")
        return self._whiten(self.vlad(self.local_descriptors(image))[None])[0]

    def state(self) -> dict[str, np.ndarray]:
        return {"codebook": self.codebook, "pca_mean": self.pca_mean, "pca_proj": self.pca_proj}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        self.codebook, self.pca_mean, self.pca_proj = state["codebook"], state["pca_mean"], state["pca_proj"]


@hookimpl
def semloc_register_retrieval(register):
    register("densevlad", DenseVLAD)
