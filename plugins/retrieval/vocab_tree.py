"""Vocabulary tree retrieval (Nister & Stewenius, CVPR 2006) with spatial re-ranking (as COLMAP's
vote-and-verify): hierarchical k-means over RootSIFT, TF-IDF weighting, inverted-file scoring, then the
top candidates re-ranked by the inliers of a fundamental matrix fitted to their unique-word matches.

Written in numpy/scipy (numpy k-means whether or not faiss is installed: the same tree either way) instead of pycolmap's
VisualIndex, which aborts the
process on a missing vocabulary and returns no scores to Python. The tree is built from the database and
saved in the map (`state`).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
from scipy import sparse

from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import Retriever
from semloc.core.types import Image
from semloc.plugins.retrieval.densevlad import kmeans

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class VocabTreeConf:
    branching: int = 10              # children per node
    depth: int = 3                   # levels: branching ** depth visual words
    max_keypoints: int = 2048        # RootSIFT features per image
    train_descriptors: int = 100000  # database descriptors sampled to learn the tree
    kmeans_iterations: int = 10
    rerank: int = 30                 # candidates re-ranked by spatial verification (0 = off)
    verify_threshold: float = 3.0    # pixels, fundamental-matrix RANSAC
    seed: int = 0

    def __post_init__(self) -> None:
        if self.branching < 2 or self.depth < 1 or self.rerank < 0:
            raise ValueError("need branching >= 2, depth >= 1, rerank >= 0")


def _kmeans(x: np.ndarray, k: int, iters: int, seed: int) -> np.ndarray:
    """numpy's k-means, never faiss's: a tree (and the poses) must not depend on whether faiss is installed."""
    return kmeans(x, k, iters, np.random.default_rng(seed))


class VocabTree(Retriever):
    Conf = VocabTreeConf

    def __init__(self, conf: VocabTreeConf | None = None) -> None:
        super().__init__(conf)
        self._sift = cv2.SIFT_create(nfeatures=self.conf.max_keypoints)
        self.levels: list[np.ndarray] = []  # level l: (branching**l, branching, D) child centroids

    @property
    def num_words(self) -> int:
        return self.conf.branching**self.conf.depth

    def local_features(self, image: Image) -> tuple[np.ndarray, np.ndarray]:
        gray = cv2.cvtColor(image.pixels, cv2.COLOR_RGB2GRAY)
        kps, desc = self._sift.detectAndCompute(gray, None)
        if desc is None or not kps:
            return np.zeros((0, 2), np.float32), np.zeros((0, 128), np.float32)
        desc = desc.astype(np.float32)
        desc = np.sqrt(desc / np.maximum(desc.sum(1, keepdims=True), 1e-12))
        return np.array([k.pt for k in kps], np.float32), desc

    def build_tree(self, train: np.ndarray) -> None:
        b, c = self.conf.branching, self.conf
        node_of = np.zeros(len(train), np.int64)
        self.levels = []
        for level in range(c.depth):
            n_nodes = b**level
            cents = np.zeros((n_nodes, b, train.shape[1]), np.float32)
            for node in range(n_nodes):
                members = train[node_of == node]
                if len(members) >= b:
                    cents[node] = _kmeans(members, b, c.kmeans_iterations, c.seed + node)
                elif len(members):
                    cents[node] = members[np.arange(b) % len(members)]
                else:  # an empty branch: far-away centroids, so that nothing descends into it
                    cents[node] = 1e3
            self.levels.append(cents)
            node_of = self._descend(train, node_of, level)
        logger.info("vocabulary tree: %d words (%d levels of %d) from %d descriptors", self.num_words, c.depth, b, len(train))

    def _descend(self, x: np.ndarray, node_of: np.ndarray, level: int) -> np.ndarray:
        cents = self.levels[level][node_of]                       # (N, b, D)
        d = np.sum((x[:, None, :] - cents) ** 2, -1)
        return node_of * self.conf.branching + np.argmin(d, 1)

    def words(self, desc: np.ndarray) -> np.ndarray:
        node = np.zeros(len(desc), np.int64)
        for level in range(len(self.levels)):
            node = self._descend(desc, node, level)
        return node

    def _tfidf(self, words: np.ndarray) -> np.ndarray:
        v = np.bincount(words, minlength=self.num_words).astype(np.float32) * self.idf
        return v / max(float(np.linalg.norm(v)), 1e-12)

    def fit_describe(self, images: Sequence[Image]) -> np.ndarray:
        c = self.conf
        rng = np.random.default_rng(c.seed)
        feats = [self.local_features(im) for im in images]
        all_desc = np.concatenate([d for _, d in feats])
        train = all_desc[rng.choice(len(all_desc), min(len(all_desc), c.train_descriptors), replace=False)]
        self.build_tree(train)
        words = [self.words(d) for _, d in feats]
        df = np.zeros(self.num_words)
        for w in words:
            df[np.unique(w)] += 1
        self.idf = np.log(len(images) / np.maximum(df, 1)).astype(np.float32)
        self.db_words = words
        self.db_kp = [kp for kp, _ in feats]
        return np.stack([self._tfidf(w) for w in words])

    def fit(self, images: Sequence[Image]) -> None:
        self.fit_describe(images)

    def describe(self, image: Image) -> np.ndarray:
        _, desc = self.local_features(image)
        return self._tfidf(self.words(desc))

    def index(self, names: Sequence[str], descriptors: np.ndarray, kind: str = "exact") -> None:
        self._names = list(names)
        self._inverted = sparse.csr_matrix(np.asarray(descriptors, np.float32))  # images x words

    def query(self, descriptor: np.ndarray, k: int) -> list[tuple[str, float]]:
        scores = self._inverted @ np.asarray(descriptor, np.float32)
        order = np.argsort(-scores, kind="stable")[:k]
        return [(self._names[i], float(scores[i])) for i in order]

    def query_image(self, image: Image, k: int) -> list[tuple[str, float]]:
        """Inverted-file scores, then the top `rerank` candidates ordered by verified inliers."""
        kp, desc = self.local_features(image)
        w = self.words(desc)
        ranked = self.query(self._tfidf(w), max(k, self.conf.rerank))
        if not self.conf.rerank:
            return ranked[:k]
        head = ranked[: self.conf.rerank]
        pos = {n: i for i, n in enumerate(self._names)}
        verified = [(self._verify(kp, w, pos[n]), s, n) for n, s in head]
        verified.sort(key=lambda t: (-t[0], -t[1]))
        out = [(n, float(inl) + s) for inl, s, n in verified] + ranked[self.conf.rerank :]
        return out[:k]

    def _verify(self, kp_q: np.ndarray, w_q: np.ndarray, j: int) -> int:
        """Inliers of a fundamental matrix on the matches of words that occur once in both images."""
        wq, cq = np.unique(w_q, return_counts=True)
        wd, cd = np.unique(self.db_words[j], return_counts=True)
        common = np.intersect1d(wq[cq == 1], wd[cd == 1])
        if len(common) < 8:
            return 0
        iq = {x: i for i, x in enumerate(w_q)}
        idb = {x: i for i, x in enumerate(self.db_words[j])}
        p1 = np.array([kp_q[iq[x]] for x in common], np.float64)
        p2 = np.array([self.db_kp[j][idb[x]] for x in common], np.float64)
        F, mask = cv2.findFundamentalMat(p1, p2, cv2.FM_RANSAC, self.conf.verify_threshold, 0.999)
        return int(mask.sum()) if mask is not None else 0

    def state(self) -> dict[str, np.ndarray]:
        out = {f"level{l}": c for l, c in enumerate(self.levels)}
        out["idf"] = self.idf
        out["db_words"] = np.concatenate(self.db_words).astype(np.int32)
        out["db_kp"] = np.concatenate(self.db_kp).astype(np.float32)
        out["db_offsets"] = np.cumsum([0] + [len(w) for w in self.db_words])
        return out

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        self.levels = [state[f"level{l}"] for l in range(self.conf.depth)]
        self.idf = state["idf"]
        off = state["db_offsets"]
        self.db_words = [state["db_words"][off[i] : off[i + 1]].astype(np.int64) for i in range(len(off) - 1)]
        self.db_kp = [state["db_kp"][off[i] : off[i + 1]] for i in range(len(off) - 1)]


@hookimpl
def semloc_register_retrieval(register):
    register("vocab_tree", VocabTree)
