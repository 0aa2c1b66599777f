"""Locally linear map (thesis Sec. 6.2.3) with B independent parameter sets and prototype insertion.

g(x) = sum_k b_k(x) (W_k (x - p_k)/d + o_k) / sum_k b_k(x),  b_k(x) = exp(-||(x - p_k)/d||^2).
Starts with one unit at p_1 = f(q_home), W_1 = 0, o_1 = q_home. A training input at distance >= d
from every prototype becomes a new prototype with o = g(x) and W = d J(x), which leaves g(x) and its
Jacobian J(x) unchanged (the 1/d input scaling is why W carries the factor d).

Two online rules (`rule`), both one gradient step of a weighted action error with rate eta:
"local" (default) fits every local model to the sample with its responsibility as weight,
E = w sum_k a_k ||q - g_k(x)||^2, so o_k += 2 eta w a_k (q - g_k(x)) and W_k += 2 eta w a_k (q - g_k(x)) z_k^T
— the classic locally linear learning of [Ritter 1991] that Sec. 6.2.3 builds on. "gradient" is the
gradient of E_w^Q = w ||q - g(x)||^2 on the blended output, o_k += 2 eta w a_k (q - g(x)).
Measured on planar arms (20-30 trials, benchmarks/bootstrap.py --rule): "local" meets the thesis-level
targets at eta = 0.1 (m = 5: median D^X 0.028 m after 100 movements; m = 50: S50 77, S90 390) and at
eta = 0.5 (m = 5: S50 44); "gradient" couples the units through the blended error and overshoots at
high rates (m = 5, eta = 0.5: S50 65), though it is fine at eta = 0.1 (m = 50: S50 104, S90 377).
The price of "local" is precision: it fits each unit to its own neighbourhood and blends them, which
leaves a bias where neighbouring units disagree. Measured: planar 20 DOF flattens at ~4.5 mm (the
gradient rule reached ~1.3 mm by 10^4 movements); UR5 after 3000 movements 0.66 cm vs 0.17 cm. Use
rule="gradient" where final accuracy matters more than bootstrapping speed at high rates.

Storage: W (B, m, n, K), o (B, m, K), prototypes (B, K, n); a = normalised responsibilities. Units K are
the innermost axis everywhere, so every elementwise op runs long inner loops. Unused
slots hold a prototype at FAR (1e8 away), so their responsibility is exactly 0 without a mask. Every
sum over units runs over the innermost, contiguous axes as an elementwise product and a reduction, so
trial b's numbers are the same bits whatever B is (batched matmuls pick B-dependent kernels). Capacity
K grows by doubling when a trial needs a new unit; `max_units` is a hard cap that raises when hit.
"""
from __future__ import annotations

import torch
from torch import nn

from .base import Learner

FAR = 1e8  # position of unused prototype slots: exp(-(FAR/d)^2) == 0, and 0 * W = 0 exactly


