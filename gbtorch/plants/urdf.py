"""UrdfPlant: any chain of a URDF robot as a plant (effector position, chosen coordinates).

The URDF is validated and read with yourdfpy (meshes never loaded). Forward kinematics has two
backends: "pk" (pytorch-kinematics, the reference) and "fused" (default). The fused FK cuts the chain
into groups of consecutive revolute joints about a common axis (a planar arm is one group; a 7-DOF arm
with alternating axes has one joint per group) and writes each group's transform in closed form as
constants times cos / sin of its cumulative joint angles (prismatic joints: times the joint value); the
groups are multiplied by an elementwise pairwise tree product. So a call is about ten elementwise ops
plus four per tree level, with no 4x4 batched matmul (slow for tiny matrices and B-dependent).
Actions may be any list of actuated joints of a tree; joints off the effector's branch are actions
that change nothing (thesis Sec. 5.4.3). Mimic joints follow their master as the URDF says.
"""
from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import torch

from .base import Plant

AXES = "xyz"
MOVING = ("revolute", "continuous", "prismatic")


class UrdfError(ValueError):
    """A URDF that cannot be used, with a message naming the problem."""


def _read_text(path) -> str:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"URDF file not found: {p}")
    text = p.read_text(errors="replace")
    if not text.strip():
        raise UrdfError(f"URDF file is empty: {p}")
    return text


# Kinematics needs links (names only) and joints with these children; everything else (transmission,
# gazebo, ros2_control, material, visual, collision, inertial, contact, sensors, dynamics, ...) is
# stripped: pytorch-kinematics chokes on some of it and prints "Unknown tag" for the rest.
_JOINT_KEEP = ("origin", "axis", "limit", "mimic", "parent", "child")


def kinematic_urdf(text: str) -> str:
    """The URDF reduced to links and joints (origin, axis, limit, mimic, parent, child)."""
    from lxml import etree

    try:
        root = etree.fromstring(text.encode(), parser=etree.XMLParser(remove_comments=True, recover=False))
    except etree.XMLSyntaxError as e:
        raise UrdfError(f"malformed URDF (XML error: {e})") from None
    if root.tag != "robot":
        raise UrdfError(f"not a URDF: root element is <{root.tag}>, expected <robot>")
    for el in list(root):
        if not isinstance(el.tag, str) or el.tag not in ("link", "joint"):
            root.remove(el)              # transmission, gazebo, ros2_control, material, comments, ...
        elif el.tag == "link":
            for child in list(el):       # visual, collision, inertial, contact, sensors: never needed
                el.remove(child)
        else:
            for child in list(el):
                if not isinstance(child.tag, str) or child.tag not in _JOINT_KEEP:
                    el.remove(child)     # dynamics, safety_controller, calibration, hardware, ...
    return etree.tostring(root, encoding="unicode")


def load_robot(text: str, source: str = "URDF"):
    """Parse kinematic URDF text with yourdfpy; errors name the problem."""
    import io
    import logging

    import yourdfpy

    logging.getLogger("yourdfpy").setLevel(logging.ERROR)
    try:
        robot = yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=False, load_meshes=False,
                                   build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as e:  # yourdfpy raises assorted errors on bad input
        raise UrdfError(f"malformed URDF {source}: {e}") from None
    return robot


