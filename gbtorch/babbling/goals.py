"""Goal sets and their checks against a plant: grids, boxes, the ch. 6 planar grid, the BHA grid (6.3, Fig. 7.4).

Workspace checks (used for 3D URDF tasks): `sample_workspace` draws actions uniformly within the plant's
limits (±pi for unlimited joints) and returns their outcomes, a cloud estimate of the reachable set.
`check_goals` validates a goal set:
- the home outcome must lie near the goals (goal babbling starts there and expands, thesis 6.2):
  a GoalSetError if it is farther from the goals' bounding box than the set's diameter (at least
  `min_home_tolerance`);
- every goal should be reachable: goals farther than `reach_tolerance` from the cloud are refined by
  a few damped-least-squares steps from the nearest samples; those still out of reach give a warning.
`auto_goals` builds a reachable grid around the home effector.
"""
from __future__ import annotations

import itertools
import math
import warnings

import torch


def grid_goals(*axes, dtype=torch.float32) -> torch.Tensor:
    """Cartesian product of per-axis values -> (K, n); e.g. grid_goals(xs, ys) for the 5x5 ch. 6 grid."""
    pts = list(itertools.product(*[list(map(float, a)) for a in axes]))
    return torch.tensor(pts, dtype=dtype)


def box_goals(centre, size, points, dtype=torch.float32) -> torch.Tensor:
    """A regular grid in an axis-aligned box: `points` per axis (int or list), edge lengths `size`."""
    centre = [float(c) for c in centre]
    n = len(centre)
    size = [float(size)] * n if not isinstance(size, (list, tuple)) else [float(s) for s in size]
    points = [int(points)] * n if not isinstance(points, (list, tuple)) else [int(p) for p in points]
    if len(size) != n or len(points) != n:
        raise ValueError(f"box goals: centre has {n} values, size {len(size)}, points {len(points)}")
    axes = []
    for c, s, p in zip(centre, size, points):
        if p < 1:
            raise ValueError("box goals: points per axis must be >= 1")
        axes.append([c] if p == 1 else [c - s / 2 + s * i / (p - 1) for i in range(p)])
    return grid_goals(*axes, dtype=dtype)


def planar_grid_goals(dtype=torch.float32) -> torch.Tensor:
    """[SPEC choice] the ch. 6 goals: x in {0.10 .. 0.70} m, y in {-0.30 .. 0.30} m, 5x5 = 25 goals."""
    return grid_goals([0.10, 0.25, 0.40, 0.55, 0.70], [-0.30, -0.15, 0.0, 0.15, 0.30], dtype=dtype)

def bha_goal_grid(radii=(0.59, 0.61, 0.63), polar_deg=(4, 8, 12, 16, 20, 24, 28, 32),
                  azimuth_deg=(0, 72, 144, 216, 288), dtype=torch.float32) -> torch.Tensor:
    """[SPEC choice] BHA goals (Fig. 7.4): a planar grid of len(radii) x len(polar_deg) = 24 vertices in the
    vertical half-plane at azimuth 0 beside the trunk (distance from the base r, angle from the vertical
    axis), rotated about the vertical axis to 5 azimuths: K = 120 goals (K, 3), azimuth-major, then radius,
    then polar angle. The grid is rectangular in the internal coordinates psi (Sec. 7.2), whose first
    component is r. Extent: chosen inside the hull-limited reachable set of the torus model
    (r within [0.58, 0.64] m for polar angles <= 34 deg in every 30-deg azimuth sector, estimated from 4e5
    postures biased to the hull boundary: Dirichlet(0.15) mixtures of each segment's 8 corners); every goal
    is reached to < 1e-3 mm by projected gradient descent in the hulls (benchmarks/bha.py --check-goals).
    The three radii are the three target "layers"; the central
    layer (r = 0.61) is the one the angular error is measured on (Sec. 7.3.1)."""
    pts = []
    for az in azimuth_deg:
        a = math.radians(float(az))
        for r in radii:
            for pol in polar_deg:
                t = math.radians(float(pol))
                pts.append([r * math.sin(t) * math.cos(a), r * math.sin(t) * math.sin(a), r * math.cos(t)])
    return torch.tensor(pts, dtype=dtype)


# -- workspace checks -----------------------------------------------------------------------------------
class GoalSetError(ValueError):
    """A goal set that cannot be used with this plant."""


class UnreachableGoalsWarning(UserWarning):
    """Some goals seem outside the plant's reachable workspace."""


def _span(plant, dtype):
    lo = torch.where(torch.isfinite(plant.lower), plant.lower, plant.home - math.pi).to(dtype)
    hi = torch.where(torch.isfinite(plant.upper), plant.upper, plant.home + math.pi).to(dtype)
    return lo, hi


