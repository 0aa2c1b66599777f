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
"annealed" and "blend" (`_update_annealed`, `_update_blend`) move each unit from the local to the gradient error as it gains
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
        if rule not in (*self._ERRORS, *self.EXPERIENCED):
            raise ValueError(f"LLM rule must be 'local', 'gradient', 'annealed' or 'blend', got {rule!r}")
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
        if rule in self.EXPERIENCED:  # c_k: each unit's accumulated responsibility (its experience, in samples)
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
        P, Ws, o = self._derived()
        if x.dim() == 2:                                                    # one point per trial
            z, neg_sq = self._offsets(x.unsqueeze(1), P)
            a = torch.softmax(neg_sq, dim=-1)
            out = self._scratch(o)
            if out is None:
                return self._blend(self._point_outputs(z.unbind(2), Ws, o), a)
            return self._point_outputs(z.unbind(2), Ws, o, out).mul_(a).sum(-1)     # _blend in place
        shape = x.shape
        z, neg_sq = self._offsets(x.reshape(shape[0], -1, shape[-1]), P)
        g = self._blend(self._outputs(z, Ws, o), torch.softmax(neg_sq, dim=-1).unsqueeze(2))
        return g.reshape(*shape[:-1], self.out_dim)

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
        B, m, n = self.trials, self.out_dim, self.in_dim
        with torch.no_grad():
            self.prototypes = torch.cat((self.prototypes, self.prototypes.new_full((B, pad, n), FAR)), 1)
            self.W = nn.Parameter(torch.cat((self.W, self.W.new_zeros(B, m, n, pad)), 3))
            self.o = nn.Parameter(torch.cat((self.o, self.o.new_zeros(B, m, pad)), 2))
            if self.rule in self.EXPERIENCED:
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
        if self.rule == "annealed":
            return self._update_annealed(x, q, w, lr)
        if self.rule == "blend":
            return self._update_blend(x, q, w, lr)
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

    # "annealed" and "blend" (benchmarks/llm_rules.py, issue 11): with c_k the unit's accumulated responsibility,
    # beta_k = c_k / (c_k + ANNEAL) moves its error from the local to the blended one, the step uses
    # r_k = a_k / (a_max + (1 - a_max) s_k) (a young unit learns as if it were the nearest while s_k < 1), and
    # rate_k = eta max(1 / (1 + c_k / FAST), min(1, LATE / eta) / sqrt(1 + c_k / DECAY)):
    #   e_k = q - [(1 - beta_k) g_k(x) + beta_k g(x)],  o_k += 2 rate_k w r_k e_k,  W_k += 2 rate_k w r_k e_k z_k^T.
    # Per unit that is (r_k / a_k) rate_k times the gradient of (1 - beta_k) E_local + beta_k E_w^Q; an
    # experienced unit takes plain SGD steps on E_w^Q (6.2.3) with a rate falling as 1/sqrt(c_k).
    # "annealed": s_k = c_k / (c_k + FADE), the young-unit boost at every rate. "blend": the boost only belongs
    # to the fast transient of high rates, s_k = 1 - (1 - c_k / (c_k + FADE)) clamp(eta / LATE - 1, 0, 1): none
    # for eta <= LATE (on the BHA at eta = 0.05 the boost cost 0.44 -> 0.84 cm after 45000 samples), annealed's
    # for eta >= 2 LATE.
    ANNEAL, FADE, FAST, LATE, DECAY = 50.0, 1000.0, 20.0, 0.1, 1000.0
    EXPERIENCED = ("annealed", "blend")         # the rules that keep c_k (`resp`)

    def _experienced_error(self, x: torch.Tensor, q: torch.Tensor):
        """The shared part of "annealed" and "blend": z slices, a, c_k and e_k = q - [(1 - beta_k) g_k + beta_k g]."""
        z, neg_sq = self._point_activations(x)                               # (B, 1, n, K), (B, 1, K)
        a = torch.softmax(neg_sq, dim=-1)                                    # (B, 1, K)
        _, Ws, o = self._derived()
        zs = z.unbind(2)
        c = self.resp.unsqueeze(1)                                           # (B, 1, K)
        gk = self._point_outputs(zs, Ws, o)                                  # g_k(x), (B, m, K)
        g = self._blend(gk, a).unsqueeze(-1)                                 # g(x), (B, m, 1)
        beta = c / (c + self.ANNEAL)
        return zs, a, c, q.unsqueeze(-1) - (gk + beta * (g - gk)), Ws, o

    def _apply_step(self, step: torch.Tensor, zs, a: torch.Tensor, Ws, o: torch.Tensor) -> None:
        o.add_(step)
        for Wi, zi in zip(Ws, zs):                                           # W_k += step_k z_k^T, by coordinate
            Wi.addcmul_(step, zi)
        self.resp.add_(a[:, 0])

    def _update_annealed(self, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
        zs, a, c, e, Ws, o = self._experienced_error(x, q)
        amax = a.amax(-1, keepdim=True)
        r = a / (amax + (1 - amax) * (c / (c + self.FADE)))
        eta = lr.reshape(-1, 1, 1) if torch.is_tensor(lr) else torch.tensor(float(lr), dtype=a.dtype)
        late = torch.clamp(self.LATE / eta, max=1.0) * torch.rsqrt(1.0 + c / self.DECAY)
        rate = eta * torch.maximum(1.0 / (1.0 + c / self.FAST), late)
        self._apply_step((2 * rate * w.reshape(-1, 1, 1) * r) * e, zs, a, Ws, o)          # (B, m, K)

    def _update_blend(self, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
        """ "blend", written as r_k = a_k / (1 - (1 - a_max) young_k) with young_k = (1 - c_k / (c_k + FADE))
        clamp(eta / LATE - 1, 0, 1), so that with a float eta <= LATE (every preset) r = a, and rate_k =
        eta / sqrt(1 + c_k / DECAY) (the transient 1 / (1 + c_k / FAST) is below it for c_k >= 0): about half the
        ops of the general form."""
        zs, a, c, e, Ws, o = self._experienced_error(x, q)
        if torch.is_tensor(lr):
            eta = lr.reshape(-1, 1, 1)
            boost, late = torch.clamp(eta / self.LATE - 1, 0.0, 1.0), torch.clamp(self.LATE / eta, max=1.0)
        else:
            eta = float(lr)
            boost, late = min(1.0, max(0.0, eta / self.LATE - 1)), min(1.0, self.LATE / eta)
        r = a
        if torch.is_tensor(boost) or boost > 0:
            r = a / (1 - (1 - a.amax(-1, keepdim=True)) * ((1 - c / (c + self.FADE)) * boost))
        rate = torch.rsqrt(c / self.DECAY + 1.0)
        if torch.is_tensor(late) or late < 1:
            rate = torch.maximum(1.0 / (1.0 + c / self.FAST), late * rate)
        self._apply_step(((2 * eta) * w.reshape(-1, 1, 1) * r * rate) * e, zs, a, Ws, o)

    # rule -> error e_k of the step o_k += 2 eta w a_k e_k, W_k += 2 eta w a_k e_k z_k^T; zs = z.unbind(2) and
    # a at x ((B, 1, K) each), W slices and o as _derived gives them. A new rule is one more entry.
    _ERRORS = {"local": _error_local, "gradient": _error_gradient}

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