def branch(robot, ee_link: str, source: str = "URDF"):
    """Joints from the root to `ee_link`, root first. Checks for a single root and no cycles."""
    links = [l.name for l in robot.robot.links]
    if ee_link not in links:
        raise UrdfError(f"unknown end-effector link {ee_link!r} in {source}; links are: {', '.join(links)}")
    parent_joint = {}
    for j in robot.robot.joints:
        if j.child in parent_joint:
            raise UrdfError(f"link {j.child!r} has two parent joints in {source}")
        parent_joint[j.child] = j
    unknown = sorted({n for j in robot.robot.joints for n in (j.parent, j.child) if n not in set(links)})
    if unknown:
        raise UrdfError(f"{source}: joints refer to undefined links: {', '.join(unknown)}")
    roots = [l for l in links if l not in parent_joint]
    for start in links:                       # every link must lead to a root: otherwise a cycle
        link, seen = start, set()
        while link in parent_joint:
            if link in seen:
                raise UrdfError(f"{source} has a kinematic cycle through link {link!r}")
            seen.add(link)
            link = parent_joint[link].parent
    if len(roots) != 1:
        raise UrdfError(f"{source} must have exactly one root link, found {len(roots)}: {roots}")
    chain, link, seen = [], ee_link, set()
    while link in parent_joint:
        if link in seen:
            raise UrdfError(f"{source} has a kinematic cycle through link {link!r}")
        seen.add(link)
        j = parent_joint[link]
        chain.append(j)
        link = j.parent
    return chain[::-1]


def check_joints(joints, source: str = "URDF") -> None:
    """UrdfError naming the first joint that kinematics cannot use: an axis of zero length or with NaN/inf,
    a non-finite origin, non-finite limits, lower > upper, or a non-finite mimic multiplier/offset."""
    for j in joints:
        if j.origin is not None and not np.isfinite(np.asarray(j.origin, dtype=float)).all():
            raise UrdfError(f"joint {j.name!r} in {source}: its <origin> has NaN or inf")
        if j.type not in MOVING:
            continue
        if j.axis is not None:
            axis = np.asarray(j.axis, dtype=float)
            if not np.isfinite(axis).all():
                raise UrdfError(f"joint {j.name!r} in {source}: <axis xyz> has NaN or inf: {axis.tolist()}")
            if np.linalg.norm(axis) < 1e-12:
                raise UrdfError(f"joint {j.name!r} in {source}: <axis xyz=\"0 0 0\"> has zero length; give the "
                                "direction it turns or slides about, e.g. xyz=\"0 0 1\"")
        lim = j.limit
        if lim is not None and j.type != "continuous":
            for what in ("lower", "upper"):
                v = getattr(lim, what)
                if v is not None and not math.isfinite(float(v)):
                    raise UrdfError(f"joint {j.name!r} in {source}: <limit {what}> is {float(v)}; limits must be "
                                    "finite (use a continuous joint for an unlimited one)")
            if lim.lower is not None and lim.upper is not None and float(lim.lower) > float(lim.upper):
                raise UrdfError(f"joint {j.name!r} in {source}: <limit> has lower {float(lim.lower):.6g} > "
                                f"upper {float(lim.upper):.6g}")
        if j.mimic is not None:
            for what in ("multiplier", "offset"):
                v = getattr(j.mimic, what)
                if v is not None and not math.isfinite(float(v)):
                    raise UrdfError(f"joint {j.name!r} in {source}: <mimic {what}> is {float(v)}")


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


def joint_groups(chain, index_of):
    """The chain Pre_1 M_1(theta_1) ... Pre_J M_J(theta_J) End cut into groups of consecutive revolute joints
    with a common axis a whose origins in between rotate only about a (a planar arm is one group).

    Within a group, Pre_k = Trans(t_k) Rot(a, alpha_k) for k > first, and Rot(a, u) Trans(t) = Trans(R(a, u) t)
    Rot(a, u) gives the closed form  Pre_first Trans(sum_k R(a, phi_{k-1}) t_k) Rot(a, phi_last)  with the
    cumulative angles phi_k = phi_{k-1} + alpha_k + theta_k. Prismatic joints are groups of one.
    Returns (groups, end): each group a dict(pre=4x4, axis, prismatic, joints=[(src, alpha, t_after)]), where
    t_after is the translation up to the next joint of the group (None for the group's last joint), and
    end the fixed transform after the last moving joint."""
    pre = np.eye(4)
    groups = []
    for j in chain:
        pre = pre @ (j.origin if j.origin is not None else np.eye(4))
        if j.type not in MOVING:
            continue
        axis = _unit(j.axis if j.axis is not None else (1.0, 0.0, 0.0))
        prismatic = j.type == "prismatic"
        last = groups[-1] if groups else None
        alpha = None
        if last is not None and not prismatic and not last["prismatic"] and np.allclose(axis, last["axis"], atol=1e-12):
            alpha = _angle_about(axis, pre[:3, :3])
        if alpha is None:
            groups.append(dict(pre=pre, axis=axis, prismatic=prismatic, joints=[(index_of(j.name), 0.0)], after=[]))
        else:
            last["joints"].append((index_of(j.name), alpha))
            last["after"].append(pre[:3, 3].copy())
        pre = np.eye(4)
    return groups, pre


