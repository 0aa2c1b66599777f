"""Goal sets (thesis 6.3, Fig. 7.4): grids, boxes, the ch. 6 planar grid and the BHA goal grid."""
from __future__ import annotations

import itertools
import math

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
    is reached to < 1e-3 mm by projected gradient descent in the hulls (benchmarks/bha.py --check-goals). The three radii are the three target "layers"; the central
    layer (r = 0.61) is the one the angular error is measured on (Sec. 7.3.1)."""
    pts = []
    for az in azimuth_deg:
        a = math.radians(float(az))
        for r in radii:
            for pol in polar_deg:
                t = math.radians(float(pol))
                pts.append([r * math.sin(t) * math.cos(a), r * math.sin(t) * math.sin(a), r * math.cos(t)])
    return torch.tensor(pts, dtype=dtype)
