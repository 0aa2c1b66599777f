"""Checkpoints: learner state, the config that built everything, loop state and counters in one file.

Written atomically (temp file + rename) so an interrupted write never leaves a broken checkpoint.
The loop's random numbers are counter-based (gbtorch.rng), so the sample count is the RNG state.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

from . import __version__

FORMAT_VERSION = 1


def save_checkpoint(path, loop, config: dict, extra: dict | None = None) -> None:
    """Write learner + loop state + config to `path` atomically."""
    learner = loop.learner
    state = {
        "format_version": FORMAT_VERSION,
        "gbtorch_version": __version__,
        "config": config,
        "plant": loop.plant.describe(),
        "learner_class": f"{type(learner).__module__}.{type(learner).__qualname__}",
        "learner_config": learner.config() if hasattr(learner, "config") else {},
        "learner_state": learner.state_dict(),
        "loop_state": loop.state_dict(),
        "samples": loop.t,
        "movements": loop.movements,
        **(extra or {}),
    }
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        torch.save(state, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def load_checkpoint(path) -> dict:
    """Read a checkpoint written by save_checkpoint."""
    return torch.load(path, map_location="cpu", weights_only=False)