def group_constants(groups, end: np.ndarray, rows):
    """Linear form of every group's transform in its features f = (cos phi_j, sin phi_j[, phi_j]) (j over the
    group's joints, padded to Jmax): T_g = const_g + sum_f coef_g[:, f] f (flattened 4x4, entries `rows`).
    The last group carries the effector point as its translation and zero rotation, so the product of all
    groups has the effector position as its translation column. Returns const (G, R), coef (G, R, F)."""
    jmax = max(len(g["joints"]) for g in groups)
    prismatic = any(g["prismatic"] for g in groups)
    F = (3 if prismatic else 2) * jmax
    G = len(groups)
    const = np.zeros((G, 4, 4))
    coef = np.zeros((G, 4, 4, F))
    e_pt = end[:3, 3]
    for gi, g in enumerate(groups):
        Rp, tp, a = g["pre"][:3, :3], g["pre"][:3, 3], g["axis"]
        is_last = gi == G - 1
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


class UrdfPlant(Plant):
    """Effector position of `ee_link` (coordinates `coords`, a subset of "xyz") as a function of `joints`."""

    def __init__(self, urdf, ee_link: str, coords: str = "xyz", joints=None, home=None, lower=None, upper=None,
                 backend: str = "fused", normalize: bool = False, dtype=torch.float32):
        if isinstance(urdf, str) and urdf.lstrip().startswith("<"):
            text, self.source = urdf, "<string>"
        else:
            if not Path(urdf).is_file():
                from .robots import resolve_urdf   # a shipped robot's short name ("ur5", "panda", ...)

                urdf = resolve_urdf(urdf)
            self.source = str(urdf)
            text = _read_text(urdf)
        kin = kinematic_urdf(text)
        robot = load_robot(kin, self.source)
        chain = branch(robot, ee_link, self.source)
        if not coords or any(c not in AXES for c in coords) or len(set(coords)) != len(coords):
            raise UrdfError(f"coords must be a non-empty subset of 'xyz' without repeats, got {coords!r}")
        jmap = {j.name: j for j in robot.robot.joints}
        actuated = [j.name for j in robot.robot.joints if j.type in MOVING and j.mimic is None]
        on_branch = [j.name for j in chain if j.type in MOVING and j.mimic is None]
        if joints is None:
            joints = on_branch
        joints = list(joints)
        for name in joints:
            if name not in jmap:
                raise UrdfError(f"unknown joint {name!r} in {self.source}; actuated joints: {', '.join(actuated)}")
            if jmap[name].type not in MOVING or jmap[name].mimic is not None:
                raise UrdfError(f"joint {name!r} is not an actuated joint (type {jmap[name].type}"
                                f"{', mimic' if jmap[name].mimic is not None else ''})")
        if len(set(joints)) != len(joints):
            raise UrdfError("joints list has duplicates")
        if not joints:
            raise UrdfError(f"no actuated joints between the root and {ee_link!r}")
        used = {j.name for j in chain} | set(joints)
        check_joints([j for j in robot.robot.joints if j.name in used], self.source)
        lo, hi = [], []
        for name in joints:
            j = jmap[name]
            lim = j.limit
            if j.type == "continuous" or lim is None or lim.lower is None or lim.upper is None or lim.lower >= lim.upper:
                lo.append(-math.inf); hi.append(math.inf)
            else:
                lo.append(float(lim.lower)); hi.append(float(lim.upper))
        lo = lo if lower is None else [float(v) for v in lower]
        hi = hi if upper is None else [float(v) for v in upper]
        if len(lo) != len(joints) or len(hi) != len(joints):
            raise UrdfError(f"lower/upper need one value per action joint ({len(joints)}), got {len(lo)} and {len(hi)}")
        if any(math.isnan(v) for v in lo + hi):
            raise UrdfError("lower/upper must be numbers, got NaN")
        if any(not a < b for a, b in zip(lo, hi)):
            bad = [n for n, a, b in zip(joints, lo, hi) if not a < b]
            raise UrdfError(f"joint limits must have lower < upper; not so for {', '.join(bad)}")
        if home is None:
            home = [0.0 if not (math.isfinite(a) and math.isfinite(b)) else min(max(0.0, a), b) for a, b in zip(lo, hi)]
        home = [float(v) for v in home]
        if len(home) != len(joints):
            raise UrdfError(f"home posture has {len(home)} values, the plant has {len(joints)} action joints: "
                            f"{', '.join(joints)}")
        out = [f"{n}={h:.4g} not in [{a:.4g}, {b:.4g}]" for n, h, a, b in zip(joints, home, lo, hi) if not a <= h <= b]
        if out:
            raise UrdfError(f"home posture outside the joint limits: {'; '.join(out)}")
        # Thesis Sec. 5.4.3: actions normalised to [-1, 1] by the joint limits, q = centre + half * a.
        # Folded into the joint selection matrix below, so it costs nothing per call.
        self.normalize = bool(normalize)
        self.joint_lower, self.joint_upper, self.joint_home = list(lo), list(hi), list(home)
        if self.normalize:
            inf = [n for n, a, b in zip(joints, lo, hi) if not (math.isfinite(a) and math.isfinite(b))]
            if inf:
                raise UrdfError(f"normalize needs finite limits; give lower/upper for {', '.join(inf)}")
            centre = [(a + b) / 2 for a, b in zip(lo, hi)]
            half = [(b - a) / 2 for a, b in zip(lo, hi)]
            home = [(h - c) / r for h, c, r in zip(home, centre, half)]
            lo, hi = [-1.0] * len(joints), [1.0] * len(joints)
        else:
            centre, half = [0.0] * len(joints), [1.0] * len(joints)
        super().__init__(len(joints), len(coords), home, lo, hi, dtype)
        self.ee_link, self.coords, self.joints, self.backend = ee_link, coords, joints, backend
        self.register_buffer("_centre", torch.tensor(centre, dtype=dtype))
        self.register_buffer("_half", torch.tensor(half, dtype=dtype))
        self.text_hash = hashlib.sha256(text.encode()).hexdigest()
        self._coord_idx = [AXES.index(c) for c in coords]

        def index_of(name):
            j = jmap[name]
            mult, off = 1.0, 0.0
            while j.mimic is not None:  # value = multiplier * master + offset, followed to the actuated master
                m_, o_ = j.mimic.multiplier, j.mimic.offset
                m_ = 1.0 if m_ is None else float(m_)
                o_ = 0.0 if o_ is None else float(o_)
                mult, off = mult * m_, off + mult * o_
                j = jmap[j.mimic.joint]
            return (joints.index(j.name) if j.name in joints else -1, mult, off)

        groups, end = joint_groups(chain, index_of)
        self._branch_names = [j.name for j in chain if j.type in MOVING]
        self._nj = len(self._branch_names)
        self._build_fused(groups, end, len(joints), dtype)
        self._kin_text = kin
        self._pk = None
        if backend not in ("fused", "pk"):
            raise ValueError(f"backend must be 'fused' or 'pk', got {backend!r}")
        if backend == "pk":
            self._build_pk()

    def _build_pk(self):
        import pytorch_kinematics as pk

        chain = pk.build_serial_chain_from_urdf(self._kin_text, self.ee_link)
        self._pk = chain.to(dtype=self.home.dtype, device=self.home.device)
        order = [j for j in self._branch_names]
        self._pk_idx = [order.index(n) for n in chain.get_joint_parameter_names()]

    # FK constants are derived from the URDF, never state: not in state_dict (persistent=False), and the
    # buffers of the earlier 4x4 formulation that older checkpoints carry are dropped on load.
    _LEGACY_KEYS = ("_sel", "_offset", "_c0", "_c1", "_c2", "_c3", "_end")

    def _build_fused(self, groups, end, m: int, dtype) -> None:
        """Constants of the fused FK: the padded joint-value map (actions -> theta + alpha per group slot,
        normalisation folded in), the group constants (group_constants) and the branch-value map."""
        G = len(groups)
        rows = [4 * c + 3 for c in self._coord_idx] if G == 1 else list(range(16))
        const, coef, jmax, prismatic = group_constants(groups, end, rows)
        gp = 1 << max(0, (G - 1).bit_length()) if G > 1 else 1      # tree_product wants a power of two
        if gp > G:                                                   # identity groups after the last
            const = np.concatenate((const, np.tile(np.eye(4).reshape(1, 16), (gp - G, 1))))
            coef = np.concatenate((coef, np.zeros((gp - G, *coef.shape[1:]))))
        sel = np.zeros((m, gp * jmax))
        offset = np.zeros(gp * jmax)
        bsel, boff = np.zeros((m, self._nj)), np.zeros(self._nj)
        i = 0
        for gi, g in enumerate(groups):
            for k, ((a, mult, off), alpha) in enumerate(g["joints"]):
                col = gi * jmax + k
                if a >= 0:
                    sel[a, col] = bsel[a, i] = mult
                offset[col], boff[i] = off + alpha, off
                i += 1
        centre, half = self._centre.double().numpy(), self._half.double().numpy()
        offset, boff = offset + centre @ sel, boff + centre @ bsel      # theta = (centre + half a) sel + offset
        sel, bsel = half[:, None] * sel, half[:, None] * bsel
        as_t = lambda v: torch.as_tensor(v, dtype=dtype)  # noqa: E731
        if gp == 1:
            const, coef = const[0], coef[0]                          # (R,), (R, F)
        else:                    # components first, batch last: const (16, G, 1), coef (16, G, F, 1)
            const, coef = const.T[:, :, None], coef.transpose(1, 0, 2)[..., None]
            sel, offset = sel.T, offset[:, None]                     # theta^T = sel^T q^T + offset, (G Jmax, N)
        # the common planar case: theta = q itself, no matmul
        self._theta_is_q = sel.shape == (m, m) and np.array_equal(sel, np.eye(m)) and not offset.any()
        self.register_buffer("_fk_sel", as_t(sel), persistent=False)
        self.register_buffer("_fk_offset", as_t(offset), persistent=False)
        self.register_buffer("_fk_const", as_t(const), persistent=False)   # G = 1: (R,); else (16, G, 1)
        self.register_buffer("_fk_coef", as_t(coef), persistent=False)     # G = 1: (R, F); else (16, G, F, 1)
        self.register_buffer("_branch_sel", as_t(bsel), persistent=False)
        self.register_buffer("_branch_offset", as_t(boff), persistent=False)
        if gp > 1 and jmax == 1:                                     # one buffer per feature, (16, G, 1) each
            for i, c in enumerate(self._fk_coef.unbind(2)):
                self.register_buffer(f"_fk_coef{i}", c.contiguous(), persistent=False)
        self._groups, self._jmax, self._fk_prismatic = gp, jmax, prismatic
        self._fk_has_offset = bool(offset.any())
        self._fk_has_const = bool(const.any())

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        for k in self._LEGACY_KEYS:
            state_dict.pop(prefix + k, None)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def branch_values(self, q: torch.Tensor) -> torch.Tensor:
        """Values of the moving joints on the effector's branch in chain order, (..., J)."""
        return q @ self._branch_sel + self._branch_offset

    @property
    def off_branch(self) -> list[int]:
        """Indices of the actions whose joints are off the effector's branch: real actions that change
        nothing (thesis Sec. 5.4.3), e.g. a humanoid's other arm and head when reaching with one hand."""
        on = set(self._branch_names)
        return [i for i, j in enumerate(self.joints) if j not in on]

    def to_joint(self, q: torch.Tensor) -> torch.Tensor:
        """Actions -> joint values in URDF units (radians, metres); the identity unless normalize."""
        return self._centre + self._half * q if self.normalize else q

    def from_joint(self, theta: torch.Tensor) -> torch.Tensor:
        """Joint values in URDF units -> actions."""
        return (theta - self._centre) / self._half if self.normalize else theta

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """Effector coordinates (..., n) for actions (..., m): group transforms in closed form from cumulative
        angles (joint_groups, group_constants), multiplied by tree_product when there is more than one group.
        Joint values are q @ sel + offset with one product per entry (exact, so no B-dependent rounding)."""
        if self.backend == "pk":
            return self._forward_pk(q)
        batch, n = q.shape[:-1], len(self._coord_idx)
        if q.dim() != 2:
            q = q.reshape(-1, q.shape[-1])
        if self._groups == 1:            # one group (planar arms): rows are the observed coordinates, (N, R, F)
            th = q if self._theta_is_q else q @ self._fk_sel + self._fk_offset
            phi = th.cumsum(-1)                                                     # phi_k (N, Jmax)
            feats = (phi.cos(), phi.sin(), phi) if self._fk_prismatic else (phi.cos(), phi.sin())
            t = torch.linalg.vecdot(torch.cat(feats, -1).unsqueeze(-2), self._fk_coef)    # sum over F
            if self._fk_has_const:
                t = t + self._fk_const
            return t if len(batch) == 1 else t.reshape(*batch, n)
        th = torch.mm(self._fk_sel, q.t())
        if self._fk_has_offset:
            th = th + self._fk_offset                                              # (G Jmax, N)
        if self._jmax == 1:              # const + sum_f coef_f feat_f, one addcmul per feature: (16, G, N)
            feats = (th.cos(), th.sin(), th) if self._fk_prismatic else (th.cos(), th.sin())
            c = self._buffers
            t = torch.addcmul(self._fk_const, c["_fk_coef0"], feats[0])
            for i in range(1, len(feats)):
                t = t.addcmul_(c[f"_fk_coef{i}"], feats[i])
        else:                            # features (G, F, N), summed over the middle F axis
            phi = th.reshape(self._groups, self._jmax, -1).cumsum(1)
            feats = (phi.cos(), phi.sin(), phi) if self._fk_prismatic else (phi.cos(), phi.sin())
            t = (torch.cat(feats, 1) * self._fk_coef).sum(2) + self._fk_const
        p = tree_product(t.reshape(4, 4, self._groups, -1))                          # (4, 4, N)
        p = p[:3, 3] if self._coord_idx == [0, 1, 2] else p[self._coord_idx, 3]
        return p.t().contiguous().reshape(*batch, n)

    def _forward_pk(self, q: torch.Tensor) -> torch.Tensor:
        th = self.branch_values(q)
        shape = th.shape[:-1]
        th = th[..., self._pk_idx]
        m = self._pk.forward_kinematics(th.reshape(-1, th.shape[-1])).get_matrix()
        return m[:, self._coord_idx, 3].reshape(*shape, len(self._coord_idx))

    def describe(self) -> dict:
        return {"type": "urdf", "urdf": self.source if self.source != "<string>" else None,
                "sha256": self.text_hash, "ee": self.ee_link, "coords": self.coords, "joints": self.joints,
                "home": self.joint_home, "lower": self.joint_lower, "upper": self.joint_upper,
                "normalize": self.normalize, "backend": self.backend}
