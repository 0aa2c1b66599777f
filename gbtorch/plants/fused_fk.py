"""Fused forward kinematics of a URDF chain: pure functions from the parsed chain to constants, and from
constants and actions to the effector.

The chain is cut into groups of consecutive revolute joints about a common axis (a planar arm is one group;
a 7-DOF arm with alternating axes has one joint per group); each group's transform is written in closed form
as constants times cos / sin of its cumulative joint angles (prismatic joints: times the joint value), and
the groups are multiplied by an elementwise pairwise tree product of their affine top rows [R | t] (the
bottom row 0 0 0 1 is implicit: 36 products per pair instead of 64, and the last level forms only the
translation). So a call is about ten elementwise ops plus three per tree level, with no 4x4 batched matmul
(slow for tiny matrices and B-dependent).
`link_positions` is the plain frame-by-frame product for every link of the chain (plots, not the hot path).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

MOVING = ("revolute", "continuous", "prismatic")


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _skew(a: np.ndarray) -> np.ndarray:
    x, y, z = a
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _angle_about(axis: np.ndarray, R: np.ndarray, tol: float = 1e-9):
    """alpha if the rotation R is Rot(axis, alpha) (Rodrigues), else None."""
    u = np.cross(axis, np.eye(3)[int(np.argmin(np.abs(axis)))])
    u /= np.linalg.norm(u)
    Ru = R @ u
    alpha = math.atan2(axis @ np.cross(u, Ru), u @ Ru)
    K = _skew(axis)
    ok = np.allclose(np.eye(3) + math.sin(alpha) * K + (1 - math.cos(alpha)) * K @ K, R, atol=tol, rtol=0)
    return alpha if ok else None


def joint_groups(chain, sources):
    """The chain Pre_1 M_1(theta_1) ... Pre_J M_J(theta_J) End cut into groups of consecutive revolute joints
    with a common axis a whose origins in between rotate only about a (a planar arm is one group).

    Within a group, Pre_k = Trans(t_k) Rot(a, alpha_k) for k > first, and Rot(a, u) Trans(t) = Trans(R(a, u) t)
    Rot(a, u) gives the closed form  Pre_first Trans(sum_k R(a, phi_{k-1}) t_k) Rot(a, phi_last)  with the
    cumulative angles phi_k = phi_{k-1} + alpha_k + theta_k. Prismatic joints are groups of one.
    `sources` holds, per moving joint in chain order, (action index or -1, multiplier, offset) (mimic joints).
    Returns (groups, end): each group a dict(pre=4x4, axis, prismatic, joints=[(source, alpha)], after), where
    after[k] is the translation from the group's joint k to joint k + 1, and end the fixed transform after
    the last moving joint."""
    pre = np.eye(4)
    groups = []
    sources = iter(sources)
    for j in chain:
        pre = pre @ (j.origin if j.origin is not None else np.eye(4))
        if j.type not in MOVING:
            continue
        src = next(sources)
        axis = _unit(j.axis if j.axis is not None else (1.0, 0.0, 0.0))
        prismatic = j.type == "prismatic"
        last = groups[-1] if groups else None
        alpha = None
        if last is not None and not prismatic and not last["prismatic"] and np.allclose(axis, last["axis"], atol=1e-12):
            alpha = _angle_about(axis, pre[:3, :3])
        if alpha is None:
            groups.append({"pre": pre, "axis": axis, "prismatic": prismatic, "joints": [(src, 0.0)], "after": []})
        else:
            last["joints"].append((src, alpha))
            last["after"].append(pre[:3, 3].copy())
        pre = np.eye(4)
    return groups, pre


def group_constants(groups, end: np.ndarray, rows, keep_rotation: bool = False):
    """Linear form of every group's transform in its features f = (cos phi_j, sin phi_j[, phi_j]) (j over the
    group's joints, padded to Jmax): T_g = const_g + sum_f coef_g[:, f] f (flattened 4x4, entries `rows`).
    The last group carries the effector point as its translation and zero rotation, so the product of all
    groups has the effector position as its translation column (with keep_rotation, the last group keeps its
    rotation too, for a pose: fused_constants(pose=True)). Returns const (G, R), coef (G, R, F)."""
    jmax = max(len(g["joints"]) for g in groups)
    prismatic = any(g["prismatic"] for g in groups)
    F = (3 if prismatic else 2) * jmax
    G = len(groups)
    const = np.zeros((G, 4, 4))
    coef = np.zeros((G, 4, 4, F))
    e_pt = end[:3, 3]
    for gi, g in enumerate(groups):
        Rp, tp, a = g["pre"][:3, :3], g["pre"][:3, 3], g["axis"]
        is_last = gi == G - 1 and not keep_rotation
        const[gi, 3, 3] = 1.0
        const[gi, :3, 3] = tp
        nj = len(g["joints"])
        if g["prismatic"]:                                   # Pre Trans(a theta) [End]
            if not is_last:
                const[gi, :3, :3] = Rp
            else:
                const[gi, :3, 3] += Rp @ e_pt
            coef[gi, :3, 3, 2 * jmax] = Rp @ a
            continue
        aa = np.outer(a, a)
        if not is_last:                                      # Rp R(a, phi_last) = Rp (aa^T + cos (I - aa^T) + sin [a]x)
            const[gi, :3, :3] = Rp @ aa
            coef[gi, :3, :3, nj - 1] = Rp @ (np.eye(3) - aa)
            coef[gi, :3, :3, jmax + nj - 1] = Rp @ _skew(a)
        after = list(g["after"]) + [e_pt if is_last else np.zeros(3)]
        for k, s in enumerate(after):                        # Rp R(a, phi_k) s, Rodrigues
            par = (a @ s) * a
            const[gi, :3, 3] += Rp @ par
            coef[gi, :3, 3, k] = Rp @ (s - par)
            coef[gi, :3, 3, jmax + k] = Rp @ np.cross(a, s)
    const = const.reshape(G, 16)[:, rows]
    coef = coef.reshape(G, 16, F)[:, rows]
    return const, coef, jmax, prismatic


def tree_product(t: torch.Tensor) -> torch.Tensor:
    """Ordered product T_1 ... T_G of 4x4 transforms stored components first and batch last, (4, 4, G, N),
    G a power of two, by pairwise reduction written elementwise: per level one broadcast product A_ik B_kj
    and a sum over k, an outer axis above long contiguous rows of N (a sum over a tiny innermost axis or a
    batched matmul of 4x4 matrices is 10-50x slower on CPU). No matmul, so each trial's result is the same
    bits whatever N is (tests/test_planar_urdf.py). Returns (4, 4, N)."""
    while t.shape[2] > 1:
        t = (t[:, :, None, 0::2] * t[None, :, :, 1::2]).sum(1)
    return t[:, :, 0]


def affine_tree_position(t: torch.Tensor) -> torch.Tensor:
    """Translation of the ordered product T_1 ... T_G of affine transforms given by their top rows [R | t],
    components first and batch last, (3, 4, G, N) contiguous, G a power of two >= 2. Per level the neighbours
    multiply as [R_a | t_a] [R_b | t_b] = [R_a R_b | R_a t_b + t_a], one broadcast product and a sum over an
    outer axis plus the translation (the same sums in the same order as tree_product's 4x4 ones, so the same
    bits); the last level forms only R_a t_b + t_a. No matmul: trial b's result does not depend on N. (3, N)."""
    while t.shape[2] > 2:
        a, b = t.view(3, 4, t.shape[2] // 2, 2, -1).unbind(3)                    # groups 0, 2, ... and 1, 3, ...
        u = (a[:, :3, None] * b[None]).sum(1)                                     # R_a [R_b | t_b]
        u.select(1, 3).add_(a.select(1, 3))                                       # + t_a
        t = u
    a, b = t.unbind(2)
    return (a[:, :3] * b[None, :, 3]).sum(1) + a[:, 3]


@dataclass(frozen=True)
class FusedLayout:
    """The static shape of a fused FK: group count (a power of two), joints per group, which features."""

    groups: int
    jmax: int
    prismatic: bool
    theta_is_q: bool        # joint values are the actions themselves (the common planar case): no matmul
    has_offset: bool
    has_const: bool
    coord_idx: tuple        # observed coordinates, indices into xyz
    pose: bool = False      # constants of the whole effector frame (fused_pose), not only its position


def fused_constants(groups, end, m: int, centre, half, coord_idx, dtype, pose: bool = False):
    """Constants of the fused FK for m actions: the padded joint-value map (actions -> theta + alpha per group
    slot, normalisation q = centre + half a folded in), the group constants (group_constants) and the map to
    the branch's joint values. Returns ({buffer name: tensor}, FusedLayout). With `pose`, the effector's whole
    frame: every group keeps its rotation and `end` is one more, constant group (fused_pose)."""
    G = len(groups)
    nj = sum(len(g["joints"]) for g in groups)
    rows = [4 * c + 3 for c in coord_idx] if G == 1 and not pose else list(range(16))
    const, coef, jmax, prismatic = group_constants(groups, np.eye(4) if pose else end, rows, keep_rotation=pose)
    if pose:
        const = np.concatenate((const, np.asarray(end, dtype=float).reshape(1, 16)))
        coef = np.concatenate((coef, np.zeros((1, *coef.shape[1:]))))
        G += 1
    gp = 1 << max(0, (G - 1).bit_length()) if G > 1 else 1      # tree_product wants a power of two
    if gp > G:                                                   # identity groups after the last
        const = np.concatenate((const, np.tile(np.eye(4).reshape(1, 16), (gp - G, 1))))
        coef = np.concatenate((coef, np.zeros((gp - G, *coef.shape[1:]))))
    sel = np.zeros((m, gp * jmax))
    offset = np.zeros(gp * jmax)
    bsel, boff = np.zeros((m, nj)), np.zeros(nj)
    i = 0
    for gi, g in enumerate(groups):
        for k, ((a, mult, off), alpha) in enumerate(g["joints"]):
            col = gi * jmax + k
            if a >= 0:
                sel[a, col] = bsel[a, i] = mult
            offset[col], boff[i] = off + alpha, off
            i += 1
    centre, half = np.asarray(centre, dtype=float), np.asarray(half, dtype=float)
    offset, boff = offset + centre @ sel, boff + centre @ bsel      # theta = (centre + half a) sel + offset
    sel, bsel = half[:, None] * sel, half[:, None] * bsel
    if gp == 1:
        const, coef = const[0], coef[0]                          # (R,), (R, F)
    else:                    # affine top rows, components first, batch last: const (12, G, 1), coef (12, G, F, 1)
        const, coef = const.T[:12, :, None], coef.transpose(1, 0, 2)[:12, ..., None]
        sel, offset = sel.T, offset[:, None]                     # theta^T = sel^T q^T + offset, (G Jmax, N)
    theta_is_q = sel.shape == (m, m) and np.array_equal(sel, np.eye(m)) and not offset.any()
    tensors = {"_fk_sel": sel, "_fk_offset": offset,
               "_fk_const": const,                               # G = 1: (R,); else (12, G, 1)
               "_fk_coef": coef,                                 # G = 1: (R, F); else (12, G, F, 1)
               "_branch_sel": bsel, "_branch_offset": boff}
    tensors = {k: torch.as_tensor(v, dtype=dtype) for k, v in tensors.items()}
    if gp > 1 and jmax == 1:                                     # one tensor per feature, (12, G, 1) each
        for f, c in enumerate(tensors["_fk_coef"].unbind(2)):
            tensors[f"_fk_coef{f}"] = c.contiguous()
    layout = FusedLayout(gp, jmax, prismatic, theta_is_q, bool(offset.any()), bool(const.any()), tuple(coord_idx), pose)
    return tensors, layout


def fused_forward(q: torch.Tensor, c, L: FusedLayout) -> torch.Tensor:
    """Effector coordinates (..., n) for actions (..., m) from the constants `c` (fused_constants' names ->
    tensors, e.g. a plant's buffers): group transforms in closed form from cumulative angles, multiplied by
    tree_product when there is more than one group. Joint values are q @ sel + offset with one product per
    entry (exact, so no B-dependent rounding)."""
    batch, n = q.shape[:-1], len(L.coord_idx)
    if q.dim() != 2:
        q = q.reshape(-1, q.shape[-1])
    if L.groups == 1:                # one group (planar arms): rows are the observed coordinates, (N, R, F)
        th = q if L.theta_is_q else q @ c["_fk_sel"] + c["_fk_offset"]
        phi = th.cumsum(-1)                                                         # phi_k (N, Jmax)
        feats = (phi.cos(), phi.sin(), phi) if L.prismatic else (phi.cos(), phi.sin())
        t = torch.linalg.vecdot(torch.cat(feats, -1).unsqueeze(-2), c["_fk_coef"])   # sum over F
        if L.has_const:
            t = t + c["_fk_const"]
        return t if len(batch) == 1 else t.reshape(*batch, n)
    t = group_rows(q, c, L)
    p = affine_tree_position(t.view(3, 4, L.groups, -1))                           # (3, N)
    p = p if L.coord_idx == (0, 1, 2) else p[list(L.coord_idx)]
    return p.t().contiguous().reshape(*batch, n)


def group_rows(q: torch.Tensor, c, L: FusedLayout) -> torch.Tensor:
    """The affine top rows of every group's transform for actions q (N, m), components first: (12, G, N)."""
    th = torch.mm(c["_fk_sel"], q.t())
    if L.has_offset:
        th = th + c["_fk_offset"]                                                  # (G Jmax, N)
    if L.jmax == 1:                  # const + sum_f coef_f feat_f, one addcmul per feature: (12, G, N)
        feats = (th.cos(), th.sin(), th) if L.prismatic else (th.cos(), th.sin())
        t = torch.mul(c["_fk_coef0"], feats[0]).add_(c["_fk_const"])             # = addcmul, whose vectorised
        for i in range(1, len(feats)):                                            # loop takes one broadcast input
            t = t.addcmul_(c[f"_fk_coef{i}"], feats[i])
    else:                            # features (G, F, N), summed over the middle F axis
        phi = th.reshape(L.groups, L.jmax, -1).cumsum(1)
        feats = (phi.cos(), phi.sin(), phi) if L.prismatic else (phi.cos(), phi.sin())
        t = (torch.cat(feats, 1) * c["_fk_coef"]).sum(2) + c["_fk_const"]
    return t


def fused_pose(q: torch.Tensor, c, L: FusedLayout) -> tuple[torch.Tensor, torch.Tensor]:
    """The effector frame for actions (..., m) from pose constants (fused_constants(pose=True)): rotation
    (..., 3, 3) and position (..., 3), by the affine tree product of all groups' top rows (elementwise, so
    trial b's bits do not depend on the batch)."""
    batch = q.shape[:-1]
    t = group_rows(q.reshape(-1, q.shape[-1]), c, L).view(3, 4, L.groups, -1)
    while t.shape[2] > 1:
        a, b = t.view(3, 4, t.shape[2] // 2, 2, -1).unbind(3)
        u = (a[:, :3, None] * b[None]).sum(1)
        u.select(1, 3).add_(a.select(1, 3))
        t = u
    f = t[:, :, 0].permute(2, 0, 1)                                                 # (N, 3, 4)
    return f[..., :3].reshape(*batch, 3, 3), f[..., 3].reshape(*batch, 3)


FIXED, REVOLUTE, PRISMATIC = 0, 1, 2


def chain_frames(chain) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Per joint of the chain (root first): origin (J, 4, 4), unit axis (J, 3) and kind (FIXED, REVOLUTE, PRISMATIC)."""
    origins = np.stack([np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=float) for j in chain])
    # a fixed joint's axis is never used, and URDFs give it as 0 0 0 (tiago, icub): (1, 0, 0) there, not 0/0
    axes = np.stack([_unit(j.axis if j.type in MOVING and j.axis is not None else (1.0, 0.0, 0.0)) for j in chain])
    kinds = [PRISMATIC if j.type == "prismatic" else REVOLUTE if j.type in MOVING else FIXED for j in chain]
    return origins, axes, kinds


def link_positions(theta: torch.Tensor, origins: torch.Tensor, axes: torch.Tensor, kinds) -> torch.Tensor:
    """Positions (..., J + 1, 3) of the root link and of every joint's child link, root first, for the values
    theta (..., moving joints) of the moving joints in chain order: frame_child = frame_parent Origin M(theta),
    M = Rot(a, theta) (Rodrigues: I + sin theta [a]x + (1 - cos theta) [a]x^2) or Trans(a theta)."""
    batch = theta.shape[:-1]
    R = torch.eye(3, dtype=theta.dtype, device=theta.device).expand(*batch, 3, 3)
    p = theta.new_zeros(*batch, 3)
    pts, k = [p], 0
    for o, a, kind in zip(origins, axes, kinds):
        p = p + R @ o[:3, 3]
        R = R @ o[:3, :3]
        if kind == PRISMATIC:
            p = p + (R @ a) * theta[..., k, None]
        elif kind == REVOLUTE:
            K = torch.zeros(3, 3, dtype=a.dtype, device=a.device)
            K[0, 1], K[0, 2], K[1, 2] = -a[2], a[1], -a[0]
            K = K - K.T
            s, c = theta[..., k].sin()[..., None, None], theta[..., k].cos()[..., None, None]
            R = R @ (torch.eye(3, dtype=a.dtype, device=a.device) + s * K + (1 - c) * (K @ K))
        k += kind != FIXED
        pts.append(p)
    return torch.stack(pts, -2)
