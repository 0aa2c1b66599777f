"""Linear plant x = M q (thesis eq. 4.1): the domain of the chapter 4 analysis."""
from __future__ import annotations

import torch

from .base import Plant


class LinearPlant(Plant):
    """x = M q with M (n, m) shared by all trials or (B, n, m) one per trial; no joint limits."""

    def __init__(self, M, home=None, dtype=None):
        M = torch.as_tensor(M)
        dtype = dtype or (M.dtype if M.is_floating_point() else torch.float32)
        M = M.to(dtype)
        if M.dim() not in (2, 3):
            raise ValueError(f"M must have shape (n, m) or (B, n, m), got {tuple(M.shape)}")
        n, m = M.shape[-2:]
        super().__init__(m, n, torch.zeros(m) if home is None else home, dtype=dtype)
        self.register_buffer("M", M)

    @property
    def per_trial(self) -> bool:
        return self.M.dim() == 3

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """q (..., m) -> x (..., n); with per-trial M, q is (B, ..., m)."""
        if not self.per_trial:
            return q @ self.M.transpose(-1, -2)
        B = q.shape[0]
        return torch.bmm(q.reshape(B, -1, self.action_dim), self.M.transpose(1, 2)).reshape(*q.shape[:-1], self.outcome_dim)

    def describe(self) -> dict:
        return {"type": "LinearPlant", "M": self.M.tolist(), "home": self.home.tolist()}
