"""The LLM's online step and forward as numba kernels that touch each parameter once per sample (issue 28).

Same algorithm as LocallyLinearMap's eager path (llm.py, thesis Sec. 6.2.3), trial by trial and unit by unit:
z_k = (x - p_k)/d, a = softmax(-||z_k||^2), g_k = W_k z_k + o_k, g = sum_k a_k g_k. `learn` inserts a unit
where x is d or farther from every prototype (p = x, o = g(x), W = d J(x) with
J = sum_k a_k W_k / d - (2/d) sum_k a_k g_k (z_k - zbar)^T), then one step of the rule on (x, q, w):
o_k += step_k, W_k += step_k z_k^T with step_k = 2 eta w a_k (q - g_k) ("local"), 2 eta w a_k (q - g)
("gradient"), or "annealed"/"blend"'s per-unit rate and experience blend (llm.py's comment), resp c_k += a_k.
Each trial's W and o are read once (g_jk for every row and unit into an (m, K) scratch, and the blends g_j)
and written once (the step, row by row, while the trial's parameters are still in L1). Only the trial's
count[b] used units are visited (unused slots hold exact zeros in eager, so skipping them changes nothing).

The trial loop is serial; the sums over units (`_sum`, `_dot`) are vectorised, in an order that this
machine's build and the trial's unit count fix, not B, so trial b's bits do not depend on B and a resumed
run repeats itself bit for bit. Arithmetic stays in the tensors' dtype (constants come in as a typed array):
float64 matches the NumPy reference to rounding (tests/test_reference.py), float32 the eager path to a measured
1e-5 relative, not bit for bit (tests/test_llm_fused.py). numba is the extra `[fast]`; without it `AVAILABLE`
is False and llm.py stays on its eager path.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch.autograd.graph import increment_version

from .llm_experienced import ANNEAL, DECAY, FADE, FAST, LATE

try:
    from numba import njit
    AVAILABLE = True
except ImportError:                                    # pragma: no cover - the eager path is the fallback
    AVAILABLE = False

    def njit(*args, **kwargs):
        return (lambda f: f) if not args or not callable(args[0]) else args[0]

RULES = {"local": 0, "gradient": 1, "annealed": 2, "blend": 3}


def run_default() -> str:
    """The run defaults' LLM kernel: "fused" where numba is installed, else "eager"."""
    return "fused" if AVAILABLE else "eager"


def constants(d: float, dtype) -> np.ndarray:
    """[d, 0, 1, 2, ANNEAL, FADE, FAST, LATE, DECAY] in `dtype`, so no float64 literal widens float32 math."""
    return np.array([d, 0.0, 1.0, 2.0, ANNEAL, FADE, FAST, LATE, DECAY], dtype=dtype)


@njit(cache=True, inline="always")
def _activations(x, Pb, Kb, cst, z, s):
    """z[i, k] = (x_i - p_ki)/d and s[k] = -||z_k||^2 for the Kb used units; returns max_k s_k."""
    d = cst[0]
    for k in range(Kb):
        s[k] = cst[1]
    for i in range(x.shape[0]):                                    # coordinates outside: long loops over units
        xi, zi = x[i], z[i]
        for k in range(Kb):
            v = (xi - Pb[k, i]) / d
            zi[k] = v
            s[k] += -(v * v)
    smax = s[0]
    for k in range(1, Kb):
        smax = max(smax, s[k])
    return smax


@njit(cache=True, inline="always")
def _softmax(s, Kb, smax, a):
    for k in range(Kb):
        a[k] = np.exp(s[k] - smax)
    tot = _sum(a, Kb)
    for k in range(Kb):
        a[k] = a[k] / tot


@njit(cache=True, fastmath={"reassoc", "nsz"})
def _sum(a, Kb):
    acc = a[0]
    for k in range(1, Kb):
        acc += a[k]
    return acc


@njit(cache=True, fastmath={"reassoc", "nsz"})
def _dot(a, h, j, Kb):
    """sum_k a_k h[j, k] over the Kb used units, vectorised (reassociated: the order is fixed by this machine's
    build and Kb, not by B, so a trial's bits still depend on nothing but its own numbers)."""
    acc = a[0] * h[j, 0]
    for k in range(1, Kb):
        acc += a[k] * h[j, k]
    return acc


@njit(cache=True, inline="always")
def _outputs(W, o, b, z, a, Kb, h, g):
    """h[j, k] = g_jk = o_jk + sum_i W_jik z_ik of trial b (long loops over k) and g[j] = sum_k a_k g_jk. Plain
    indices, no row views: a view per row costs an atomic reference count."""
    m, n = W.shape[1], W.shape[2]
    for j in range(m):
        if n == 2:                                     # one statement per unit: the loop vectorises (planar arms)
            for k in range(Kb):
                h[j, k] = o[b, j, k] + W[b, j, 0, k] * z[0, k] + W[b, j, 1, k] * z[1, k]
        else:
            for k in range(Kb):
                h[j, k] = o[b, j, k]
            for i in range(n):
                for k in range(Kb):
                    h[j, k] += W[b, j, i, k] * z[i, k]
        g[j] = _dot(a, h, j, Kb)


