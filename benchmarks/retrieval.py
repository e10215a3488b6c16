"""Retrieval benchmarks.

    python benchmarks/retrieval.py scaling                 # index build and query time, faiss vs numpy
    python benchmarks/retrieval.py recall WORLD_DIR [NAME ...] [netvlad=MODEL.pt]   # recall@k per condition

`scaling`: random L2-normalized 4096-D descriptors (the NetVLAD size) for 1k, 10k, 100k database images,
100 queries, top 30. `recall`: DenseVLAD, vocabulary tree, NetVLAD (RANDOM weights: flagged), NetVLAD with the
shipped synthetic-world model (`semloc:netvlad_synth`, or netvlad=MODEL.pt from `semloc train-retrieval`) and the
hybrid of DenseVLAD + vocabulary tree; a database image counts when it is within 10 m and 45 degrees of the query.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np


def scaling() -> None:
    from semloc.core.nn_index import NNIndex

    rng = np.random.default_rng(0)
    print(f"{'database':>9} {'backend':>8} {'kind':>6} {'build s':>9} {'query ms':>9}")
    for n in (1_000, 10_000, 100_000):
        db = rng.standard_normal((n, 4096), dtype=np.float32)
        db /= np.linalg.norm(db, axis=1, keepdims=True)
        q = db[:100] + 0.01 * rng.standard_normal((100, 4096), dtype=np.float32)
        for backend, kind in (("numpy", "exact"), ("faiss", "exact"), ("faiss", "hnsw")):
            if kind == "hnsw" and n > 10_000:
                continue  # HNSW construction of 100k x 4096-D takes minutes on 2 cores
            t = time.perf_counter()
            index = NNIndex(db, kind, backend)
            build = time.perf_counter() - t
            t = time.perf_counter()
            index.search(q, 30)
            print(f"{n:>9} {backend:>8} {kind:>6} {build:>9.3f} {1000 * (time.perf_counter() - t) / len(q):>9.3f}")
        del db


def recall(world: Path, only: list[str] | None = None, netvlad: str = "semloc:netvlad_synth") -> None:
    import semloc
    from semloc.core.evaluation.metrics import retrieval_recall
    from semloc.core.io.dataset import Dataset

    ds = Dataset.open(world)
    gt = ds.query_ground_truth()
    conds = {q.name: q.condition for q in ds.queries}
    db_images = [ds.image(r.name) for r in ds.database]
    methods = {
        "DenseVLAD": {"name": "densevlad"},
        "vocabulary tree (re-ranked)": {"name": "vocab_tree"},
        "NetVLAD (RANDOM weights)": {"name": "netvlad", "resize_max": 640},
        f"NetVLAD {netvlad.split('/')[-1]}": {"name": "netvlad", "weights": netvlad, "resize_max": 320},
        "hybrid DenseVLAD + vocab tree": {"name": "hybrid", "first": {"name": "densevlad"}, "second": {"name": "vocab_tree"}},
    }
    if only:
        methods = {k: v for k, v in methods.items() if any(k.lower().startswith(o.lower()) for o in only)}
    order = sorted(set(conds.values())) + ["all"]
    print(f"retrieval recall @1/5/10/20/30 (%) on {world}")
    print(f"{'method':<32} " + " ".join(f"{c:>24}" for c in order))
    for name, node in methods.items():
        r = semloc.build("retrieval", node)
        t = time.perf_counter()
        r.index([x.name for x in ds.database], r.fit_describe(db_images))
        fit = time.perf_counter() - t
        t = time.perf_counter()
        got = {q.name: [n for n, _ in r.query_image(ds.image(q.name), 30)] for q in ds.queries}
        per_query = (time.perf_counter() - t) / len(ds.queries)
        rec = retrieval_recall(got, {x.name: x.cam_from_world for x in ds.database}, gt, conds)
        cells = ["/".join(f"{100 * rec[c][f'@{k}']:.0f}" for k in (1, 5, 10, 20, 30)) for c in order]
        print(f"{name:<32} " + " ".join(f"{c:>24}" for c in cells) + f"   fit {fit:.0f} s, {per_query:.2f} s/query")


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "scaling":
        scaling()
    elif len(sys.argv) >= 3 and sys.argv[1] == "recall":
        names = [a for a in sys.argv[3:] if not a.startswith("netvlad=")]
        model = next((a.split("=", 1)[1] for a in sys.argv[3:] if a.startswith("netvlad=")), "semloc:netvlad_synth")
        recall(Path(sys.argv[2]), names or None, model)  # optional method-name prefixes, e.g. DenseVLAD "NetVLAD m"
    else:
        sys.exit(__doc__)
