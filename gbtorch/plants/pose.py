"""Effector orientation in the outcome (issue 25): coords "xyz+rot" (any position subset + rot) for 3D chains,
"xy+theta" for planar ones.

The outcome is the observed position followed by the orientation relative to a reference frame R_ref (default:
the effector's orientation at home) as a rotation vector r = log(R_ref^T R) (axis times angle, in the
reference frame; `theta` = the angle about its z axis for planar chains), multiplied by `rot_scale` metres per
radian, so that paths (6.3), weights (6.4-6.6), the LLM radius and D^X live in one metric. The measures split
it again: position error in metres, orientation error as the geodesic angle in degrees.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import torch

ROT_KINDS = ("rot", "theta")
ROT_SCALE_OF_REACH = 0.1       # default rot_scale: 0.1 x the chain's reach, metres per radian
NEAR_PI = math.radians(170)    # a goal's rotation vector at least this long is refused (the log map jumps at pi)
MAX_GOAL_ANGLE = math.pi / 2   # pose goals stay within 90 deg of the reference orientation (a continuous chart)


@dataclass(frozen=True)
class PoseLayout:
    """How a pose outcome splits: the first `npos` values are metres, the rest (3 for rot, 1 for theta) are
    rot_scale x radians."""

    npos: int
    kind: str            # "rot" | "theta"
    scale: float

    @property
    def nrot(self) -> int:
        return 3 if self.kind == "rot" else 1


def split_coords(coords: str) -> tuple[str, str | None]:
    """"xyz+rot" -> ("xyz", "rot"); "xy" -> ("xy", None). A ValueError names what is wrong."""
    if "+" not in coords:
        return coords, None
    pos, _, rot = coords.partition("+")
    if rot not in ROT_KINDS or not pos:
        raise ValueError(f"coords {coords!r}: a pose is positions + 'rot' (3D, e.g. 'xyz+rot') or + 'theta' "
                         "(planar, 'xy+theta')")
    return pos, rot


def layout_of(plant) -> PoseLayout | None:
    """The pose layout of a plant (through wrappers), None for position-only outcomes."""
    return getattr(getattr(plant, "unwrapped", plant), "pose_layout", None)


def component_names(coords: str) -> list[str]:
    """Names of the outcome's components: ["x", "y", "z", "rx", "ry", "rz"] for "xyz+rot"."""
    pos, rot = split_coords(coords)
    return list(pos) + ({"rot": ["rx", "ry", "rz"], "theta": ["theta"]}[rot] if rot else [])


# -- SO(3) -------------------------------------------------------------------------------------------------
def _vee(M: torch.Tensor) -> torch.Tensor:
    """(M - M^T) / 2 as a vector: (..., 3)."""
    return 0.5 * torch.stack((M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]), -1)


