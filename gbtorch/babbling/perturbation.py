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
        self._views = None

    @property
    def A(self) -> torch.Tensor:
        return self.ab[..., : self.n]

    @property
    def b(self) -> torch.Tensor:
        return self.ab[..., self.n]

    def _slices(self) -> list:
        """[A[..., i] for each input coordinate i] + [b], (B, m) views into ab (updated in place by step)."""
        ab = self.ab
        if self._views is None or self._views[0] is not ab:
            self._views = (ab, list(ab.unbind(-1)))
        return self._views[1]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """E_t(x) = A x + b (6.8) for x (B, n) -> (B, m), one addcmul per coordinate (elementwise, so trial b's
        numbers do not depend on B)."""
        s = self._slices()
        e = torch.addcmul(s[self.n], s[0], x[:, 0:1])
        for i in range(1, self.n):
            e.addcmul_(s[i], x[:, i:i + 1])
        return e

    def step(self, t: int) -> None:
        """(6.10, 6.11) with the normals of sample t, in place: e <- norm (e + sigma_delta N(0, 1)), two ops."""
        block, off = self.rng.chunk("perturbation/walk", "normal", t, (self.m, self.n + 1))
        self.ab.addcmul_(block[:, off], self.sigma_delta).mul_(self.norm)

    def state_dict(self) -> dict:
        return {"ab": self.ab.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.ab = state["ab"].to(self.ab, copy=True)     # a copy: step() writes ab in place


def planar_sigma(m: int, sigma_x: float = 0.05 * math.sqrt(3)) -> float:
    """(6.14) sigma such that sigma * sqrt((m+1)/2) = sigma_x (0.05 sqrt 3, the 5-DOF value)."""
    return sigma_x / math.sqrt((m + 1) / 2)
