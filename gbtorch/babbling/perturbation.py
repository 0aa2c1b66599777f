"""The exploratory perturbation E_t(x*) = A_t x* + b_t as a normalised random walk (thesis 6.8-6.11).

Entries start i.i.d. N(0, sigma^2) (6.9) and step e <- sqrt(sigma^2/(sigma^2+sigma_d^2)) (e + N(0, sigma_d^2))
(6.10, 6.11), so their stationary variance stays sigma^2. A and b may have separate amplitudes
(Sec. 7.2, Table 7.2). Randomness comes from a TrialRNG, so the walk of trial b never depends on B.
"""
from __future__ import annotations

import math

import torch

from ..rng import TrialRNG


class LinearPerturbation:
    """State A (B, m, n), b (B, m); `step(t)` advances the walk with the draws of sample t."""

    def __init__(self, rng: TrialRNG, m: int, n: int, sigma_a: float, sigma_delta_a: float,
                 sigma_b: float | None = None, sigma_delta_b: float | None = None):
        self.rng, self.m, self.n = rng, int(m), int(n)
        sigma_b = sigma_a if sigma_b is None else sigma_b
        sigma_delta_b = sigma_delta_a if sigma_delta_b is None else sigma_delta_b
        dt = rng.dtype
        # per-entry amplitudes of [A | b], (m, n+1)
        sig = torch.tensor([sigma_a] * n + [sigma_b], dtype=dt).expand(m, n + 1)
        sigd = torch.tensor([sigma_delta_a] * n + [sigma_delta_b], dtype=dt).expand(m, n + 1)
        self.sigma = sig.to(rng.device).contiguous()
        self.sigma_delta = sigd.to(rng.device).contiguous()
        norm = [math.sqrt(s * s / (s * s + d * d)) if s > 0 else 0.0
                for s, d in ((sigma_a, sigma_delta_a), (sigma_b, sigma_delta_b))]
        self.norm = torch.tensor([norm[0]] * n + [norm[1]], dtype=dt, device=rng.device).expand(m, n + 1).contiguous()
        self.ab = rng.once_normal("perturbation/init", (m, n + 1)) * self.sigma      # (6.9)

    @property
    def A(self) -> torch.Tensor:
        return self.ab[..., : self.n]

    @property
    def b(self) -> torch.Tensor:
        return self.ab[..., self.n]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """E_t(x) for x (B, n) -> (B, m)."""
        return (self.ab[..., : self.n] @ x.unsqueeze(-1)).squeeze(-1) + self.ab[..., self.n]

    def step(self, t: int) -> None:
        """(6.10, 6.11) with the normals of sample t."""
        delta = self.rng.normal("perturbation/walk", t, (self.m, self.n + 1)) * self.sigma_delta
        self.ab = self.norm * (self.ab + delta)

    def state_dict(self) -> dict:
        return {"ab": self.ab.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.ab = state["ab"].to(self.ab)


def planar_sigma(m: int, sigma_x: float = 0.05 * math.sqrt(3)) -> float:
    """(6.14) sigma such that sigma * sqrt((m+1)/2) = sigma_x (0.05 sqrt 3, the 5-DOF value)."""
    return sigma_x / math.sqrt((m + 1) / 2)