@torch.no_grad()
def sample_workspace(plant, samples: int = 20000, seed: int = 0, chunk: int = 8192):
    """Uniform random actions within the limits (±pi around home where unlimited) and their outcomes:
    (q (N, m), x (N, n)), in the plant's dtype."""
    dtype = plant.home.dtype
    lo, hi = _span(plant, dtype)
    g = torch.Generator().manual_seed(int(seed))
    q = lo + (hi - lo) * torch.rand(int(samples), plant.action_dim, generator=g, dtype=dtype).to(lo.device)
    x = torch.cat([plant(q[i:i + chunk]) for i in range(0, q.shape[0], chunk)])
    return q, x


def _refine(plant, q0: torch.Tensor, targets: torch.Tensor, steps: int = 40, damping: float = 0.02,
            group: int = 1, tol: float = 0.0):
    """Damped least squares from q0 (N, m) toward targets (N, n), clamped to the limits; returns the errors.
    Stops early once every group of `group` consecutive starts has one within `tol`."""
    lo, hi = _span(plant, q0.dtype)
    q = q0.clone()
    for _ in range(steps):
        qv = q.detach().requires_grad_(True)
        with torch.enable_grad():
            x = plant(qv)
            e = (targets - x.detach()).unsqueeze(-1)
            if tol > 0 and bool((e.squeeze(-1).norm(dim=-1).reshape(-1, group).min(1).values < tol).all()):
                break
            jac = torch.stack([torch.autograd.grad(x[:, i].sum(), qv, retain_graph=i + 1 < x.shape[1])[0]
                               for i in range(x.shape[1])], 1)           # (N, n, m)
        jjt = jac @ jac.transpose(1, 2) + damping ** 2 * torch.eye(x.shape[1], dtype=q.dtype, device=q.device)
        dq = (jac.transpose(1, 2) @ torch.linalg.solve(jjt, e)).squeeze(-1)
        q = torch.minimum(torch.maximum(q + dq.clamp(-0.5, 0.5), lo), hi)
    with torch.no_grad():
        return (plant(q) - targets).norm(dim=-1)


def reach_errors(plant, goals: torch.Tensor, samples: int = 4096, seed: int = 0, starts: int = 7,
                 reach_tolerance: float = 0.005) -> torch.Tensor:
    """Per goal, an upper bound on the distance to the reachable set (K,): the nearest sampled outcome,
    improved by damped least squares from the `starts` nearest samples where above `reach_tolerance`."""
    dtype = plant.home.dtype
    goals = torch.as_tensor(goals, dtype=dtype, device=plant.home.device)
    q, x = sample_workspace(plant, samples, seed)
    d = torch.cdist(goals, x)                                             # (K, N)
    best, _ = d.min(1)
    far = (best > reach_tolerance).nonzero().squeeze(1)
    if far.numel():
        k = min(starts, x.shape[0])
        idx = d[far].topk(k, largest=False).indices                        # (F, k)
        q0 = torch.cat((plant.home.expand(far.numel(), 1, -1), q[idx]), 1).reshape(-1, q.shape[1])  # home too
        tgt = goals[far].repeat_interleave(k + 1, 0)
        err = _refine(plant, q0, tgt, group=k + 1, tol=0.2 * reach_tolerance).reshape(-1, k + 1).min(1).values
        best[far] = torch.minimum(best[far], err)
    return best


def check_goals(plant, goals: torch.Tensor, reach_tolerance: float = 0.005, min_home_tolerance: float = 0.05,
                samples: int = 4096, seed: int = 0, warn: bool = True) -> dict:
    """Validate a goal set (K, n) against a plant; raises GoalSetError if home is far outside, warns
    (UnreachableGoalsWarning) for goals not reached within `reach_tolerance`. Returns a report dict."""
    goals = torch.as_tensor(goals, dtype=plant.home.dtype, device=plant.home.device)
    if goals.dim() != 2 or goals.shape[1] != plant.outcome_dim or goals.shape[0] == 0:
        raise GoalSetError(f"goals must be (K, {plant.outcome_dim}) with K >= 1, got {tuple(goals.shape)}")
    x_home = plant.home_outcome()
    lo, hi = goals.min(0).values, goals.max(0).values
    diameter = float((hi - lo).norm())
    home_dist = float((x_home - x_home.clamp(lo, hi)).norm())           # distance to the bounding box
    tol = max(diameter, min_home_tolerance)
    if home_dist > tol:
        raise GoalSetError(
            f"the home outcome f(q_home) = {[round(v, 4) for v in x_home.tolist()]} is {home_dist:.3f} away from "
            f"the goals' bounding box {[round(v, 4) for v in lo.tolist()]} .. {[round(v, 4) for v in hi.tolist()]} "
            f"(more than {tol:.3f}); goal babbling starts at home: move the goals near it or choose another home "
            "posture (set goals.check = 'off' to skip this check)")
    err = reach_errors(plant, goals, samples, seed, reach_tolerance=reach_tolerance)
    bad = (err > reach_tolerance).nonzero().squeeze(1).tolist()
    if bad and warn:
        ex = ", ".join(str([round(v, 3) for v in goals[i].tolist()]) for i in bad[:3])
        warnings.warn(f"{len(bad)} of {goals.shape[0]} goals seem unreachable (farther than {reach_tolerance} from a "
                      f"sampled workspace estimate, worst {float(err.max()):.3f}), e.g. {ex}",
                      UnreachableGoalsWarning, stacklevel=2)
    return {"home_distance": home_dist, "diameter": diameter, "reach_error": err, "unreachable": bad}


