"""The thesis's measures: D^X (5.14), D^home (6.12), S(Q, d) (6.13), evaluated without perturbation (`measures`
is the one place D^X is computed; the epoch loop and the CLIs call it)."""
from __future__ import annotations

import math

import torch

from .feedback import failure_correlation, feedback_reach, feedforward_reach, pearson, repeatability  # noqa: F401
from .plants.pose import layout_of, pose_errors


@torch.no_grad()
def reach(plant, learner, goals: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Executed actions c(g(x*)) and outcomes for goals (K, n) or (B, K, n) and all trials: (B, K, m), (B, K, n)."""
    _, q, x = _reach(plant, learner, goals)
    return q, x


def _reach(plant, learner, goals):
    return feedforward_reach(plant, learner, goals)     # (q_cmd, q, x) without settling noise


@torch.no_grad()
def measures(plant, learner, goals: torch.Tensor) -> dict[str, torch.Tensor]:
    """The one D^X: per trial and goal the error ||f(c(g(x*_k))) - x*_k|| of the executed reach ("errors",
    (B, K), inf where not finite), D^X (5.14) its mean over goals ("dx", (B,)), and D^home (6.12) of the
    command g(x*) ("home", (B,)); no perturbation. For a pose plant also the position error in metres and
    the geodesic orientation error in degrees per goal ("pos_errors", "ang_errors", (B, K)) and their means
    over goals ("pos", "ang", (B,))."""
    q_cmd, _, x = _reach(plant, learner, goals)
    err = (x - goals).norm(dim=-1)
    err = torch.where(torch.isfinite(err), err, torch.full_like(err, math.inf))
    out = {"errors": err, "dx": err.mean(-1), "home": (q_cmd - plant.home).norm(dim=-1).mean(-1)}
    layout = layout_of(plant)
    if layout is not None:     # pose outcomes (issue 25): the user's units beside the combined error
        pos, ang = pose_errors(layout, x, goals.expand_as(x))
        inf = lambda v: torch.where(torch.isfinite(v), v, torch.full_like(v, math.inf))
        out.update(pos_errors=inf(pos), ang_errors=inf(ang), pos=inf(pos).mean(-1), ang=inf(ang).mean(-1))
    return out


def goal_errors(plant, learner, goals: torch.Tensor) -> torch.Tensor:
    """||f(g(x*_k)) - x*_k|| per trial and goal, (B, K) (measures' "errors")."""
    return measures(plant, learner, goals)["errors"]


def bootstrap_speed(movements, dx: torch.Tensor, quantile: float, fraction: float = 0.1):
    """S(Q, fraction * D^X_0) (6.13): the first evaluated movement count r where at least a fraction Q of
    trials has D^X_r <= fraction * D^X_0 (each trial's own D^X_0 = dx[0]); None if never.
    dx: (R, B) over evaluations at `movements` (length R, the first being 0)."""
    dx = torch.as_tensor(dx)
    hit = (dx <= fraction * dx[0:1]).to(torch.float64).mean(1)
    idx = (hit >= quantile - 1e-12).nonzero()
    return None if idx.numel() == 0 else int(movements[int(idx[0])])


def quantiles(v: torch.Tensor, qs=(0.1, 0.25, 0.5, 0.75, 0.9)) -> list[float]:
    """Quantiles of a (B,) tensor as floats (linear interpolation, as numpy's default)."""
    v = v.detach().to(torch.float64).cpu()
    return [float(torch.quantile(v, q)) for q in qs]


def angular_radial_errors(goals: torch.Tensor, x: torch.Tensor, central=None):
    """Sec. 7.3.1 split of the error: angular = distance of x/||x|| and x*/||x*|| on the unit sphere (1 m),
    over the goals in `central` (bool (K,), default all); radial = |psi_1(x) - psi_1(x*)| = | sgn(x_3)||x|| -
    sgn(x*_3)||x*|| | over all goals. Returns per-trial means (B,), (B,)."""
    unit = lambda v: v / v.norm(dim=-1, keepdim=True)
    ang = (unit(x) - unit(goals)).norm(dim=-1)
    if central is not None:
        ang = ang[..., central]
    s = lambda v: torch.where(v[..., 2] < 0, -1.0, 1.0) * v.norm(dim=-1)
    rad = (s(x) - s(goals)).abs()
    return ang.mean(-1), rad.mean(-1)
