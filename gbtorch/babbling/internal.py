"""Internal goal coordinates for the BHA (thesis Sec. 7.2): psi(x) = (sgn(x_3)·||x||, ∠(x, u_1), ∠(x, u_2)).

The first component is the (signed) distance from the robot's base, the other two are the angles to the
first and second axis. The BHA target set is convex in psi, so linear goal paths stay inside it.
`InternalCoordinates` wraps a learner that lives in psi: it takes *cartesian* goals (so D^X, reach and
feedback code evaluate it unchanged), and exposes `inner` (the psi-space learner) and `internal` (the map)
so that the online loop explores, weights and learns in psi (Algorithm 3).
"""
from __future__ import annotations

import torch
from torch import nn

from ..learners.base import weighted_sgd_step


def psi(x: torch.Tensor) -> torch.Tensor:
    """(..., 3) cartesian -> (..., 3) internal coordinates. Angles via atan2 (accurate near 0 and pi)."""
    x1, x2, x3 = x.unbind(-1)
    r = x.norm(dim=-1)
    sign = torch.where(x3 < 0, -torch.ones_like(x3), torch.ones_like(x3))  # sgn with sgn(0) = +1
    a1 = torch.atan2(torch.sqrt(x2 * x2 + x3 * x3), x1)
    a2 = torch.atan2(torch.sqrt(x1 * x1 + x3 * x3), x2)
    return torch.stack([sign * r, a1, a2], -1)


def psi_inverse(p: torch.Tensor) -> torch.Tensor:
    """Inverse of psi where it exists: x_1 = r cos a_1, x_2 = r cos a_2, x_3 = sgn(p_1) sqrt(r² − x_1² − x_2²)."""
    s, a1, a2 = p.unbind(-1)
    r = s.abs()
    x1, x2 = r * torch.cos(a1), r * torch.cos(a2)
    x3 = torch.sqrt((r * r - x1 * x1 - x2 * x2).clamp_min(0.0))
    return torch.stack([x1, x2, torch.where(s < 0, -x3, x3)], -1)


TRANSFORMS = {"psi": psi}


class InternalCoordinates(nn.Module):
    """A learner g(psi(x)) seen from cartesian space. `inner` must take psi inputs (e.g. an LLM built with
    x_home = psi(x_home)); forward/grow/update map x -> psi first. The online loop uses `inner` directly."""

    def __init__(self, inner: nn.Module, transform: str = "psi"):
        super().__init__()
        if transform not in TRANSFORMS:
            raise ValueError(f"unknown internal coordinates {transform!r}; known: {', '.join(TRANSFORMS)}")
        self.inner = inner
        self.transform = transform
        self.trials = inner.trials
        self.in_dim, self.out_dim = getattr(inner, "in_dim", 3), getattr(inner, "out_dim", None)

    def internal(self, x: torch.Tensor) -> torch.Tensor:
        return TRANSFORMS[self.transform](x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.inner(self.internal(x))

    def grow(self, x: torch.Tensor) -> None:
        grow = getattr(self.inner, "grow", None)
        if grow is not None:
            grow(self.internal(x))

    def update(self, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
        p = self.internal(x)
        if getattr(self.inner, "update", None) is not None:
            self.inner.update(p, q, w, lr)
        else:  # a plain module: one weighted SGD step (grow was already called by the loop)
            weighted_sgd_step(self.inner, p, q, w, lr)

    def config(self) -> dict:
        inner = self.inner
        return {"transform": self.transform,
                "inner_class": f"{type(inner).__module__}.{type(inner).__qualname__}",
                "inner": inner.config() if hasattr(inner, "config") else {}}
