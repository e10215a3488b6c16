"""Module names of the built-in plugins. They load through the same hooks as third-party plugins,
whether or not entry-point autoloading is on (as pytest's default plugins do)."""

BUILTIN_PLUGINS: tuple[str, ...] = (
    "semloc.plugins.features.sift",
    "semloc.plugins.features.matchers",
    "semloc.plugins.features.r2d2",
    "semloc.plugins.features.superpoint",
    "semloc.plugins.features.d2net",
    "semloc.plugins.segmentation.label_files",
    "semloc.plugins.segmentation.deeplab",
    "semloc.plugins.solvers.baselines",
    "semloc.plugins.solvers.weighted_ransac",
    "semloc.plugins.retrieval.densevlad",
    "semloc.plugins.retrieval.netvlad",
    "semloc.plugins.retrieval.hybrid",
    "semloc.plugins.retrieval.vocab_tree",
    "semloc.plugins.mapping.depth_map",
    "semloc.plugins.mapping.sparse_map",
    "semloc.plugins.mapping.mvs_map",
    "semloc.plugins.scoring.consistency",
)
