"""Algorithm 2's sample around the plant as two numba passes over the trials (issue 28), for the LLM's fused kernel.

`command`: x*_t on the movement's path (6.3, torch.lerp's formula, exact at both ends) and q_t = g(x*_t) +
gain (A_t x*_t + b_t) (6.2, 6.8) for goal-directed trials, the homeward path (6.7) for the others; a trial
whose command is not finite is reported before the plant executes anything.
`learn`: trials whose executed q or observed x is not finite keep their previous sample and weight 0
(counted); x* = x on homeward movements; w = 1/2 (||dx|| + <dx*, dx>/||dx*||) / ||dq|| (6.4-6.6, as
weights.goal_babbling_weight, 0 for zero or non-finite motion); one LLM step (llm_fused.learn: insertion,
then the rule); the walk step e <- norm (e + sigma_delta N) (6.10, 6.11) with sample t's normals.
The same formulas as online.py / loop.py; between them the plant runs as ever (any plant, in torch). Each
trial is computed alone, so trial b's numbers never depend on B; float64 matches the NumPy reference
sample by sample (tests/test_reference.py), float32 the eager loop to rounding (tests/test_fused_sample.py).
"""
from __future__ import annotations

import weakref

import numpy as np
import torch
from torch.autograd.graph import increment_version

from ..learners import llm_fused
from ..learners.llm import LocallyLinearMap
from ..learners.llm_fused import _activations, _outputs, _softmax, njit
from .perturbation import LinearPerturbation


@njit(cache=True, inline="always")
def _lerp(a, b, w, one):
    """torch.lerp's formula: a + w (b - a) below w = 1/2, b - (b - a)(1 - w) from there (exact at w = 0 and 1)."""
    return a + w * (b - a) if w < 0.5 else b - (b - a) * (one - w)


@njit(cache=True)
def command(x_start, x_end, q_start, home, frac, gd, gain, ab, P, W, o, count, cst, xs, q):
    """Fill xs (B, n) and q (B, m) for sample fraction `frac` = l/L; returns the number of non-finite commands."""
    B, m, n, K = W.shape
    dt = W.dtype
    z, s, a, h = np.empty((n, K), dt), np.empty(K, dt), np.empty(K, dt), np.empty((m, K), dt)
    g, fr, gn = np.empty(m, dt), dt.type(frac), dt.type(gain)
    bad = 0
    for b in range(B):
        for i in range(n):
            xs[b, i] = _lerp(x_start[b, i], x_end[b, i], fr, cst[2])
        if gd[b]:
            Kb = count[b]
            _softmax(s, Kb, _activations(xs[b], P[b], Kb, cst, z, s), a)
            _outputs(W, o, b, z, a, Kb, h, g)
            for j in range(m):
                e = ab[b, j, n] + ab[b, j, 0] * xs[b, 0]             # b + A x*, coordinate by coordinate (6.8)
                for i in range(1, n):
                    e += ab[b, j, i] * xs[b, i]
                q[b, j] = g[j] + (e if gain == 1.0 else e * gn)
        else:
            for j in range(m):
                q[b, j] = _lerp(q_start[b, j], home[j], fr, cst[2])
        for j in range(m):
            if not np.isfinite(q[b, j]):
                bad += 1
                break
    return bad


@njit(cache=True, error_model="numpy")          # x/0 gives inf or NaN (then w = 0), as in torch
def learn(q_in, x_in, xs, gd, x_prev, q_prev, xs_prev, eta, P, W, o, count, resp, rule, cst, ab, noise, sigma_delta,
          norm, x, q, xs_eff, w):
    """The sample after the plant: fill x, q, xs_eff (the loop's new previous sample) and w (B,), learn, walk;
    returns (trials skipped for a non-finite q or x, trials that got a unit)."""
    B, m, n = W.shape[0], W.shape[1], W.shape[2]
    zero = cst[1]
    skipped = 0
    for b in range(B):
        ok = True
        for i in range(n):
            ok = ok and np.isfinite(x_in[b, i])
        for j in range(m):
            ok = ok and np.isfinite(q_in[b, j])
        src_x, src_q = (x_in, q_in) if ok else (x_prev, q_prev)
        for i in range(n):
            x[b, i] = src_x[b, i]
            xs_eff[b, i] = xs[b, i] if gd[b] else x[b, i]
        for j in range(m):
            q[b, j] = src_q[b, j]
        skipped += 0 if ok else 1
        ns, nx, nq, dot = zero, zero, zero, zero
        for i in range(n):
            ds, dx = xs_eff[b, i] - xs_prev[b, i], x[b, i] - x_prev[b, i]
            ns += ds * ds
            nx += dx * dx
            dot += ds * dx
        for j in range(m):
            dq = q[b, j] - q_prev[b, j]
            nq += dq * dq
        ns, nx, nq = np.sqrt(ns), np.sqrt(nx), np.sqrt(nq)
        v = ((nx + dot / ns) if (ns > zero and gd[b]) else (nx + nx)) / (nq + nq)
        w[b] = max(v, zero) if (ok and np.isfinite(v)) else zero
    inserted = llm_fused.learn(x, q, w, eta, P, W, o, count, resp, rule, cst)
    for b in range(B):
        for j in range(m):
            for i in range(n + 1):
                ab[b, j, i] = (ab[b, j, i] + noise[b, j, i] * sigma_delta[j, i]) * norm[j, i]
    return skipped, inserted


