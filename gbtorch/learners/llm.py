"""Locally linear map (thesis Sec. 6.2.3) with B independent parameter sets and prototype insertion.

g(x) = sum_k b_k(x) (W_k (x - p_k)/d + o_k) / sum_k b_k(x),  b_k(x) = exp(-||(x - p_k)/d||^2).
Starts with one unit at p_1 = f(q_home), W_1 = 0, o_1 = q_home. A training input at distance >= d
from every prototype becomes a new prototype with o = g(x) and W = d J(x), which leaves g(x) and its
Jacobian J(x) unchanged (the 1/d input scaling is why W carries the factor d).

Online rules (`rule`), each a gradient step of a weighted action error with rate eta:
"local" (the constructor's default) fits every local model to the sample with its responsibility as weight,
E = w sum_k a_k ||q - g_k(x)||^2, so o_k += 2 eta w a_k (q - g_k(x)) and W_k += 2 eta w a_k (q - g_k(x)) z_k^T
— the classic locally linear learning of [Ritter 1991] that Sec. 6.2.3 builds on. "gradient" is the
gradient of E_w^Q = w ||q - g(x)||^2 on the blended output, o_k += 2 eta w a_k (q - g(x)).
"local" bootstraps fastest at high rates; its price is precision (each unit fits its own neighbourhood
and the blend keeps a bias where neighbours disagree); "gradient" is precise but slow to bootstrap.
"annealed" and "blend" (llm_experienced.py) move each unit from the local to the gradient error as it gains
experience, with a decaying per-unit rate; "blend" (the run default of every preset, gbtorch/spec/learners.py)
boosts young units only at rates above 0.1. Their measured numbers are in README.md (learners table) and
benchmarks/llm_rules.py.

Storage: W (B, m, n, K), o (B, m, K), prototypes (B, K, n); a = normalised responsibilities. Units K are
the innermost axis everywhere, so every elementwise op runs long inner loops, and offsets z are computed as
(B, N, n, K). Unused slots hold a prototype at FAR, so their responsibility is exactly 0 without a mask.
Sums over units are elementwise products and reductions over the contiguous axis, so trial b's bits do not
depend on B (batched matmuls pick B-dependent kernels). Capacity K doubles when a trial needs a unit;
`max_units` is a hard cap.

Speed (issue 13): the one-point path (`forward` on (B, n), `grow`, `update`) uses cached derived tensors and a
reused scratch tensor; every unit is updated on every sample (top-k would change the reference-held numbers).
`kernel="fused"` (issue 28; the run default with numba, gbtorch.spec.learners; the constructor's default "eager"
keeps old checkpoints as they were) runs `learn` and no-grad CPU `forward` through the numba kernels of
llm_fused.py: the same formulas in one pass over each trial's parameters per sample (and Algorithm 2's whole
sample through babbling/fused.py).
"""
from __future__ import annotations

import warnings

import torch
from torch import nn

from . import llm_fused
from .base import Learner
from .llm_experienced import EXPERIENCED, update_annealed, update_blend

FAR = 1e8  # position of unused prototype slots: exp(-(FAR/d)^2) == 0, and 0 * W = 0 exactly


