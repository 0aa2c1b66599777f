"""Multilayer perceptron inverse model: an Ensemble of B torch.nn.Sequential networks (see ensemble.py).

g(x) = q_home + MLP((x - x_home) / input_scale) per trial, hidden layers `hidden` with `activation`, the
output layer starting at zero (g = q_home before learning). Online it learns by Adam on a bounded replay
of recent weighted samples (Ensemble.learn); the epoch and motor loops use its gradient_step. Trial b's
initial weights come from a seed of its own, so they do not depend on B.

kernel = "manual" (issue 29) runs the same model by batched matrix products (mlp_step.py): the online step
without autograd and vmap, Adam by its multi-tensor (foreach) kernel; the numbers agree with "autograd" (the constructor's
default, what old checkpoints ran) to rounding, not bit for bit.
"""
from __future__ import annotations

import torch
from torch import nn

from . import mlp_step
from .ensemble import Ensemble

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "sigmoid": nn.Sigmoid, "softplus": nn.Softplus}
KERNELS = ("autograd", "manual")


def sequential(in_dim: int, out_dim: int, hidden=(64, 64), activation: str = "tanh") -> nn.Sequential:
    """Linear, activation, ..., Linear: the single-trial network an MLP learner replicates."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation {activation!r} unknown; choose one of {sorted(ACTIVATIONS)}")
    sizes = [in_dim, *hidden]
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), ACTIVATIONS[activation]()]
    return nn.Sequential(*layers, nn.Linear(sizes[-1], out_dim))


class MLP(Ensemble):
    """B independent tanh (or relu, ...) networks with hidden widths `hidden`."""

    def __init__(self, trials: int, in_dim: int, out_dim: int, hidden=(64, 64), activation: str = "tanh",
                 home=None, x_home=None, input_scale: float = 0.25, lr: float = 3e-3, lr_decay: float | None = 5000.0,
                 replay: int = 2000, batch: int = 64, seed: int = 0, steps: int = 1, output_scale: float = 1.0,
                 weight_decay: float = 0.0, late_batch: int | None = None, late_after: int = 0,
                 average: float | None = None, average_after: int = 0, weighted_replay: bool = False, late_every: int = 1,
                 kernel: str = "autograd",
                 dtype=torch.float32):
        hidden = tuple(int(h) for h in hidden)
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation {activation!r} unknown; choose one of {sorted(ACTIVATIONS)}")
        if kernel not in KERNELS:
            raise ValueError(f"kernel {kernel!r} unknown; choose one of {', '.join(KERNELS)}")
        self.hidden, self.activation, self.kernel = hidden, activation, kernel

        def net(n, m):
            return sequential(n, m, hidden, activation)

        super().__init__(net, trials, in_dim, out_dim, home=home, x_home=x_home, input_scale=input_scale, lr=lr,
                         lr_decay=lr_decay, replay=replay, batch=batch, seed=seed, steps=steps,
                         output_scale=output_scale, weight_decay=weight_decay, late_batch=late_batch,
                         late_after=late_after, average=average, average_after=average_after,
                         weighted_replay=weighted_replay, late_every=late_every, dtype=dtype)

    @property
    def ADAM_OPTIONS(self) -> dict:    # noqa: N802
        return {"foreach": True} if self.kernel == "manual" else {}   # the fused Adam depends on B (SIMD tails)

    def _layers(self, params):
        """The stacked (weights, biases) of the Linear layers, first to last."""
        ws = [params[k] for k in self._names if k.endswith("weight")]
        return ws, [params[k] for k in self._names if k.endswith("bias")]

    def _net(self, xs):
        if self.kernel != "manual":
            return super()._net(xs)
        y, _ = mlp_step.forward(*self._layers(self._stacked()[0]), self.activation, xs)
        return self.output_scale * y if self.output_scale != 1.0 else y

    def _step(self, X, Q, W, batch: int) -> None:
        if self.kernel != "manual":
            return super()._step(X, Q, W, batch)
        params = self._raw()[0]
        ws, bs = self._layers(params)
        with torch.no_grad():
            y, hs = mlp_step.forward(ws, bs, self.activation, (X - self.x_home) / self.input_scale)
            s = self.output_scale
            err = Q - self.home - (s * y if s != 1.0 else y)
            dy = err.mul_((-2.0 * s / batch) * W.unsqueeze(-1))     # d/dy of sum w ||err||^2 / batch
            gw, gb = mlp_step.grads(ws, hs, self.activation, dy)
            by_name = dict(zip([k for k in self._names if k.endswith("weight")], gw))
            by_name.update(zip([k for k in self._names if k.endswith("bias")], gb))
            for k, p in params.items():
                p.grad = by_name[k]
            self._opt.step()
            for p in params.values():
                p.grad = None