class LocallyLinearMap(Learner):
    """LLM inverse model: goals (B, ..., n) -> actions (B, ..., m)."""

    def __init__(self, trials: int, in_dim: int, out_dim: int, home, x_home, radius: float = 0.1,
                 capacity: int = 64, max_units: int = 100_000, rule: str = "local", dtype=torch.float32):
        super().__init__(trials, in_dim, out_dim)
        if rule not in ("local", "gradient"):
            raise ValueError(f"LLM rule must be 'local' or 'gradient', got {rule!r}")
        if radius <= 0:
            raise ValueError(f"LLM radius must be > 0, got {radius}")
        self.rule = rule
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
        self.register_buffer("prototypes", torch.full((B, K, in_dim), FAR, dtype=dtype))
        self.W = nn.Parameter(torch.zeros(B, out_dim, in_dim, K, dtype=dtype))
        self.o = nn.Parameter(torch.zeros(B, out_dim, K, dtype=dtype))
        with torch.no_grad():
            self.prototypes[:, 0] = x_home
            self.o[:, :, 0] = home

    @property
    def capacity(self) -> int:
        return self.prototypes.shape[1]

    # -- evaluation -----------------------------------------------------------------------------
    def _activations(self, x: torch.Tensor):
        """x (B, N, n) -> scaled offsets z (B, N, K, n) and normalised responsibilities a (B, N, K)."""
        z = (x.unsqueeze(2) - self.prototypes.unsqueeze(1)) / self.radius
        return z, torch.softmax(-(z * z).sum(-1), dim=-1)

    def _predict(self, z: torch.Tensor, a: torch.Tensor, W=None, o=None) -> torch.Tensor:
        """sum_k a_k (W_k z_k + o_k); z (B, N, K, n), a (B, N, K) -> (B, N, m)."""
        W = self.W if W is None else W
        o = self.o if o is None else o
        B, N, K, n = z.shape
        az = (a.unsqueeze(-1) * z).transpose(2, 3).reshape(B, N, 1, n * K)
        lin = (az * W.reshape(B, 1, self.out_dim, n * K)).sum(-1)
        return lin + (a.unsqueeze(2) * o.unsqueeze(1)).sum(-1)

    def _local(self, z: torch.Tensor, W=None, o=None) -> torch.Tensor:
        """Local model outputs g_k = W_k z_k + o_k for z (B, K, n) -> (B, m, K), summed coordinate by
        coordinate (n is small; a reduction over a tiny innermost axis is slow)."""
        W = self.W if W is None else W
        h = self.o if o is None else o
        for i in range(self.in_dim):
            h = torch.addcmul(h, W[:, :, i], z[:, None, :, i])
        return h

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        xf = x.reshape(shape[0], -1, shape[-1])
        z, a = self._activations(xf)
        return self._predict(z, a).reshape(*shape[:-1], self.out_dim)

    def jacobian(self, x: torch.Tensor, rows=None) -> torch.Tensor:
        """dg/dx at x (B, n) as (B, m, n), analytically (only for trials `rows` if given, x then (len(rows), n)):
        J = sum_k a_k W_k / d - (2/d) sum_k a_k h_k (z_k - zbar)^T with h_k = W_k z_k + o_k."""
        W, o, P = (self.W, self.o, self.prototypes) if rows is None else (self.W[rows], self.o[rows], self.prototypes[rows])
        z = (x.unsqueeze(1) - P) / self.radius                              # (B, K, n)
        a = torch.softmax(-(z * z).sum(-1), dim=-1)                        # (B, K)
        h = self._local(z, W, o)                                           # (B, m, K)
        zk = z.transpose(1, 2).contiguous()                                # (B, n, K)
        zbar = (a.unsqueeze(1) * zk).sum(-1, keepdim=True)                 # (B, n, 1)
        u = a.unsqueeze(1) * (zk - zbar)                                   # (B, n, K)
        jac = (a[:, None, None, :] * W).sum(-1) / self.radius               # W is (B, m, n, K)
        return jac - (2 / self.radius) * (h.unsqueeze(2) * u.unsqueeze(1)).sum(-1)

    # -- learning -------------------------------------------------------------------------------
    def _grow_capacity(self, need: int) -> None:
        if need > self.max_units:
            raise RuntimeError(f"LLM: a trial needs {need} units, above max_units={self.max_units}; "
                               "raise max_units or the radius")
        K = self.capacity
        pad = min(max(need, 2 * K), self.max_units) - K
        B, m, n = self.trials, self.out_dim, self.in_dim
        with torch.no_grad():
            self.prototypes = torch.cat((self.prototypes, self.prototypes.new_full((B, pad, n), FAR)), 1)
            self.W = nn.Parameter(torch.cat((self.W, self.W.new_zeros(B, m, n, pad)), 3))
            self.o = nn.Parameter(torch.cat((self.o, self.o.new_zeros(B, m, pad)), 2))

    def needs_unit(self, x: torch.Tensor) -> torch.Tensor:
        """(B,) True where x (B, n) is at distance >= d from every prototype of that trial."""
        return self._needs_unit(self._activations(x.unsqueeze(1))[0])

    @staticmethod
    def _needs_unit(z: torch.Tensor) -> torch.Tensor:
        return (z * z).sum(-1).amin((1, 2)) >= 1.0                         # ||(x - p_k)/d|| >= 1 for all k

    @torch.no_grad()
    def grow(self, x: torch.Tensor) -> None:
        """Insert a unit at x for every trial whose x is d or farther from all its prototypes."""
        z, a = self._activations(x.unsqueeze(1))
        new = self._needs_unit(z)
        if not bool(new.any()):
            self._seen = (x, z, a)      # update() on the same x reuses these activations
            return
        self._seen = None
        idx = new.nonzero().squeeze(1)
        g = self._predict(z[idx], a[idx], self.W[idx], self.o[idx])[:, 0]
        jac = self.jacobian(x[idx], idx)
        slot = self.count[idx]
        if int(slot.max()) + 1 > self.capacity:
            self._grow_capacity(int(slot.max()) + 1)
        self.prototypes[idx, slot] = x[idx]
        self.o[idx, :, slot] = g
        self.W[idx, :, :, slot] = self.radius * jac
        self.count[idx] += 1

    @torch.no_grad()
    def update(self, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
        """One online step on the sample (x, q) with weight w (B,), see the module doc for the two rules.
        local:    dE/do_k = -2 w a_k e_k, dE/dW_k = -2 w a_k e_k z_k^T,  e_k = q - g_k(x)
        gradient: dE/do_k = -2 w a_k e,   dE/dW_k = -2 w a_k e z_k^T,  e = q - g(x)"""
        seen = getattr(self, "_seen", None)
        z, a = seen[1:] if seen is not None and seen[0] is x else self._activations(x.unsqueeze(1))
        self._seen = None
        rate = lr.reshape(-1, 1) if torch.is_tensor(lr) else lr
        if self.rule == "local":
            e = q.unsqueeze(-1) - self._local(z[:, 0])                      # (B, m, K)
        else:
            e = (q - self._predict(z, a)[:, 0]).unsqueeze(-1)                # (B, m, 1)
        sa = (2 * rate * w.unsqueeze(-1)) * a[:, 0]                          # (B, K)
        step = sa.unsqueeze(1) * e                                           # (B, m, K)
        self.o.add_(step)
        for i in range(self.in_dim):                                         # W_k += step_k z_k^T, by coordinate
            self.W[:, :, i].addcmul_(step, z[:, 0, None, :, i])

    def learn(self, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
        """The online step (Learner contract): insert a unit where x is new, then the rule's update."""
        self.grow(x)
        self.update(x, q, w, lr)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        """Grow to the stored unit capacity first, so a state (also nested in a wrapper) always fits."""
        stored = state_dict.get(prefix + "prototypes")
        if stored is not None and stored.shape[1] > self.capacity:
            self._grow_capacity(stored.shape[1])
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
