"""The MLP's hand-written step (kernel = "manual", issue 29): forward and backward of the stacked
Linear-activation-...-Linear networks of B trials by batched matrix products, no autograd, no vmap.

ws[l] (B, out, in) and bs[l] (B, out) are layer l's stacked weights and biases; xs (B, N, n) the scaled
inputs. `forward` keeps each hidden layer's activations h_l, from which every activation's derivative
is computed (tanh' = 1 - h^2, relu' = [h > 0], sigmoid' = h (1 - h), softplus' = 1 - e^-h, 1 above torch's threshold 20), and
`grads` returns d loss / d (ws, bs) for d loss / d y = dy (B, N, m), layer by layer (tests hold it to
autograd). Each trial's numbers come from its own slices of the batched products.
"""
from __future__ import annotations

import torch

ACT = {"tanh": torch.tanh, "relu": torch.relu, "sigmoid": torch.sigmoid, "softplus": torch.nn.functional.softplus}


def derivative(activation: str, h: torch.Tensor) -> torch.Tensor:
    if activation == "tanh":
        return 1.0 - h * h
    if activation == "relu":
        return (h > 0).to(h.dtype)
    if activation == "sigmoid":
        return h * (1.0 - h)
    # softplus: sigmoid(z) = 1 - exp(-softplus(z)); torch's softplus is the identity above 20 (threshold)
    return torch.where(h > 20.0, 1.0, -torch.expm1(-h))


def forward(ws, bs, activation: str, xs: torch.Tensor):
    """(y (B, N, m), [xs, h_1, ..., h_L]): the networks' outputs and the inputs of every layer."""
    act, hs, h = ACT[activation], [xs], xs
    for w, b in zip(ws[:-1], bs[:-1]):
        h = act(torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2)))
        hs.append(h)
    return torch.baddbmm(bs[-1].unsqueeze(1), h, ws[-1].transpose(1, 2)), hs


def grads(ws, hs, activation: str, dy: torch.Tensor):
    """(d ws, d bs) for output gradient dy, from forward's layer inputs hs."""
    gw, gb, d = [None] * len(ws), [None] * len(ws), dy
    for layer in range(len(ws) - 1, -1, -1):
        gw[layer] = torch.bmm(d.transpose(1, 2), hs[layer])
        gb[layer] = d.sum(1)
        if layer:
            d = torch.bmm(d, ws[layer]) * derivative(activation, hs[layer])
    return gw, gb
