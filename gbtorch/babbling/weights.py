"""Direction and efficiency weights of goal babbling (thesis 5.7-5.9, 6.4-6.6).

w_dir = 1/2 (1 + cos angle(x*_t - x*_{t-1}, x_t - x_{t-1})), w_eff = ||x_t - x_{t-1}|| / ||q_t - q_{t-1}||,
w = w_dir * w_eff. [SPEC choice] zero motion in q or x gives w = 0 (never NaN/inf); a zero-length
intended direction gives w_dir = 1. Non-finite inputs also give w = 0.
"""
from __future__ import annotations

import torch


def direction_weight(dx_star: torch.Tensor, dx: torch.Tensor) -> torch.Tensor:
    """(6.4) on (B, n) differences -> (B,); 1 where the intended step has zero length."""
    ns = dx_star.norm(dim=-1)
    nx = dx.norm(dim=-1)
    cos = (dx_star * dx).sum(-1) / (ns * nx).clamp_min(torch.finfo(dx.dtype).tiny)
    w = 0.5 * (1 + cos.clamp(-1, 1))
    return torch.where(ns > 0, w, torch.ones_like(w))


def efficiency_weight(dx: torch.Tensor, dq: torch.Tensor) -> torch.Tensor:
    """(6.5) ||dx|| / ||dq|| -> (B,); 0 where either motion is zero or not finite."""
    nx = dx.norm(dim=-1)
    nq = dq.norm(dim=-1)
    w = nx / nq.clamp_min(torch.finfo(dq.dtype).tiny)
    ok = (nq > 0) & (nx > 0) & torch.isfinite(w)
    return torch.where(ok, w, torch.zeros_like(w))


def goal_babbling_weight(dx_star: torch.Tensor, dx: torch.Tensor, dq: torch.Tensor, goal_directed=None) -> torch.Tensor:
    """(6.6) w = w_dir w_eff; where `goal_directed` is False (homeward movement) w = w_eff.

    Computed in one pass as w = 1/2 (||dx|| + <dx*, dx>/||dx*||) / ||dq|| (the product of 6.4 and 6.5
    written out), which is the loop's hot path; equal to direction_weight * efficiency_weight.
    """
    norm = torch.linalg.vector_norm                         # the C++ op directly (Tensor.norm adds Python layers)
    ns = norm(dx_star, dim=-1)
    nx = norm(dx, dim=-1)
    nq = norm(dq, dim=-1)
    along = torch.linalg.vecdot(dx_star, dx) / ns           # nx cos(angle); NaN where ns = 0, not used there
    use_dir = ns > 0 if goal_directed is None else (ns > 0) & goal_directed
    w = torch.where(use_dir, nx + along, nx + nx) / (nq + nq)
    # clamp: rounding can put cos below -1; nan_to_num: zero or non-finite motion (x/0, 0/0, NaN) gives 0
    return w.clamp_min_(0.0).nan_to_num_(0.0, 0.0, 0.0)
