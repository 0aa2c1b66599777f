"""Locally linear map (thesis Sec. 6.2.3) with B independent parameter sets and prototype insertion.

g(x) = sum_k b_k(x) (W_k (x - p_k)/d + o_k) / sum_k b_k(x),  b_k(x) = exp(-||(x - p_k)/d||^2).
Starts with one unit at p_1 = f(q_home), W_1 = 0, o_1 = q_home. A training input at distance >= d
from every prototype becomes a new prototype with o = g(x) and W = d J(x), which leaves g(x) and its
Jacobian J(x) unchanged (the 1/d input scaling is why W carries the factor d).
Storage: W is kept transposed, Wt (B, K, n, m), so z @ Wt is a plain batched matmul. Capacity K grows
by doubling when a trial needs a new unit; `max_units` is a hard cap that raises when hit.
"""
from __future__ import annotations

import torch
from torch import nn

from .base import Learner


class LocallyLinearMap(Learner):
    """LLM inverse model: goals (B, ..., n) -> actions (B, ..., m)."""

    def __init__(self, trials: int, in_dim: int, out_dim: int, home, x_home, radius: float = 0.1,
                 capacity: int = 64, max_units: int = 100_000, dtype=torch.float32):
        super().__init__(trials, in_dim, out_dim)
        self.radius = float(radius)
        self.max_units = int(max_units)
        home = torch.as_tensor(home, dtype=dtype).reshape(-1)
        x_home = torch.as_tensor(x_home, dtype=dtype).reshape(-1)
        if home.numel() != out_dim or x_home.numel() != in_dim:
            raise ValueError(f"LLM: home has {home.numel()} values (want {out_dim}), x_home {x_home.numel()} (want {in_dim})")
        B, K = self.trials, max(1, int(capacity))
        self.register_buffer("home", home.clone())
        self.register_buffer("x_home", x_home.clone())
        self.register_buffer("count", torch.ones(B, dtype=torch.long))
        self.register_buffer("prototypes", torch.zeros(B, K, in_dim, dtype=dtype))
        self.W = nn.Parameter(torch.zeros(B, K, in_dim, out_dim, dtype=dtype))   # transposed W_k, scaled input
        self.o = nn.Parameter(torch.zeros(B, K, out_dim, dtype=dtype))
        with torch.no_grad():
            self.prototypes[:, 0] = x_home
            self.o[:, 0] = home

    @property
    def capacity(self) -> int:
        return self.prototypes.shape[1]

    def config(self) -> dict:
        return {**super().config(), "home": self.home.tolist(), "x_home": self.x_home.tolist(),
                "radius": self.radius, "capacity": self.capacity, "max_units": self.max_units}

    # -- evaluation -----------------------------------------------------------------------------
    def _activations(self, x: torch.Tensor):
        """x (B, N, n) -> scaled offsets z (B, N, K, n) and normalised responsibilities a (B, N, K)."""
        z = (x.unsqueeze(2) - self.prototypes.unsqueeze(1)) / self.radius
        logits = -(z * z).sum(-1)
        K = self.capacity
        if int(self.count.min()) < K:  # mask unused slots
            unused = torch.arange(K, device=x.device) >= self.count[:, None]
            logits = logits.masked_fill(unused[:, None, :], float("-inf"))
        return z, torch.softmax(logits, dim=-1)

    def _predict(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """sum_k a_k (z_k Wt_k + o_k) as two batched matmuls; z (B, N, K, n), a (B, N, K) -> (B, N, m)."""
        B, N, K, n = z.shape
        az = (a.unsqueeze(-1) * z).reshape(B, N, K * n)
        return torch.bmm(az, self.W.reshape(B, K * n, -1)) + torch.bmm(a, self.o)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        xf = x.reshape(shape[0], -1, shape[-1])
        z, a = self._activations(xf)
        return self._predict(z, a).reshape(*shape[:-1], self.out_dim)

    def jacobian(self, x: torch.Tensor) -> torch.Tensor:
        """dg/dx at x (B, n) as (B, m, n), analytically:
        J = sum_k a_k W_k / d - (2/d) sum_k a_k h_k (z_k - zbar)^T with h_k = W_k z_k + o_k."""
        z, a = self._activations(x.unsqueeze(1))
        z, a = z[:, 0], a[:, 0]                                            # (B, K, n), (B, K)
        h = (z.unsqueeze(-2) @ self.W).squeeze(-2) + self.o               # (B, K, m)
        zbar = (a.unsqueeze(-1) * z).sum(1, keepdim=True)
        jt = (a[..., None, None] * self.W).sum(1) / self.radius           # (B, n, m)
        jt = jt - (2 / self.radius) * ((a.unsqueeze(-1) * (z - zbar)).transpose(1, 2) @ h)
        return jt.transpose(1, 2)

    # -- learning -------------------------------------------------------------------------------
    def _grow_capacity(self, need: int) -> None:
        if need > self.max_units:
            raise RuntimeError(f"LLM: a trial needs {need} units, above max_units={self.max_units}; "
                               "raise max_units or the radius")
        K = self.capacity
        new = min(max(need, 2 * K), self.max_units)
        pad = new - K
        with torch.no_grad():
            self.prototypes = torch.cat((self.prototypes, self.prototypes.new_zeros(self.trials, pad, self.in_dim)), 1)
            self.W = nn.Parameter(torch.cat((self.W, self.W.new_zeros(self.trials, pad, self.in_dim, self.out_dim)), 1))
            self.o = nn.Parameter(torch.cat((self.o, self.o.new_zeros(self.trials, pad, self.out_dim)), 1))

    def needs_unit(self, x: torch.Tensor) -> torch.Tensor:
        """(B,) True where x (B, n) is at distance >= d from every prototype of that trial."""
        d2 = ((x.unsqueeze(1) - self.prototypes) ** 2).sum(-1)
        K = self.capacity
        unused = torch.arange(K, device=x.device) >= self.count[:, None]
        return d2.masked_fill(unused, float("inf")).min(1).values >= self.radius ** 2

    @torch.no_grad()
    def grow(self, x: torch.Tensor) -> None:
        """Insert a unit at x for every trial whose x is d or farther from all its prototypes."""
        new = self.needs_unit(x)
        if not bool(new.any()):
            return
        idx = new.nonzero().squeeze(1)
        g = self.forward(x.unsqueeze(1))[:, 0]
        jac = self.jacobian(x)
        slot = self.count[idx]
        if int(slot.max()) + 1 > self.capacity:
            self._grow_capacity(int(slot.max()) + 1)
        self.prototypes[idx, slot] = x[idx]
        self.o[idx, slot] = g[idx]
        self.W[idx, slot] = self.radius * jac[idx].transpose(1, 2)
        self.count[idx] += 1

    @torch.no_grad()
    def update(self, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
        """One gradient step on w ||q - g(x)||^2 (thesis 6.2.3), analytic: dE/do_k = -2 w a_k e,
        dE/dW_k = -2 w a_k e z_k^T with e = q - g(x)."""
        z, a = self._activations(x.unsqueeze(1))
        e = q - self._predict(z, a)[:, 0]                                   # (B, m)
        s = 2 * lr * w if not torch.is_tensor(lr) else 2 * lr.reshape(-1) * w
        sa = s.unsqueeze(-1) * a[:, 0]                                      # (B, K)
        self.o.add_(sa.unsqueeze(-1) * e.unsqueeze(1))
        self.W.add_((sa.unsqueeze(-1) * z[:, 0]).unsqueeze(-1) * e[:, None, None, :])

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        K = state_dict["prototypes"].shape[1]
        if K > self.capacity:
            self._grow_capacity(K)
        return super().load_state_dict(state_dict, strict=strict, assign=assign)