AUTO_POINTS = {1: 9, 2: 5, 3: 4}     # auto goals per axis: 9, 5x5 or 4x4x4 (the presets' grids)
AUTO_FRACTION = 0.35                 # auto goal box edge as a fraction of the reach (UR5 preset: 0.30 m of 0.85 m)


def chain_reach(plant, samples: int = 4096, seed: int = 0, positions: int | None = None) -> float:
    """The chain's reach: half the largest extent of a sampled workspace (about the arm's length); of the
    first `positions` outcome coordinates only where given (a pose outcome's position part)."""
    _, x = sample_workspace(plant, samples, seed)
    x = x if positions is None else x[:, :positions]
    return float((x.max(0).values - x.min(0).values).max()) / 2


AUTO_POSE_POINTS = 3                 # pose auto goals: 3 per position axis (3x3x3) ...
AUTO_POSE_ANGLE = math.radians(30)   # ... times home and +-30 deg about each reference axis (x 7: 189 goals)


def pose_goal_grid(layout, centre, size: float, angle: float, points: int = AUTO_POSE_POINTS, dtype=None):
    """Pose goals: positions `points` per axis in a cube of edge `size` around centre's position, times the
    orientations centre, and centre turned by +-angle about each reference axis (pose.orientation_grid);
    position-major. 3D: 27 x 7 = 189 goals; planar (x, y, theta): 9 x 3 = 27."""
    from ..plants.pose import orientation_grid

    centre = torch.as_tensor(centre, dtype=torch.float64)
    pos = box_goals(centre[:layout.npos].tolist(), size, points, dtype=torch.float64)
    rot = orientation_grid(layout, centre[layout.npos:], angle)
    goals = torch.cat((pos.repeat_interleave(rot.shape[0], 0), rot.repeat(pos.shape[0], 1)), 1)
    return goals if dtype is None else goals.to(dtype)


def auto_goals(plant, size: float | None = None, points: int | None = None, reach_tolerance: float = 0.005,
               shrink: float = 0.8, tries: int = 8, dtype=None, angle: float | None = None) -> torch.Tensor:
    """A grid of reachable goals around the home effector f(q_home): a cube of edge `size` (default
    AUTO_FRACTION of the chain's reach), `points` per axis (AUTO_POINTS), shrunk by `shrink` until every
    goal passes the reachability check (reach_errors); GoalSetError if none of `tries` sizes does.
    A pose plant (coords "xyz+rot", "xy+theta") gets pose_goal_grid, its cube and `angle` (radians, default
    AUTO_POSE_ANGLE) shrunk together."""
    from ..plants.pose import layout_of

    n, layout = plant.outcome_dim, layout_of(plant)
    size = AUTO_FRACTION * chain_reach(plant, positions=layout.npos if layout else None) if size is None else float(size)
    if not (math.isfinite(size) and size > 0):
        raise GoalSetError(f"auto goals: the box size must be a positive number of metres, got {size}")
    points = int(points or (AUTO_POSE_POINTS if layout else AUTO_POINTS.get(n, 3)))
    angle = AUTO_POSE_ANGLE if angle is None else float(angle)
    centre = plant.home_outcome().tolist()
    worst = math.nan
    for _ in range(tries):
        if layout is None:
            goals = box_goals(centre, size, points, dtype=plant.home.dtype).to(plant.home.device)
        else:
            goals = pose_goal_grid(layout, centre, size, angle, points, dtype=plant.home.dtype).to(plant.home.device)
        err = reach_errors(plant, goals, reach_tolerance=reach_tolerance)
        worst = float(err.max())
        if worst <= reach_tolerance:
            return goals if dtype is None else goals.to(dtype)
        size *= shrink
        angle *= shrink
    raise GoalSetError(f"auto goals: no box around the home effector {[round(v, 4) for v in centre]} is reachable "
                       f"(down to {size / shrink:.3f} m, worst goal {worst:.3f} m away); choose another home "
                       "(--home) or give goals")
