"""Plant: the robot as the babbling loop sees it — the only door to the world.

forward(q) is the ideal, differentiable outcome; execute(q_cmd) is what the actuators do with a
command (clamp to limits, project onto a range); step(q_cmd) -> (q, x) is one real sample (executed
action and observed outcome, possibly noisy, possibly advancing a wrapper's clock).
All tensors carry leading batch dims: q (..., m) -> x (..., n).
"""
from __future__ import annotations

import math

import torch
from torch import nn


class Plant(nn.Module):
    """Base class. Subclasses set action_dim, outcome_dim, and the buffers home, lower, upper."""

    action_dim: int
    outcome_dim: int
    homogeneous = False  # whether x(γ q) = γ x(q) when the whole geometry scales by γ (the BHA; used by Growth)

    def __init__(self, action_dim: int, outcome_dim: int, home, lower=None, upper=None, dtype=torch.float32):
        super().__init__()
        self.action_dim = int(action_dim)
        self.outcome_dim = int(outcome_dim)
        home = torch.as_tensor(home, dtype=dtype).reshape(-1)
        if home.numel() != self.action_dim:
            raise ValueError(f"home posture has {home.numel()} values, the plant has {self.action_dim} actions")
        inf = torch.full((self.action_dim,), math.inf, dtype=dtype)
        lower = -inf if lower is None else torch.as_tensor(lower, dtype=dtype).reshape(-1)
        upper = inf if upper is None else torch.as_tensor(upper, dtype=dtype).reshape(-1)
        if lower.numel() != self.action_dim or upper.numel() != self.action_dim:
            raise ValueError("joint limits must have one value per action")
        self.register_buffer("home", home)
        self.register_buffer("lower", lower)
        self.register_buffer("upper", upper)

    @property
    def unwrapped(self) -> Plant:
        """The base plant inside any wrappers (Gymnasium's Env.unwrapped): the plant itself here."""
        return self

    @property
    def has_limits(self) -> bool:
        """Whether any limit is finite; computed once (limits are fixed when the plant is built), so the hot
        path does not pay for it. Wrappers that change limits over time override execute instead."""
        if getattr(self, "_has_limits", None) is None:
            self._has_limits = bool(torch.isfinite(self.lower).any() or torch.isfinite(self.upper).any())
        return self._has_limits

    def forward(self, q: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def execute(self, q_cmd: torch.Tensor) -> torch.Tensor:
        """The action actually performed for a command: clamped to the joint limits."""
        if not self.has_limits:
            return q_cmd
        return torch.clamp(q_cmd, self.lower, self.upper)      # = max(min(q, upper), lower) as lower < upper

    def step(self, q_cmd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One sample: (executed action, observed outcome)."""
        q = self.execute(q_cmd)
        return q, self.forward(q)

    def home_outcome(self) -> torch.Tensor:
        """x_home = f(q_home), shape (n,)."""
        with torch.no_grad():
            return self.forward(self.home[None])[0]

    def describe(self) -> dict:
        """A JSON-able description that rebuilds this plant (used by checkpoints)."""
        return {"type": type(self).__name__}


class PlantStopped(Exception):
    """The plant asks the run to stop (a robot server that stopped answering, or its own safety stop): raised
    from step() before the sample changes any state, so training ends as on SIGTERM (checkpoint, exit 130)
    and --resume repeats the sample."""