def skew(r: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(r[..., 0])
    x, y, w = r.unbind(-1)
    return torch.stack((torch.stack((z, -w, y), -1), torch.stack((w, z, -x), -1), torch.stack((-y, x, z), -1)), -2)


def exp_so3(r: torch.Tensor) -> torch.Tensor:
    """Rotation vector (..., 3) -> rotation matrix (..., 3, 3) (Rodrigues; Taylor series at small angles)."""
    t2 = (r * r).sum(-1)[..., None, None]
    small = t2 < 1e-8
    t = torch.sqrt(torch.where(small, torch.ones_like(t2), t2))
    a = torch.where(small, 1 - t2 / 6, torch.sin(t) / t)
    b = torch.where(small, 0.5 - t2 / 24, (1 - torch.cos(t)) / (t * t))
    K = skew(r)
    return torch.eye(3, dtype=r.dtype, device=r.device) + a * K + b * (K @ K)


def log_so3(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix (..., 3, 3) -> rotation vector (..., 3), angle in [0, pi]; differentiable, with finite
    gradients at the identity (theta / sin theta by its series there). Below pi it is the formula from the
    skew part, angle = atan2(|v|, (tr R - 1) / 2), accurate to float rounding up to ~170 deg; at pi itself the
    axis comes from the symmetric part."""
    v = _vee(R)
    s2 = (v * v).sum(-1, keepdim=True)
    c = ((R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1) / 2)[..., None]
    small = s2 < 1e-12
    s = torch.sqrt(torch.where(small, torch.ones_like(s2), s2))
    theta = torch.atan2(s, c)
    f = torch.where(small, 1 + s2 / 6, theta / s)          # theta / sin theta
    r = f * v
    if bool(((c < 0) & small).any()):                       # exactly (numerically) pi: axis from (R + I) / 2 = a a^T
        B = (R + torch.eye(3, dtype=R.dtype, device=R.device)) / 2
        d = torch.diagonal(B, dim1=-2, dim2=-1)
        col = torch.gather(B, -1, d.argmax(-1)[..., None, None].expand(*B.shape[:-1], 1))[..., 0]
        axis = col / col.norm(dim=-1, keepdim=True).clamp_min(1e-30)
        r = torch.where((c < 0) & small, math.pi * axis, r)
    return r


def angle_between(r1: torch.Tensor, r2: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (radians) between the rotations of rotation vectors r1, r2 (..., 3): |log(R1^T R2)|."""
    M = exp_so3(r1).transpose(-1, -2) @ exp_so3(r2)
    c = (M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2] - 1) / 2
    return torch.atan2(_vee(M).norm(dim=-1), c)


def rotvec_of_quat(q: torch.Tensor) -> torch.Tensor:
    """Quaternions (..., 4) in scalar-last order x, y, z, w (scipy's, ROS's) -> rotation vectors (the shorter
    of q and -q, so the angle is in [0, pi])."""
    q = q / q.norm(dim=-1, keepdim=True)
    q = torch.where(q[..., 3:] < 0, -q, q)
    v, w = q[..., :3], q[..., 3:]
    n = v.norm(dim=-1, keepdim=True)
    angle = 2 * torch.atan2(n, w)
    return torch.where(n > 1e-12, v * angle / n.clamp_min(1e-30), 2 * v)


# -- the outcome -----------------------------------------------------------------------------------------
def pose_outcome(R: torch.Tensor, p: torch.Tensor, ref_t: torch.Tensor, pos_idx, layout: PoseLayout) -> torch.Tensor:
    """(R (..., 3, 3), p (..., 3)) -> position coordinates `pos_idx`, then rot_scale x log(R_ref^T R) (rot) or
    rot_scale x its angle about the reference z axis (theta). ref_t = R_ref^T."""
    rel = ref_t @ R
    if layout.kind == "rot":
        rot = log_so3(rel)
    else:
        rot = torch.atan2(rel[..., 1, 0] - rel[..., 0, 1], rel[..., 0, 0] + rel[..., 1, 1])[..., None]
    pos = p if list(pos_idx) == [0, 1, 2] else p[..., list(pos_idx)]
    return torch.cat((pos, layout.scale * rot), -1)


def pose_errors(layout: PoseLayout, x: torch.Tensor, goals: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per goal, position error (metres) and the geodesic orientation error (degrees) of outcomes x against
    goals (..., n)."""
    k = layout.npos
    pos = (x[..., :k] - goals[..., :k]).norm(dim=-1)
    ra, rb = x[..., k:] / layout.scale, goals[..., k:] / layout.scale
    if layout.kind == "rot":
        ang = angle_between(rb.expand_as(ra), ra)
    else:
        d = (ra - rb)[..., 0]
        ang = torch.atan2(torch.sin(d), torch.cos(d)).abs()
    return pos, torch.rad2deg(ang)


def frames_of(plant, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Outcomes (..., n) of a pose plant -> world frames: positions (..., 3) (unobserved coordinates 0) and
    rotations R = R_ref exp(r) (..., 3, 3) (theta: about the reference z axis)."""
    lay = plant.pose_layout
    x = x.double()
    pos = torch.zeros(*x.shape[:-1], 3, dtype=torch.float64)
    pos[..., list(plant._coord_idx)] = x[..., :lay.npos]
    r = x[..., lay.npos:] / lay.scale
    if lay.kind == "theta":
        r = torch.cat((torch.zeros(*r.shape[:-1], 2, dtype=torch.float64), r), -1)
    return pos, exp_so3(torch.tensor(plant.reference, dtype=torch.float64)) @ exp_so3(r)


def check_goal_orientations(layout: PoseLayout, goals: torch.Tensor) -> None:
    """A ValueError naming the first goal whose rotation vector is near pi (the log map is ambiguous there: r and
    -r name the same rotation, and outcomes jump between them) or more than 90 deg from the reference."""
    ang = (goals[..., layout.npos:] / layout.scale).norm(dim=-1)
    for k, a in enumerate(ang.tolist()):
        if a >= NEAR_PI:
            raise ValueError(f"pose goal {k} is a rotation of {math.degrees(a):.1f} deg from the reference, near pi: "
                             "there the rotation vector jumps (r and -r name the same rotation), so outcomes nearby "
                             "are not continuous; keep goals within 90 deg of the reference orientation")
        if a > MAX_GOAL_ANGLE + 1e-9:
            raise ValueError(f"pose goal {k} is {math.degrees(a):.1f} deg from the reference orientation; pose goals "
                             "must stay within 90 deg of it (the rotation vector is a continuous chart there only)")


def goals_from_radians(layout: PoseLayout, goals: torch.Tensor) -> torch.Tensor:
    """Goals as position + rotation vector (or theta) in radians -> outcome units (rotation part x rot_scale)."""
    return torch.cat((goals[..., :layout.npos], layout.scale * goals[..., layout.npos:]), -1)


def orientation_grid(layout: PoseLayout, centre: torch.Tensor, angle: float) -> torch.Tensor:
    """Outcome-unit orientations around `centre` (the home's rotation part in outcome units): centre and
    centre composed with +-angle (radians) about each axis of the reference frame: (7, 3) for rot, (3, 1) for theta."""
    if layout.kind == "theta":
        return centre + layout.scale * torch.tensor([[0.0], [-angle], [angle]], dtype=centre.dtype)
    steps = [torch.zeros(3, dtype=torch.float64)]
    for i in range(3):
        for sgn in (-1.0, 1.0):
            e = torch.zeros(3, dtype=torch.float64)
            e[i] = sgn * angle
            steps.append(e)
    R0 = exp_so3(centre.double() / layout.scale)
    return torch.stack([layout.scale * log_so3(R0 @ exp_so3(s)) for s in steps]).to(centre.dtype)


def chain_reach_positions(position_fn, lo: torch.Tensor, hi: torch.Tensor, samples: int = 4096) -> float:
    """Half the largest extent of the positions of uniformly sampled actions (babbling.goals.chain_reach's
    estimate, seed 0, on the position part only)."""
    g = torch.Generator().manual_seed(0)
    q = lo + (hi - lo) * torch.rand(samples, lo.numel(), generator=g, dtype=lo.dtype)
    with torch.no_grad():
        x = position_fn(q)
    return float((x.max(0).values - x.min(0).values).max()) / 2


class PoseDeficitWarning(UserWarning):
    """The effector's pose cannot move in some direction at any sampled posture (e.g. a 5-DOF arm, 6-D pose)."""


def pose_deficit(plant, coords: str, postures: int = 4, tol: float = 1e-6) -> list[str]:
    """The outcome directions that the effector cannot move in at home nor at `postures` random ones: for each
    missing rank of the pose Jacobian, the name of the component that dominates its left null vector ("rz":
    rotation about the reference frame's z axis)."""
    import copy

    from .posture import position_jacobian

    plant = copy.deepcopy(plant).double() if plant.home.dtype != torch.float64 else plant    # never the caller's
    g = torch.Generator().manual_seed(0)
    lo = torch.where(torch.isfinite(plant.lower), plant.lower, plant.home - math.pi)
    hi = torch.where(torch.isfinite(plant.upper), plant.upper, plant.home + math.pi)
    q = torch.cat((plant.home[None], lo + (hi - lo) * torch.rand(postures, plant.action_dim, generator=g, dtype=lo.dtype)))
    J = position_jacobian(plant, q).double()                          # (P, n, m)
    U, S, _ = torch.linalg.svd(J)
    rank = (S > tol * S[:, :1].clamp_min(1e-30)).sum(-1)
    best = int(rank.argmax())
    r, n = int(rank[best]), J.shape[1]
    if r >= n:
        return []
    names = component_names(coords)
    return [names[int(U[best, :, k].abs().argmax())] for k in range(r, n)]


AXIS_WORDS = {"rx": "rotation about the reference frame's x axis", "ry": "rotation about its y axis",
              "rz": "rotation about its z axis", "theta": "rotation about z"}


def warn_pose_deficit(plant, coords: str) -> list[str]:
    """Warn (PoseDeficitWarning) when some outcome direction cannot be reached independently; returns the names."""
    miss = pose_deficit(plant, coords)
    if miss:
        what = ", ".join(f"{m} ({AXIS_WORDS.get(m, 'position ' + m)})" for m in miss)
        warnings.warn(f"the effector's pose ({coords}) can move in only {plant.outcome_dim - len(miss)} of "
                      f"{plant.outcome_dim} directions with {plant.action_dim} joints: it cannot reach {what} "
                      "independently of the rest; goals that need it stay out of reach (D^X reports it)",
                      PoseDeficitWarning, stacklevel=2)
    return miss
