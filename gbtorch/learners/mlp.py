"""Small multilayer perceptron inverse model: B independent networks as stacked weight tensors (bmm).

Output starts exactly at q_home: the last layer's weights are zero and its bias is q_home, so
g ≡ q_home before learning (Sec. 5.2: learning starts around the home posture) while the hidden
layers are random. The first gradient step moves only the last layer; the hidden layers follow from
the second step on. Trial b's initial weights come from a generator seeded by (seed, b), so they do
not depend on B.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from ..rng import trial_generator
from .base import Learner

ACTIVATIONS = {"tanh": torch.tanh, "relu": torch.relu, "sigmoid": torch.sigmoid, "softplus": nn.functional.softplus}


class MLP(Learner):
    """g(x) = W_L ᵀ act(... act(W_1ᵀ x + b_1) ...) + b_L, per trial; hidden=(H, ...) layer widths."""

    def __init__(self, trials: int, in_dim: int, out_dim: int, hidden=(32,), activation: str = "tanh",
                 home=None, seed: int = 0, dtype=torch.float32):
        super().__init__(trials, in_dim, out_dim)
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation {activation!r} unknown; choose one of {sorted(ACTIVATIONS)}")
        self.hidden = tuple(int(h) for h in hidden)
        self.activation = activation
        self.seed = int(seed)
        self._home = None if home is None else torch.as_tensor(home).tolist()
        sizes = [in_dim, *self.hidden]
        weights, biases = [], []
        gens = [trial_generator(seed, b, "mlp") for b in range(trials)]
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(fan_in)  # torch.nn.Linear's default uniform range
            w = torch.stack([(2 * torch.rand(fan_in, fan_out, generator=g) - 1) * bound for g in gens])
            b = torch.stack([(2 * torch.rand(1, fan_out, generator=g) - 1) * bound for g in gens])
            weights.append(nn.Parameter(w.to(dtype)))
            biases.append(nn.Parameter(b.to(dtype)))
        last_b = torch.zeros(trials, 1, out_dim, dtype=dtype)
        if home is not None:
            last_b[:, 0, :] = torch.as_tensor(home, dtype=dtype).expand(trials, out_dim)
        weights.append(nn.Parameter(torch.zeros(trials, sizes[-1], out_dim, dtype=dtype)))
        biases.append(nn.Parameter(last_b))
        self.weights = nn.ParameterList(weights)
        self.biases = nn.ParameterList(biases)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, ..., n) -> (B, ..., m)."""
        B, lead = x.shape[0], x.shape[:-1]
        h = x.reshape(B, -1, self.in_dim)
        act = ACTIVATIONS[self.activation]
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = act(h)
        return h.reshape(*lead, self.out_dim)

    def config(self) -> dict:
        return {**super().config(), "hidden": list(self.hidden), "activation": self.activation,
                "home": self._home, "seed": self.seed}