@njit(cache=True)
def forward(x, P, W, o, count, cst, out):
    """g at N points per trial: x (B, N, n) -> out (B, N, m); P (B, K, n), W (B, m, n, K), o (B, m, K)."""
    B, m, n, K = W.shape
    z, s, a, h = np.empty((n, K), W.dtype), np.empty(K, W.dtype), np.empty(K, W.dtype), np.empty((m, K), W.dtype)
    g = np.empty(m, W.dtype)
    for b in range(B):
        Kb = count[b]
        for p in range(x.shape[1]):
            _softmax(s, Kb, _activations(x[b, p], P[b], Kb, cst, z, s), a)
            _outputs(W, o, b, z, a, Kb, h, g)
            for j in range(m):
                out[b, p, j] = g[j]


@njit(cache=True)
def _insert(b, x, P, W, o, Kb, cst, z, a, h, g):
    """A unit at x in slot Kb of trial b: p = x, o = g(x), W = d J(x) (value and Jacobian of g unchanged)."""
    m, n = W.shape[1], W.shape[2]
    d, two = cst[0], cst[3]
    zbar = np.zeros(n, W.dtype)
    for i in range(n):
        for k in range(Kb):
            zbar[i] += a[k] * z[i, k]
    _outputs(W, o, b, z, a, Kb, h, g)
    for j in range(m):
        for i in range(n):
            t1, t2 = cst[1], cst[1]
            for k in range(Kb):
                t1 += a[k] * W[b, j, i, k]
                t2 += h[j, k] * (a[k] * (z[i, k] - zbar[i]))
            W[b, j, i, Kb] = d * (t1 / d - (two / d) * t2)
        o[b, j, Kb] = g[j]
    for i in range(n):
        P[b, Kb, i] = x[i]


@njit(cache=True)
def learn(x, q, w, eta, P, W, o, count, resp, rule, cst):
    """Insert where x is new, then one step of `rule` (RULES) for every trial; x (B, n), q (B, m), w (B,),
    eta (B,), resp (B, K) (unused by "local"/"gradient"). The caller keeps count < capacity. Returns the
    number of trials that got a unit."""
    B, m, n, K = W.shape
    zero, one, two = cst[1], cst[2], cst[3]
    anneal, fade, fast, late_eta, decay = cst[4], cst[5], cst[6], cst[7], cst[8]
    z, s, a, h = np.empty((n, K), W.dtype), np.empty(K, W.dtype), np.empty(K, W.dtype), np.empty((m, K), W.dtype)
    g, coef, beta = np.empty(m, W.dtype), np.empty(K, W.dtype), np.empty(K, W.dtype)
    inserted = 0
    for b in range(B):
        Kb = count[b]
        smax = _activations(x[b], P[b], Kb, cst, z, s)
        _softmax(s, Kb, smax, a)
        if smax <= -one:                                           # ||z_k|| >= 1 for every k
            _insert(b, x[b], P, W, o, Kb, cst, z, a, h, g)
            for i in range(n):
                z[i, Kb] = zero
            s[Kb] = zero
            Kb += 1
            count[b] = Kb
            inserted += 1
            _softmax(s, Kb, max(smax, zero), a)
        e2 = (two * eta[b]) * w[b]                                  # 2 eta w, as llm.py's (2 * rate * w)
        if rule <= 1:
            for k in range(Kb):
                coef[k] = e2 * a[k]
        else:
            amax = zero
            for k in range(Kb):
                amax = max(amax, a[k])
            if rule == 2:                                           # llm_experienced.update_annealed
                lt0 = min(late_eta / eta[b], one)
                for k in range(Kb):
                    c = resp[b, k]
                    beta[k] = c / (c + anneal)
                    r = a[k] / (amax + (one - amax) * (c / (c + fade)))
                    lt = lt0 * (one / np.sqrt(one + c / decay))
                    coef[k] = two * (eta[b] * max(one / (one + c / fast), lt)) * w[b] * r
            else:                                                   # llm_experienced.update_blend
                boost = min(max(eta[b] / late_eta - one, zero), one)
                lt = min(late_eta / eta[b], one)
                for k in range(Kb):                                 # branch-free loops, so they vectorise
                    c = resp[b, k]
                    beta[k] = c / (c + anneal)
                    coef[k] = one / np.sqrt(c / decay + one)        # rate_k
                if lt < one:
                    for k in range(Kb):
                        coef[k] = max(one / (one + resp[b, k] / fast), lt * coef[k])
                if boost > zero:
                    for k in range(Kb):
                        c = resp[b, k]
                        coef[k] = e2 * (a[k] / (one - (one - amax) * ((one - c / (c + fade)) * boost))) * coef[k]
                else:
                    for k in range(Kb):
                        coef[k] = e2 * a[k] * coef[k]
        _outputs(W, o, b, z, a, Kb, h, g)                           # one read of the trial's W and o,
        for j in range(m):                                          # one write, row by row (the row is in L1)
            qj, gj = q[b, j], g[j]
            if rule == 1:                                           # "gradient": every unit's error is q - g
                for k in range(Kb):
                    h[j, k] = coef[k] * (qj - gj)
            elif rule >= 2:                                         # q - [(1 - beta_k) g_k + beta_k g]
                for k in range(Kb):
                    h[j, k] = coef[k] * (qj - (h[j, k] + beta[k] * (gj - h[j, k])))
            else:
                for k in range(Kb):
                    h[j, k] = coef[k] * (qj - h[j, k])
            for k in range(Kb):                                     # h[j] now holds row j's steps
                o[b, j, k] += h[j, k]
            for i in range(n):
                for k in range(Kb):
                    W[b, j, i, k] += h[j, k] * z[i, k]
        if rule >= 2:
            for k in range(Kb):
                resp[b, k] += a[k]
    return inserted


