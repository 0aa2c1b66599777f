"""Actuation hull of one BHA segment: a convex polytope of admissible length triples (thesis Sec. 7.4.1).

The hull is the convex hull of the 8 lengths at min/max pressure combinations (Table 7.1). Commands
outside it are mapped to the nearest point of the hull, c(q*) (Sec. 7.4.1), exactly and batched.
Facets come from scipy's ConvexHull once at construction; everything after that is torch.
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import ConvexHull
from torch import nn

# Table 7.1 ("before the experiments"), segment 3: pressures p1/p2/p3 [bar] -> lengths [m].
TABLE_7_1 = {
    (0, 0, 0): (0.1825, 0.1873, 0.1834),
    (0, 0, 1): (0.1727, 0.1782, 0.2513),
    (0, 1, 0): (0.1748, 0.2681, 0.1749),
    (1, 0, 0): (0.2545, 0.1757, 0.1760),
    (1, 1, 1): (0.2476, 0.2647, 0.2338),
}


def table71_corners() -> list[list[float]]:
    """The 8 corner lengths of a segment: Table 7.1's 5 measured ones, the two-chamber ones by superposition.

    [choice] (SPEC): corner(i, j) = p0 + Δi + Δj with Δi = corner(i) − p0. Order: binary over (p1, p2, p3).
    """
    p0 = np.asarray(TABLE_7_1[(0, 0, 0)])
    single = {i: np.asarray(TABLE_7_1[tuple(int(k == i) for k in range(3))]) - p0 for i in range(3)}
    out = []
    for code in range(8):
        bits = tuple((code >> (2 - k)) & 1 for k in range(3))
        if bits in TABLE_7_1:
            out.append(list(TABLE_7_1[bits]))
        else:
            out.append(list(p0 + sum(single[i] for i in range(3) if bits[i])))
    return [[float(v) for v in c] for c in out]


def facet_planes(tri: torch.Tensor, interior: torch.Tensor):
    """Outward unit normals (..., F, 3) and offsets (..., F) of triangles tri (..., F, 3 corners, 3).

    interior (..., 3) is any point strictly inside; inside the polytope means n·q − d ≤ 0 for all facets.
    """
    a, b, c = tri.unbind(-2)
    n = torch.linalg.cross(b - a, c - a, dim=-1)
    n = n / n.norm(dim=-1, keepdim=True)
    d = (n * a).sum(-1)
    flip = ((n * interior[..., None, :]).sum(-1) - d) > 0
    return torch.where(flip[..., None], -n, n), torch.where(flip, -d, d)


def closest_on_segments(q: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Nearest points on segments [a, b] for points q (broadcasting)."""
    ab = b - a
    t = ((q - a) * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(torch.finfo(q.dtype).tiny)
    return a + t.clamp(0.0, 1.0)[..., None] * ab


def closest_on_triangles(q: torch.Tensor, tri: torch.Tensor) -> torch.Tensor:
    """Exact nearest point on every triangle: q (N, S, 3), tri (S, F, 3, 3) -> (N, S, F, 3).

    In-plane projection if its barycentric coordinates are all ≥ 0, else the nearest of the three edges.
    """
    a, b, c = tri.unbind(-2)  # (S, F, 3)
    qn = q[..., None, :]  # (N, S, 1, 3)
    e0, e1 = b - a, c - a
    d00, d01, d11 = (e0 * e0).sum(-1), (e0 * e1).sum(-1), (e1 * e1).sum(-1)
    w = qn - a
    d20, d21 = (w * e0).sum(-1), (w * e1).sum(-1)
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    u = (d00 * d21 - d01 * d20) / den
    plane = a + v[..., None] * e0 + u[..., None] * e1
    inside = (v >= 0) & (u >= 0) & (v + u <= 1)
    ends0, ends1 = tri, tri.roll(-1, dims=-2)  # edges ab, bc, ca
    edges = closest_on_segments(qn[..., None, :], ends0, ends1)  # (N, S, F, 3 edges, 3)
    k = ((edges - qn[..., None, :]) ** 2).sum(-1).argmin(-1)  # (N, S, F)
    edge = edges.gather(-2, k[..., None, None].expand(*k.shape, 1, 3)).squeeze(-2)
    return torch.where(inside[..., None], plane, edge)


def project_onto_polytopes(q, tri, normals, offsets, tol: float = 0.0) -> torch.Tensor:
    """c(q) of Sec. 7.4.1 for S polytopes at once: q (..., S, 3); tri (S, F, 3, 3); normals (S, F, 3); offsets (S, F).

    q itself where inside (all n·q − d ≤ tol), else the nearest point of the polytope's surface triangles.
    Triangle lists of different polytopes may be padded by repeating a triangle (harmless for the min).
    """
    shape = q.shape
    flat = q.reshape(-1, *shape[-2:])  # (N, S, 3)
    viol = ((flat[..., None, :] * normals).sum(-1) - offsets).amax(-1)  # (N, S)
    cand = closest_on_triangles(flat, tri)  # (N, S, F, 3)
    k = ((cand - flat[..., None, :]) ** 2).sum(-1).argmin(-1)  # (N, S)
    near = cand.gather(-2, k[..., None, None].expand(*k.shape, 1, 3)).squeeze(-2)
    return torch.where((viol <= tol)[..., None], flat, near).reshape(shape)


class ActuationHull(nn.Module):
    """Convex polytope in R^3 (one segment's admissible lengths) with exact batched nearest-point projection."""

    def __init__(self, corners, dtype=torch.float64):
        super().__init__()
        pts = np.asarray(corners, dtype=np.float64).reshape(-1, 3)
        hull = ConvexHull(pts)
        keep = np.asarray(hull.vertices)
        remap = {int(old): new for new, old in enumerate(keep)}
        tri = np.vectorize(remap.__getitem__)(hull.simplices)
        self.corners = pts.tolist()
        self.register_buffer("vertices", torch.as_tensor(pts[keep], dtype=dtype))
        self.register_buffer("triangles", torch.as_tensor(tri, dtype=torch.long))

    def geometry(self, scale: torch.Tensor | None = None, dtype=None):
        """(triangles (F, 3, 3), normals (F, 3), offsets (F,)), optionally of the hull scaled per axis.

        `scale` (3,) shrinks the hull about its bounding-box centre (ShrinkingRanges). A positive axis
        scaling keeps convexity and the triangulation, so the scaled hull reuses it exactly.
        """
        v = self.vertices if dtype is None else self.vertices.to(dtype)
        if scale is not None:
            c = 0.5 * (v.amin(0) + v.amax(0))
            v = c + (v - c) * scale.to(v.dtype)
        tri = v[self.triangles]
        n, d = facet_planes(tri, v.mean(0))
        return tri, n, d

    def planes(self, scale: torch.Tensor | None = None):
        """(normals (F, 3), offsets (F,)): the facet inequalities n·q ≤ d of this (scaled) hull."""
        return self.geometry(scale)[1:]

    def violation(self, q: torch.Tensor, scale: torch.Tensor | None = None) -> torch.Tensor:
        """max_f (n_f·q − d_f): ≤ 0 inside; outside, the largest distance beyond a facet plane."""
        _, n, d = self.geometry(scale, q.dtype)
        return (q @ n.T - d).amax(-1)

    def contains(self, q: torch.Tensor, tol: float = 1e-12) -> torch.Tensor:
        return self.violation(q) <= tol

    def project(self, q: torch.Tensor, scale: torch.Tensor | None = None) -> torch.Tensor:
        """Nearest hull point for q (..., 3), identity inside; `scale` (3,) shrinks the hull first (see geometry)."""
        tri, n, d = self.geometry(scale, q.dtype)
        return project_onto_polytopes(q[..., None, :], tri[None], n[None], d[None])[..., 0, :]

    def bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Axis-aligned bounding box (lower (3,), upper (3,))."""
        return self.vertices.amin(0), self.vertices.amax(0)

    def sample(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """n points uniform inside the hull: rejection sampling in the bounding box (for reachable-set estimates)."""
        lo, hi = self.bounds()
        out, have = [], 0
        while have < n:
            u = torch.rand((max(2 * (n - have), 64), 3), generator=generator, dtype=self.vertices.dtype)
            x = lo + u * (hi - lo)
            x = x[self.contains(x, tol=0.0)]
            out.append(x)
            have += x.shape[0]
        return torch.cat(out)[:n]


def stack_geometry(hulls, scales=None, dtype=None):
    """Geometry of several hulls stacked for project_onto_polytopes: padded to the largest triangle count.

    scales: None or (S, 3) per-hull axis scalings. Padding repeats each hull's first triangle.
    """
    parts = [h.geometry(None if scales is None else scales[i], dtype) for i, h in enumerate(hulls)]
    f = max(p[0].shape[0] for p in parts)
    pad = lambda t: torch.cat([t, t[:1].expand(f - t.shape[0], *t.shape[1:])]) if t.shape[0] < f else t
    return tuple(torch.stack([pad(p[k]) for p in parts]) for k in range(3))
