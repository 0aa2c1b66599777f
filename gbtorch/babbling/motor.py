"""Motor babbling baseline (thesis Sec. 2.4, Fig. 2.6): random actions, then plain regression.

Actions are drawn uniformly in [low, high]^m (default ±π, the joint space of Sec. 2.1), executed,
and the same inverse model is fitted to the (x, q) pairs with the unweighted action error (2.15).
For a learner linear in its parameters (`exact_fit`, e.g. Polynomial) the fit is exact least squares over the
whole budget (accumulated in chunks), i.e.
the best any amount of such data can give this learner; other modules take SGD steps of rate lr on
chunks of the data. Returns D^X (5.14) on the goals.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from ..plants.base import Plant
from ..rng import TrialRNG
from .epochs import _dtype, _trials, mean_deviation


def motor_babbling(plant: Plant, learner: nn.Module, goals: torch.Tensor, samples: int, *, low=-math.pi,
                   high=math.pi, chunk: int = 4096, lr: float = 0.2, ridge: float = 1e-6, seed: int = 0,
                   trial_ids=None) -> dict:
    """Fit `learner` on `samples` random (x, q) pairs per trial; returns {"DX": (B,), "samples": samples}."""
    B, dtype, m = _trials(learner), _dtype(learner), plant.action_dim
    rng = TrialRNG(seed, list(range(B)) if trial_ids is None else list(trial_ids), dtype=dtype)
    low = torch.as_tensor(low, dtype=dtype).expand(m)
    high = torch.as_tensor(high, dtype=dtype).expand(m)
    A = c = None
    done, step = 0, 0
    while done < samples:
        k = min(chunk, samples - done)
        u = rng.uniform("motor_q", step, (chunk, m))[:, :k]
        q, x = plant.step(low + (high - low) * u)
        w = torch.ones(B, k, dtype=dtype)
        if learner.exact_fit:
            An, cn = learner.normal_equations(x, q, w)
            An, cn = An.double(), cn.double()
            A, c = (An, cn) if A is None else (A + An, c + cn)
        else:
            learner.gradient_step(x, q, w / (2 * k), lr)
        done += k
        step += 1
    if A is not None:
        learner.solve_normal_equations(A, c, ridge=ridge)
    return {"DX": mean_deviation(plant, learner, goals), "samples": samples}
