"""Epoch goal babbling (thesis Algorithm 1, Sec. 5.2-5.4), batched over B independent trials.

Per epoch: a target path x*_t through X* (5.4); V structured variations g^v = g + E^v with random
linear E^v(x) = A x + b (5.5, 5.13) bounded by ±R per joint on X*; examples (f(g^v(x*_t)), g^v(x*_t))
(5.6) weighted by direction × efficiency (5.7-5.9); the home example (x_home, q_home) with weight 1
added to every variation's set (5.10 and Alg. 1); then one regression step on the weighted action
error (5.11). The thesis uses a gradient step with rate 0.2 (Sec. 5.4); exact weighted least squares
for the polynomial is an option here (`solver="lstsq"`).

[choice] The gradient step is on the normalised error 1/(2N) Σ w ||q − g(x)||² (N examples per
trial, the 1/(2L) of 2.15 / 4.6); on the plain sum rate 0.2 would diverge with N ≈ 500 examples.
[choice] Each path's first sample has no predecessor, so it carries no weight and is left out.
[choice] E^v: A, b with N(0, 1) entries, then each joint's row scaled so that max over X* of |e_i|
is exactly R (the thesis only requires |e_i| ≤ R on X*; a linear e_i peaks on the goal set's vertices).
[choice] A target equal to the one before (a goal drawn twice in a row) repeats the command: zero motion, so
w = 0 (SPEC's zero-motion rule), set explicitly. Computed, the batched command of two equal targets can differ
in the last bit on some BLAS paths, and ||dx|| / ||dq|| of two rounding residues is anything (about 1 on one
MKL path, 0/0 on another): that alone moved W by 3e-3 after two epochs between CPUs (issue 21).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

from ..evaluate import measures
from ..learners.base import Learner
from ..learners.polynomial import Polynomial
from ..plants.base import Plant
from ..rng import TrialRNG
from .weights import goal_babbling_weight


def mean_deviation(plant: Plant, g: nn.Module, goals: torch.Tensor) -> torch.Tensor:
    """D^X = 1/K Σ_k ||f(g(x*_k)) − x*_k|| (5.14), without perturbation; goals (K, n) -> (B,)."""
    return measures(plant, g, goals.to(_dtype(g)))["dx"]


def linear_path(points: torch.Tensor, L: int) -> torch.Tensor:
    """(5.4): end-points (B, K, n) linked by L steps each -> (B, (K−1)L + 1, n), ends included."""
    frac = torch.arange(L, dtype=points.dtype) / L  # l/L for l = 0 .. L−1
    a, b = points[:, :-1, None], points[:, 1:, None]
    seg = torch.lerp(a, b, frac[:, None])  # (B, K−1, L, n); exact where a == b (a goal drawn twice: zero steps)
    B, n = points.shape[0], points.shape[-1]
    return torch.cat([seg.reshape(B, -1, n), points[:, -1:]], 1)


def fixed_path(start, end, L: int) -> Callable:
    """The same straight path every epoch (1D task: x* from −1 to 1 in L steps, Sec. 5.4.1)."""
    ends = torch.tensor([start, end], dtype=torch.float32).reshape(2, -1)

    def path(rng: TrialRNG, epoch: int) -> torch.Tensor:
        return linear_path(ends.to(rng.dtype).expand(rng.trials, *ends.shape), L)

    return path


def random_path(goals: torch.Tensor, K: int, L: int) -> Callable:
    """K end-points drawn uniformly from the goal set each epoch, linked by L steps (Sec. 5.4.2)."""

    def path(rng: TrialRNG, epoch: int) -> torch.Tensor:
        u = rng.uniform("epoch_path", epoch, (K,))
        idx = (u * len(goals)).long().clamp_max(len(goals) - 1)
        return linear_path(goals.to(rng.dtype)[idx], L)

    return path


def draw_variations(rng: TrialRNG, epoch: int, V: int, m: int, span: torch.Tensor, R):
    """V perturbations E^v(x) = A x + b (5.13) with max over span (K, n) of |e_i| = R; A (B,V,m,n), b (B,V,m)."""
    n = span.shape[-1]
    A = rng.normal("epoch_A", epoch, (V, m, n))
    b = rng.normal("epoch_b", epoch, (V, m))
    e = torch.einsum("bvmn,kn->bvkm", A, span.to(A.dtype)) + b[:, :, None]
    R = torch.as_tensor(R, dtype=A.dtype).reshape(-1, 1, 1)
    scale = R / e.abs().amax(2).clamp_min(1e-12)  # (B, V, m)
    return A * scale[..., None], b * scale


@dataclass
class Task:
    """A ch. 5 coordination task: plant, goal set X* (K, n) and the per-epoch path generator."""

    name: str
    plant: Plant
    goals: torch.Tensor
    path: Callable


def height_task(m: int = 2, L: int = 25) -> Task:
    """Sec. 5.4.1: planar arm (1 m), only the tip height y is coordinated, x* ∈ [−1, 1], q_home = 0."""
    from ..plants.planar import PlanarArm

    plant = PlanarArm(m, coords="y", home=[0.0] * m)
    goals = torch.linspace(-1.0, 1.0, L + 1)[:, None]
    return Task(f"height m={m}", plant, goals, fixed_path(-1.0, 1.0, L))


def planar_task(m: int = 3, K: int = 15, L: int = 7) -> Task:
    """Sec. 5.4.2: 2D tip position. [choice] goals = the ch. 6 5×5 grid, home = the ch. 6 bent posture."""
    from ..plants.planar import PlanarArm
    from .goals import planar_grid_goals

    goals = planar_grid_goals()
    return Task(f"planar2d m={m}", PlanarArm(m, coords="xy"), goals, random_path(goals, K, L))


def make_polynomial(task: Task, trials: int, degree: int = 3, seed: int = 0, radius: float = 0.1) -> Polynomial:
    """The ch. 5 learner: polynomial of degree P around q_home, randomised within `radius` rad on X*."""
    g = Polynomial(trials, task.goals.shape[-1], task.plant.action_dim, degree, home=task.plant.home)
    g.randomize_near_home(task.goals, radius, seed)
    return g


def epoch_goal_babbling(plant: Plant, learner: nn.Module, goals: torch.Tensor, path: Callable, epochs: int, *,
                        variations: int = 20, radius=0.2, lr: float = 0.2, solver: str = "gradient",
                        ridge: float = 1e-6, lstsq_rate: float = 1.0, seed: int = 0, trial_ids=None,
                        eval_every: int = 100) -> dict:
    """Run Algorithm 1 for `epochs` epochs; returns {"epoch": [...], "DX": (E, B), "samples_per_epoch"}.

    solver "lstsq" moves W by `lstsq_rate` of the way to the epoch's exact weighted least-squares solution
    (1.0: the exact fit; below 1 averages the epochs' random data, which removes the exact fit's jitter).
    radius R may be a float or a (B,) tensor (one exploration range per trial, e.g. a sweep in one batch).
    """
    if solver not in ("gradient", "lstsq"):
        raise ValueError(f"solver must be 'gradient' or 'lstsq', got {solver!r}")
    if not isinstance(learner, Learner):
        raise TypeError(f"the learner must be a gbtorch Learner, got {type(learner).__name__}; wrap a single-trial "
                        "network as gbtorch.learners.Ensemble(net, trials, ...)")
    if solver == "lstsq" and not learner.exact_fit:
        raise ValueError("solver='lstsq' needs a learner that is linear in its parameters (exact_fit, e.g. Polynomial)")
    B = _trials(learner)
    dtype = _dtype(learner)
    rng = TrialRNG(seed, list(range(B)) if trial_ids is None else list(trial_ids), dtype=dtype)
    V, m = variations, plant.action_dim
    q_home = plant.home.to(dtype)
    x_home = plant.home_outcome().to(dtype)
    hist = {"epoch": [0], "DX": [mean_deviation(plant, learner, goals)]}
    samples = None
    for ep in range(1, epochs + 1):
        xs = path(rng, ep)  # (B, T, n)
        T, n = xs.shape[1], xs.shape[2]
        with torch.no_grad():
            q = learner(xs)
        A, b = draw_variations(rng, ep, V, m, goals, radius)
        qv = q[:, None] + torch.einsum("bvmn,btn->bvtm", A, xs) + b[:, :, None]  # (5.5)
        qv, xv = plant.step(qv)  # (B, V, T, m), (B, V, T, n)
        dxs = (xs[:, 1:] - xs[:, :-1])[:, None].expand(B, V, T - 1, n)
        w = goal_babbling_weight(dxs, xv[:, :, 1:] - xv[:, :, :-1], qv[:, :, 1:] - qv[:, :, :-1])  # (5.7-5.9)
        w = w.masked_fill((dxs == 0).all(-1), 0.0)               # a repeated target: zero motion (docstring)
        X = torch.cat([xv[:, :, 1:].reshape(B, -1, n), x_home.expand(B, 1, n)], 1)
        Q = torch.cat([qv[:, :, 1:].reshape(B, -1, m), q_home.expand(B, 1, m)], 1)
        Wt = torch.cat([w.reshape(B, -1), torch.full((B, 1), float(V), dtype=dtype)], 1)  # home ×V, weight 1 (5.10)
        samples = V * T
        _regression_step(learner, X, Q, Wt, lr, samples, solver, ridge, lstsq_rate)
        if ep % eval_every == 0 or ep == epochs:
            hist["epoch"].append(ep)
            hist["DX"].append(mean_deviation(plant, learner, goals))
    return {"epoch": hist["epoch"], "DX": torch.stack(hist["DX"]), "samples_per_epoch": samples}


def _regression_step(g, X, Q, w, lr, N, solver, ridge, lstsq_rate=1.0):
    """Reduce (5.11): a step of `lstsq_rate` toward the exact WLS fit, or one gradient step with rate lr on
    1/(2N) Σ w ||q − g(x)||²."""
    if solver == "lstsq":
        before = g.weight.detach().clone()
        g.fit_weighted_least_squares(X, Q, w, ridge=ridge)
        if lstsq_rate != 1.0:
            with torch.no_grad():
                g.weight.copy_(before + lstsq_rate * (g.weight - before))
    else:
        g.gradient_step(X, Q, w / (2 * N), lr)


def _trials(g: nn.Module) -> int:
    t = getattr(g, "trials", None)
    return int(t) if t is not None else next(g.parameters()).shape[0]


def _dtype(g: nn.Module) -> torch.dtype:
    p = next(g.parameters(), None)
    return p.dtype if p is not None else torch.float32
