"""The CLI commands' bodies: each takes the composed config and calls library functions."""
from __future__ import annotations

import logging

from omegaconf import DictConfig

logger = logging.getLogger(__name__)


def synth(cfg: DictConfig) -> int:
    from .core.synth import grid, world

    out = world.write_world(cfg.preset, int(cfg.seed), cfg.out, overwrite=bool(cfg.overwrite))
    if cfg.grid:
        grid.write_grid(cfg.preset, int(cfg.seed), cfg.grid)
        logger.info("picture grid written to %s", cfg.grid)
    print(f"synthetic {cfg.preset} world (seed {cfg.seed}) written to {out}")
    return 0