class LocallyLinearMap(Learner):
    """LLM inverse model: goals (B, ..., n) -> actions (B, ..., m)."""

    CHUNK = 1 << 13     # eager forward at N points: at most CHUNK m K-values per trial at once (32 KiB in float32)

    def __init__(self, trials: int, in_dim: int, out_dim: int, home, x_home, radius: float = 0.1,
                 capacity: int = 64, max_units: int = 100_000, rule: str = "local", kernel: str = "eager",
                 dtype=torch.float32):
        super().__init__(trials, in_dim, out_dim)
        if rule not in (*self._ERRORS, *EXPERIENCED):
            raise ValueError(f"LLM rule must be 'local', 'gradient', 'annealed' or 'blend', got {rule!r}")
        if kernel not in ("eager", "fused"):
            raise ValueError(f"LLM kernel must be 'eager' or 'fused', got {kernel!r}")
        if kernel == "fused" and not llm_fused.AVAILABLE:
            warnings.warn("LLM kernel 'fused' needs numba (pip install 'gbtorch[fast]'); running the eager kernel",
                          stacklevel=3)
        self.kernel = kernel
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
        self._cache = {}
        self.register_buffer("_zero", torch.zeros((), dtype=dtype), persistent=False)
        self.register_buffer("home", home.clone())
        self.register_buffer("x_home", x_home.clone())
        self.register_buffer("count", torch.ones(B, dtype=torch.long))
        self.register_buffer("prototypes", torch.full((B, K, in_dim), FAR, dtype=dtype))
        self.W = nn.Parameter(torch.zeros(B, out_dim, in_dim, K, dtype=dtype))
        self.o = nn.Parameter(torch.zeros(B, out_dim, K, dtype=dtype))
        if rule in EXPERIENCED:  # c_k: each unit's accumulated responsibility (its experience, in samples)
            self.register_buffer("resp", torch.zeros(B, K, dtype=dtype))
        with torch.no_grad():
            self.prototypes[:, 0] = x_home
            self.o[:, :, 0] = home

    @property
    def capacity(self) -> int:
        return self.prototypes.shape[1]

    # -- evaluation -----------------------------------------------------------------------------
    # Layout of the hot path: scaled offsets z are (B, N, n, K), coordinates before units, so every op runs
    # over long contiguous rows of K and the sum over n is an outer reduction (a sum over a tiny innermost
    # n is slow). One point per trial (the loop's case) keeps N = 1 and broadcasts against (B, m, K) without
    # extra views. Derived tensors (prototypes as (B, 1, n, K), W's coordinate slices W[:, :, i]) are cached
    # and rebuilt when a prototype is written (tensor version counter), W or o is replaced, or the module moves.
    def _apply(self, fn, *args, **kwargs):
        self._cache = {}
        return super()._apply(fn, *args, **kwargs)

    def _derived(self):
        """(prototypes (B, 1, n, K), [W[:, :, i] (B, m, K)], o), cached until a prototype changes or W, o are
        replaced. The W slices are views, shared only in no-grad mode (autograd forbids reusing no-grad views
        of a tensor it tracks)."""
        P, W, o = self._buffers["prototypes"], self._parameters["W"], self._parameters["o"]
        c = self._cache.get("derived")
        if c is None or c[0] is not P or c[1] != P._version or c[2] is not W or c[3] is not o:
            c = (P, P._version, W, o, P.transpose(1, 2).unsqueeze(1).contiguous(), W.unbind(2))
            self._cache["derived"] = c
        return c[4], (W.unbind(2) if torch.is_grad_enabled() else c[5]), o

    def _offsets(self, x: torch.Tensor, P: torch.Tensor):
        """x (B, N, n), P (B, 1, n, K) -> z = (x - p_k)/d (B, N, n, K) and -||z_k||^2 (B, N, K)."""
        z = (x.unsqueeze(-1) - P) / self.radius
        return z, torch.addcmul(self._zero, z, z, value=-1.0).sum(2)       # -(z*z) exactly, summed over n

    def _scratch(self, like: torch.Tensor) -> torch.Tensor | None:
        """A reused (B, m, K) work tensor for the one-point path in no-grad mode (None under autograd).
        Fresh tensors of this size (0.5 MB at B = 100, m = 20, K = 64) cost more in allocation and page
        faults than the arithmetic that fills them, five times per sample."""
        if torch.is_grad_enabled():
            return None
        c = self._cache.get("scratch")
        if c is None or c[0] is not like:                     # like: o, the same tensor until it is replaced
            c = self._cache["scratch"] = (like, torch.empty_like(like))
        return c[1]

    def _point_outputs(self, zs, Ws, o: torch.Tensor, out=None) -> torch.Tensor:
        """Local models g_k = W_k z_k + o_k at one point per trial: zs = z.unbind(2), n tensors (B, 1, K)
        -> (B, m, K), written into `out` if given."""
        h = torch.addcmul(o, Ws[0], zs[0]) if out is None else torch.addcmul(o, Ws[0], zs[0], out=out)
        for i in range(1, self.in_dim):
            h.addcmul_(Ws[i], zs[i])
        return h

    def _outputs(self, z: torch.Tensor, Ws, o: torch.Tensor) -> torch.Tensor:
        """Local models at N points per trial: z (B, N, n, K) -> (B, N, m, K), one addcmul per coordinate."""
        h = torch.addcmul(o.unsqueeze(1), Ws[0].unsqueeze(1), z[:, :, None, 0])
        for i in range(1, self.in_dim):
            h.addcmul_(Ws[i].unsqueeze(1), z[:, :, None, i])
        return h

    @staticmethod
    def _blend(h: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """g = sum_k a_k g_k: h (..., m, K), a (..., 1, K) -> (..., m), a sum over the innermost unit axis."""
        return (h * a).sum(-1)

    def _activations(self, x: torch.Tensor):
        """x (B, N, n) -> scaled offsets z (B, N, K, n) and normalised responsibilities a (B, N, K)."""
        z, neg_sq = self._offsets(x, self._derived()[0])
        return z.transpose(2, 3), torch.softmax(neg_sq, dim=-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.kernel == "fused" and llm_fused.usable(self, x):
            return llm_fused.forward_points(self, x)
        P, Ws, o = self._derived()
        if x.dim() == 2:                                                    # one point per trial
            z, neg_sq = self._offsets(x.unsqueeze(1), P)
            a = torch.softmax(neg_sq, dim=-1)
            out = self._scratch(o)
            if out is None:
                return self._blend(self._point_outputs(z.unbind(2), Ws, o), a)
            return self._point_outputs(z.unbind(2), Ws, o, out).mul_(a).sum(-1)     # _blend in place
        shape, gs = x.shape, []
        for xc in x.reshape(shape[0], -1, shape[-1]).split(max(1, self.CHUNK // (self.out_dim * self.capacity)), 1):
            z, neg_sq = self._offsets(xc, P)                                # (B, N, m, K) a chunk of points at a time
            gs.append(self._blend(self._outputs(z, Ws, o), torch.softmax(neg_sq, dim=-1).unsqueeze(2)))
        return torch.cat(gs, 1).reshape(*shape[:-1], self.out_dim)

    def jacobian(self, x: torch.Tensor, rows=None) -> torch.Tensor:
        """dg/dx at x (B, n) as (B, m, n), analytically (only for trials `rows` if given, x then (len(rows), n)):
        J = sum_k a_k W_k / d - (2/d) sum_k a_k h_k (z_k - zbar)^T with h_k = W_k z_k + o_k."""
        P, _, _ = self._derived()
        W, o = (self.W, self.o) if rows is None else (self.W[rows], self.o[rows])
        z, neg_sq = self._offsets(x.unsqueeze(1), P if rows is None else P[rows])
        a = torch.softmax(neg_sq, dim=-1)                                  # (B, 1, K)
        h = self._point_outputs(z.unbind(2), W.unbind(2), o)               # (B, m, K)
        zk = z[:, 0]                                                       # (B, n, K)
        zbar = (a * zk).sum(-1, keepdim=True)                              # (B, n, 1)
        u = a * (zk - zbar)                                                # (B, n, K)
        jac = (a.unsqueeze(1) * W).sum(-1) / self.radius                    # W is (B, m, n, K)
        return jac - (2 / self.radius) * (h.unsqueeze(2) * u.unsqueeze(1)).sum(-1)

    def __getstate__(self):
        """Copies and pickles drop the derived caches (they would point into the original's tensors)."""
        state = super().__getstate__() if hasattr(super(), "__getstate__") else self.__dict__.copy()
        return {**state, "_cache": {}}

    # -- learning -------------------------------------------------------------------------------
    def _grow_capacity(self, need: int) -> None:
        if need > self.max_units:
            raise RuntimeError(f"LLM: a trial needs {need} units, above max_units={self.max_units}; "
                               "raise max_units or the radius")
        K = self.capacity
        pad = min(max(need, 2 * K), self.max_units) - K
        self._cache.clear()            # views of the old tensors (llm_fused) would keep them alive through the copy
        B, m, n = self.trials, self.out_dim, self.in_dim
        with torch.no_grad():
            self.prototypes = torch.cat((self.prototypes, self.prototypes.new_full((B, pad, n), FAR)), 1)
            self.W = nn.Parameter(torch.cat((self.W, self.W.new_zeros(B, m, n, pad)), 3))
            self.o = nn.Parameter(torch.cat((self.o, self.o.new_zeros(B, m, pad)), 2))
            if self.rule in EXPERIENCED:
                self.resp = torch.cat((self.resp, self.resp.new_zeros(B, pad)), 1)

    def needs_unit(self, x: torch.Tensor) -> torch.Tensor:
        """(B,) True where x (B, n) is at distance >= d from every prototype of that trial."""
        return self._needs_unit(self._offsets(x.unsqueeze(1), self._derived()[0])[1])

    @staticmethod
    def _needs_unit(neg_sq: torch.Tensor) -> torch.Tensor:
        return neg_sq.amax((1, 2)) <= -1.0                                 # ||(x - p_k)/d|| >= 1 for all k

    def _point_activations(self, x: torch.Tensor):
        """x (B, n) -> (z (B, 1, n, K), -||z||^2 (B, 1, K)); reused from grow() when update() gets the same x."""
        seen = self._cache.pop("seen", None)
        if seen is not None and seen[0] is x:
            return seen[1], seen[2]
        return self._offsets(x.unsqueeze(1), self._derived()[0])

    def grow(self, x: torch.Tensor) -> None:
        """Insert a unit at x for every trial whose x is d or farther from all its prototypes."""
        if torch.is_grad_enabled():
            with torch.no_grad():
                return self.grow(x)
        z, neg_sq = self._point_activations(x)
        nearest = neg_sq.amax((1, 2))                                       # -min_k ||z_k||^2 per trial
        if float(nearest.min()) > -1.0:                                     # every trial has a unit within d
            self._cache["seen"] = (x, z, neg_sq)                            # update() on the same x reuses these
            return
        self._insert(x, (nearest <= -1.0).nonzero().squeeze(1), z, neg_sq)

    def _insert(self, x: torch.Tensor, idx: torch.Tensor, z: torch.Tensor, neg_sq: torch.Tensor) -> None:
        """New units at x for trials idx: p = x, o = g(x), W = d J(x) (value and Jacobian unchanged)."""
        W, o = self.W[idx], self.o[idx]
        g = self._blend(self._point_outputs(z[idx].unbind(2), W.unbind(2), o), torch.softmax(neg_sq[idx], dim=-1))
        jac = self.jacobian(x[idx], idx)
        slot = self.count[idx]
        if int(slot.max()) + 1 > self.capacity:
            self._grow_capacity(int(slot.max()) + 1)
        self.prototypes[idx, slot] = x[idx]
        self.o[idx, :, slot] = g
        self.W[idx, :, :, slot] = self.radius * jac
        self.count[idx] += 1

    def update(self, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
        """One online step on the sample (x, q) with weight w (B,): o_k += s_k e_k, W_k += s_k e_k z_k^T with
        s_k = 2 eta w a_k and the rule's error e_k (see the module doc and `_ERRORS`)."""
        if torch.is_grad_enabled():
            with torch.no_grad():
                return self.update(x, q, w, lr)
        if self.rule in EXPERIENCED:
            return (update_annealed if self.rule == "annealed" else update_blend)(self, x, q, w, lr)
        z, neg_sq = self._point_activations(x)                               # (B, 1, n, K), (B, 1, K)
        a = torch.softmax(neg_sq, dim=-1)
        _, Ws, o = self._derived()
        zs = z.unbind(2)                                                     # n tensors (B, 1, K)
        rate = lr.reshape(-1, 1, 1) if torch.is_tensor(lr) else lr
        sa = (2 * rate * w.reshape(-1, 1, 1)) * a                           # (B, 1, K)
        e = self._ERRORS[self.rule](self, zs, a, q, Ws, o)                   # (B, m, K) or (B, m, 1)
        step = torch.mul(sa, e, out=e) if e.shape == o.shape else sa * e      # (B, m, K)
        o.add_(step)
        for Wi, zi in zip(Ws, zs):                                           # W_k += step_k z_k^T, by coordinate
            Wi.addcmul_(step, zi)

    def _error_local(self, zs, a, q, Ws, o) -> torch.Tensor:
        """"local": e_k = q - g_k(x), each unit's own error, (B, m, K) (in the scratch tensor)."""
        h = self._point_outputs(zs, Ws, o, self._scratch(o))
        return torch.sub(q.unsqueeze(-1), h, out=h)

    def _error_gradient(self, zs, a, q, Ws, o) -> torch.Tensor:
        """"gradient": e = q - g(x), the blended output's error for every unit, (B, m, 1)."""
        out = self._scratch(o)
        h = self._point_outputs(zs, Ws, o, out)
        return (q - (self._blend(h, a) if out is None else h.mul_(a).sum(-1))).unsqueeze(-1)

    # rule -> error e_k of the step o_k += 2 eta w a_k e_k, W_k += 2 eta w a_k e_k z_k^T; zs = z.unbind(2) and
    # a at x ((B, 1, K) each), W slices and o as _derived gives them. A new rule is one more entry.
    _ERRORS = {"local": _error_local, "gradient": _error_gradient}

    def learn(self, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
        """The online step (Learner contract): insert a unit where x is new, then the rule's update."""
        if self.kernel == "fused" and llm_fused.usable(self, x):
            return llm_fused.learn_step(self, x, q, w, lr)
        self.grow(x)
        self.update(x, q, w, lr)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        """Grow to the stored unit capacity first, so a state (also nested in a wrapper) always fits."""
        stored = state_dict.get(prefix + "prototypes")
        if stored is not None and stored.shape[1] > self.capacity:
            self._grow_capacity(stored.shape[1])
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