def usable(loop) -> bool:
    """Whether this loop's sample can run fused: a LocallyLinearMap with kernel "fused" that the kernel takes
    (CPU, float32/64, numba, no autograd), acting through itself (the loop's learner, not a wrapper), in the
    loop's dtype, and the loop's own LinearPerturbation (not a subclass with a call of its own)."""
    g = loop.learner
    return (type(g) is LocallyLinearMap and g.kernel == "fused" and type(loop.perturbation) is LinearPerturbation
            and llm_fused.usable(g, loop.x_prev) and loop.x_prev.dtype == g.o.dtype)


def _units_bound(cache: dict, g) -> int | None:
    """The upper bound of g.count.max() the last sample left, while only the kernel changed the counts (their
    version is the one it left); None else."""
    hit = cache.get("bound")
    return hit[2] if hit is not None and hit[0] is g.count and hit[1] == hit[0]._version else None


_VIEWS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()    # loop -> its NumPy views, outside the loop's
                                                                    # __dict__: a deep copy must not share them


def _view(cache: dict, name: str, t: torch.Tensor) -> np.ndarray:
    """t as NumPy, kept in `cache` while `name` is the same tensor object (the loop rebinds its state, it never
    writes it in place): a view of a contiguous tensor, a fresh copy of any other."""
    hit = cache.get(name)
    if hit is not None and hit[0] is t:
        return hit[1]
    a = t.detach().contiguous().numpy()
    if t.is_contiguous():
        cache[name] = (t, a)
    return a


def _made(cache: dict, name: str, a: np.ndarray) -> torch.Tensor:
    """A kernel's output array as the tensor the loop keeps, remembered for the next sample's inputs."""
    t = torch.from_numpy(a)
    cache[name] = (t, a)
    return t


def sample(loop) -> None:
    """One sample of OnlineGoalBabbling (online.py's _sample and loop.py's _execute_and_learn) through the kernels.
    A non-finite command raises LearnerDiverged before the plant executes it."""
    g, pert, p = loop.learner, loop.perturbation, loop.params
    c = _VIEWS.setdefault(loop, {})
    L = p.L
    frac = (loop.t % L + 1) / L
    bound = llm_fused.free_slot(g, _units_bound(c, g))
    P, W, o, count, resp, cst = llm_fused._views(g)
    B, m, n = W.shape[0], W.shape[1], W.shape[2]
    dt, home = W.dtype, loop.plant.home
    if not pert.ab.is_contiguous():                       # written in place through its view
        pert.ab = pert.ab.contiguous()
    ab, gd = _view(c, "ab", pert.ab), _view(c, "gd", loop.goal_directed)
    xs, q_cmd = np.empty((B, n), dt), np.empty((B, m), dt)
    bad = command(_view(c, "x_start", loop.x_start), _view(c, "x_end", loop.x_end), _view(c, "q_start", loop.q_start),
                  _view(c, "home", home), frac, gd, p.exploration_at(loop.movements), ab, P, W, o, count, cst, xs, q_cmd)
    q_cmd = torch.from_numpy(q_cmd)
    if bad:
        raise loop.diverged(~torch.isfinite(q_cmd).all(-1))
    q_in, x_in = loop.plant.step(q_cmd)
    block, off = loop.rng.chunk("perturbation/walk", "normal", loop.t, (pert.m, pert.n + 1))   # not kept: a kept
    x, q, xs_eff, w = np.empty((B, n), dt), np.empty((B, m), dt), np.empty((B, n), dt), np.empty(B, dt)
    skipped, inserted = learn(_view(c, "q_in", q_in.to(q_cmd.dtype)), _view(c, "x_in", x_in.to(q_cmd.dtype)), xs, gd,
                              _view(c, "x_prev", loop.x_prev), _view(c, "q_prev", loop.q_prev),
                              _view(c, "xs_prev", loop.xs_prev), llm_fused.rates(g, p.lr), P, W, o, count, resp,
                              llm_fused.RULES[g.rule], cst, ab, block.numpy()[:, off],     # chunk would live on
                              _view(c, "sigma_delta", pert.sigma_delta), _view(c, "norm", pert.norm), x, q, xs_eff, w)
    llm_fused.touched(g)
    increment_version(pert.ab)
    loop.skipped += skipped
    c["bound"] = (g.count, g.count._version, bound + (inserted > 0))
    loop.x_prev, loop.q_prev, loop.xs_prev = _made(c, "x_prev", x), _made(c, "q_prev", q), _made(c, "xs_prev", xs_eff)
    loop.t += 1
    if frac >= 1:
        loop._end_movement(loop.q_prev)
