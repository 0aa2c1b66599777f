"""Learner: an inverse model g as an nn.Module with B independent parameter sets.

forward maps goals (B, ..., n) to actions (B, ..., m); parameter tensors carry the trial
dimension first, so trial b's output depends only on trial b's parameters. The online step is one
gradient step of the weighted action error E_w^Q = w ||q - g(x)||^2 (thesis 6.2.3); `grow` is the
one hook through which a learner may change its structure before learning from a sample.
Any nn.Module with this shape contract can be used; `weighted_sgd_step` trains it by autograd.
"""
from __future__ import annotations

import torch
from torch import nn


def weighted_action_error(g: nn.Module, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Sum over trials and samples of w ||q - g(x)||^2; x (B, ..., n), q (B, ..., m), w (B, ...)."""
    err = q - g(x)
    return (w * (err * err).sum(-1)).sum()


def weighted_sgd_step(g: nn.Module, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
    """One plain gradient step with rate lr on each trial's weighted action error.

    Trials own disjoint parameter slices, so the gradient of the summed error is each trial's own
    gradient. lr is a float or a (B,) tensor.
    """
    params = [p for p in g.parameters() if p.requires_grad]
    with torch.enable_grad():
        loss = weighted_action_error(g, x, q, w)
        grads = torch.autograd.grad(loss, params, allow_unused=True)
    with torch.no_grad():
        for p, gr in zip(params, grads):
            if gr is None:
                continue
            if torch.is_tensor(lr) and lr.dim() > 0:
                p.sub_(lr.reshape(-1, *([1] * (p.dim() - 1))) * gr)
            else:
                p.sub_(lr * gr)


class Learner(nn.Module):
    """Base class for the shipped learners: trials, input/output dims, and the two verbs."""

    def __init__(self, trials: int, in_dim: int, out_dim: int):
        super().__init__()
        self.trials = int(trials)
        self.in_dim = int(in_dim)
        self.out_dim = int(out_dim)

    def grow(self, x: torch.Tensor) -> None:
        """Structural hook called with each training input (B, n) before `update`; default: nothing."""

    def update(self, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
        """One online gradient step on w ||q - g(x)||^2 for one sample per trial."""
        weighted_sgd_step(self, x, q, w, lr)

    def config(self) -> dict:
        """Constructor arguments, so a checkpoint can rebuild this learner."""
        return {"trials": self.trials, "in_dim": self.in_dim, "out_dim": self.out_dim}


def learner_step(g: nn.Module, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
    """The loop's online step for any module: grow hook if present, then update or plain SGD."""
    grow = getattr(g, "grow", None)
    if grow is not None:
        grow(x)
    update = getattr(g, "update", None)
    if update is not None:
        update(x, q, w, lr)
    else:
        weighted_sgd_step(g, x, q, w, lr)
