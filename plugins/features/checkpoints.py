"""Loading an official checkpoint into a network strictly, with errors that name the option and the file's origin."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import torch
from torch import nn

from semloc.core.errors import MissingWeightsError, SemlocError
from semloc.core.io import weights as official_weights
from semloc.core.types import Image


def load_strict(net: nn.Module, spec: str | None, config_key: str, official: str,
                unwrap: Callable[[dict], dict] = lambda sd: sd, ignore: Iterable[str] = ()) -> nn.Module:
    """`net` with the state dict of the file `spec` names (a path or `official:NAME`), loaded strictly: every
    parameter and buffer of `net` present, nothing unknown, except the keys named in `ignore` (keys the
    authors' own loader leaves aside too: say which in the caller). Returns `net` in eval
    mode. `official` is the catalogue name (core.io.weights) the errors point to."""
    ignore = set(ignore)
    f = official_weights.entry(official)
    if not spec:
        raise MissingWeightsError(
            f"{f.model} needs its weights: set {config_key}=official:{official} after `semloc weights get={official}` "
            f"(the authors' {f.file}, from {f.origin}; licence {f.licence}), or {config_key}=/path/to/{f.file}")
    path = official_weights.resolve(spec, config_key)
    try:
        state = unwrap(torch.load(Path(path), map_location="cpu", weights_only=True))
    except Exception as exc:  # not a torch file, or the wrong one
        raise SemlocError(f"{config_key}: {path} is not a {f.model} checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(state, dict):
        raise SemlocError(f"{config_key}: {path} is not a {f.model} checkpoint (it holds a {type(state).__name__}, "
                          "not a state dict)")
    state = {k: v for k, v in state.items() if k not in ignore}
    try:
        result = net.load_state_dict(state, strict=False)
    except RuntimeError as exc:      # a tensor of another shape: another model of the family
        raise SemlocError(f"{config_key}: {path} does not fit {f.model} ({str(exc).splitlines()[1].strip()}): "
                          f"is it {f.file}?") from None
    missing = [k for k in result.missing_keys if k not in ignore]
    if missing or result.unexpected_keys:
        raise SemlocError(f"{config_key}: {path} does not fit {f.model} (missing {missing[:5]}, unexpected "
                          f"{result.unexpected_keys[:5]}): is it {f.file}?")
    return net.eval()


def rgb_tensor(image: Image, device: torch.device) -> torch.Tensor:
    """(1, 3, H, W) float32 RGB in [0, 1], the input kornia's DISK, ALIKED and XFeat take."""
    px = np.ascontiguousarray(image.pixels.transpose(2, 0, 1), np.float32) / 255.0
    return torch.from_numpy(px)[None].to(device)