# -- glue: the LocallyLinearMap's tensors as NumPy views (shared memory, written in place) ---------------------
def usable(llm, x: torch.Tensor) -> bool:
    """The fused path runs for CPU float32/float64 tensors without autograd, when numba is installed."""
    return (AVAILABLE and not torch.is_grad_enabled() and x.device.type == "cpu"
            and llm.o.dtype in (torch.float32, torch.float64))


def _views(llm):
    """NumPy views of (prototypes, W, o, count, resp, constants), cached until a tensor is replaced (growth,
    a move) and rebuilt then; writes through them change the module's tensors."""
    P, W, o, count = llm.prototypes, llm.W, llm.o, llm.count
    resp = llm._buffers.get("resp")
    key = (P, W, o, count, resp)
    c = llm._cache.get("fused")
    if c is None or any(u is not v for u, v in zip(c[0], key)):
        assert all(t.is_contiguous() for t in key if t is not None)
        dt = W.detach().numpy().dtype
        r = resp.numpy() if resp is not None else np.zeros((1, 1), dt)
        c = llm._cache["fused"] = (key, (P.numpy(), W.detach().numpy(), o.detach().numpy(), count.numpy(), r,
                                         constants(llm.radius, dt)))
    return c[1]


def _numpy(t: torch.Tensor, dtype) -> np.ndarray:
    if t.dtype != dtype or not t.is_contiguous():
        t = t.to(dtype).contiguous()
    return t.detach().numpy()


def forward_points(llm, x: torch.Tensor) -> torch.Tensor:
    """g(x) for x (B, ..., n) -> (B, ..., m) by the kernel, point by point (nothing of size B N m K exists)."""
    P, W, o, count, _, cst = _views(llm)
    shape = x.shape
    out = np.empty((shape[0], math.prod(shape[1:-1]), llm.out_dim), W.dtype)
    forward(_numpy(x, llm.o.dtype).reshape(shape[0], -1, shape[-1]), P, W, o, count, cst, out)
    return torch.from_numpy(out).reshape(*shape[:-1], llm.out_dim)


def rates(llm, lr) -> np.ndarray:
    """The learning rate per trial (B,) in the parameters' dtype, from a float (cached) or a tensor."""
    if torch.is_tensor(lr):
        return _numpy(lr.expand(llm.trials), llm.o.dtype)
    e = llm._cache.get("eta")
    if e is None or e[0] != lr:
        e = llm._cache["eta"] = (lr, np.full(llm.trials, lr, llm.o.detach().numpy().dtype))
    return e[1]


def touched(llm) -> None:
    """After a kernel wrote the parameters around torch: bump the version counters, as in-place torch ops do, so
    autograd refuses a graph built before the step and llm.py's derived caches see the new prototypes."""
    increment_version([t for t in llm._cache["fused"][0] if t is not None])     # the tensors _views was made of
    llm._cache.pop("seen", None)


def free_slot(llm, bound: int | None = None) -> int:
    """Grow the capacity where a trial has every slot in use, so the kernel can insert (one sample earlier than
    eager, which changes nothing but the padding); `bound` an upper bound of count.max() the caller kept (None:
    read it). Returns an upper bound of count.max()."""
    if bound is None or bound >= llm.capacity:
        bound = int(llm.count.max())
        if bound >= llm.capacity:
            llm._grow_capacity(bound + 1)
    return bound


def learn_step(llm, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
    """LocallyLinearMap.learn (grow, then the rule's update) in one kernel call."""
    free_slot(llm)
    P, W, o, count, resp, cst = _views(llm)
    dt = llm.o.dtype
    learn(_numpy(x, dt), _numpy(q, dt), _numpy(w, dt), rates(llm, lr), P, W, o, count, resp, RULES[llm.rule], cst)
    touched(llm)
