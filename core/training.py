"""What every `semloc train-*` command shares: crash-safe checkpoint files and resuming from them."""
from __future__ import annotations

import json
import logging
from pathlib import Path

import torch

from semloc.core.errors import SemlocError
from semloc.core.io import files

logger = logging.getLogger(__name__)


def atomic_save(obj, path: Path) -> None:
    """torch.save through a temporary file and a rename: a killed run never leaves a half-written file."""
    with files.atomic_path(path) as tmp:
        torch.save(obj, tmp)


def save_last(path: Path, model: torch.nn.Module, opt: torch.optim.Optimizer, epoch: int, best: float,
              history: list, conf_key: str, **extra) -> None:
    atomic_save({"model_state": model.state_dict(), "optimizer_state": opt.state_dict(), "epoch": epoch,
                 "best_score": best, "history": json.dumps(history), "train_conf": conf_key, **extra}, path)


def resume(path: Path, model: torch.nn.Module, opt: torch.optim.Optimizer, conf_key: str) -> tuple[int, list, float] | None:
    """(next epoch, history, best score) from a `save_last` file, with the model and optimizer restored;
    None when there is none. A file of another training config is an error naming it."""
    if not path.exists():
        return None
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(ck, dict) or not {"model_state", "optimizer_state", "epoch", "history"} <= set(ck):
            raise ValueError("not a semloc training checkpoint")
    except Exception as exc:   # truncated zip, unpickling error, foreign file: all the same to the user
        raise SemlocError(f"{path} is damaged ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
                          "delete it to train from the start, or use another out=") from None
    if ck.get("train_conf") != conf_key:
        raise SemlocError(f"{path} was written by another training config; use another out= or resume=false")
    model.load_state_dict(ck["model_state"])
    opt.load_state_dict(ck["optimizer_state"])
    logger.info("resuming %s from epoch %d", path.parent, int(ck["epoch"]) + 1)
    return int(ck["epoch"]) + 1, json.loads(ck["history"]), float(ck["best_score"])


def resume_or_start(path: Path, model: torch.nn.Module, opt: torch.optim.Optimizer, conf_key: str,
                    enabled: bool = True) -> tuple[int, list, float]:
    """(first epoch, history, best score): where the `save_last` file at `path` left off when `enabled` and
    it exists (model and optimizer restored), else a fresh start (0, [], -1.0)."""
    resumed = resume(path, model, opt, conf_key) if enabled else None
    return resumed if resumed else (0, [], -1.0)


def end_epoch(net: torch.nn.Module, opt: torch.optim.Optimizer, epoch: int, stats: dict, held_out: dict | None,
              score: float | None, best: float, out: Path, history: list, conf_key: str, on_epoch_end=None) -> float:
    """An epoch's close: its held-out report into `stats`, the weights to OUT/best.pt when `score` beats
    `best`, `stats` into the history and the log, OUT/last.pt (resume point), then `on_epoch_end(epoch,
    stats)`. Returns the best score so far."""
    if held_out is not None:
        stats["held_out"] = held_out
        if score > best:
            best = score
            atomic_save({k: v.clone() for k, v in net.state_dict().items()}, out / "best.pt")
    history.append(stats)
    logger.info("epoch %d: %s", epoch + 1, {k: v for k, v in stats.items() if k != "held_out"} |
                ({"held_out all": stats["held_out"].get("all")} if held_out is not None else {}))
    save_last(out / "last.pt", net, opt, epoch, best, history, conf_key)
    if on_epoch_end is not None:
        on_epoch_end(epoch, stats)
    return best


def load_best(net: torch.nn.Module, out: Path) -> None:
    """The weights of OUT/best.pt into `net` (when a held-out set chose them)."""
    if (out / "best.pt").exists():
        net.load_state_dict(torch.load(out / "best.pt", map_location="cpu", weights_only=True))
