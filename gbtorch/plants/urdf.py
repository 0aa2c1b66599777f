"""UrdfPlant: any chain of a URDF robot as a plant (effector position, chosen coordinates).

The URDF is validated and read with yourdfpy (meshes never loaded). Forward kinematics has two
backends: "pk" (pytorch-kinematics, the reference) and "fused" (default): every moving joint's
transform is written as C0 + a(q) C1 + b(q) C2 with constant 4x4 matrices (Rodrigues for revolute,
a = sin q, b = 1 - cos q; prismatic, a = q), all joints are built in one batched op and multiplied by
a pairwise tree reduction, so a call costs O(log m) small ops instead of O(m) pytorch-kinematics ops.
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


def _skew4(axis: np.ndarray) -> np.ndarray:
    k = np.zeros((4, 4))
    x, y, z = axis
    k[:3, :3] = [[0, -z, y], [z, 0, -x], [-y, x, 0]]
    return k


def fused_constants(chain, index_of: dict):
    """Per moving joint on the chain: (C0, C1, C2) stacked (J, 3, 4, 4), its type flag, source map and the
    fixed end transform. `index_of(name)` -> (action index, multiplier, offset) for each moving joint."""
    pre = np.eye(4)
    consts, revolute, src = [], [], []
    for j in chain:
        pre = pre @ (j.origin if j.origin is not None else np.eye(4))
        if j.type not in MOVING:
            continue
        axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=float)
        axis = axis / np.linalg.norm(axis)
        if j.type == "prismatic":
            t = np.zeros((4, 4))
            t[:3, 3] = axis
            consts.append(np.stack([pre, pre @ t, np.zeros((4, 4))]))
            revolute.append(False)
        else:
            k = _skew4(axis)
            consts.append(np.stack([pre, pre @ k, pre @ k @ k]))
            revolute.append(True)
        src.append(index_of(j.name))
        pre = np.eye(4)
    return np.array(consts).reshape(-1, 3, 4, 4), revolute, src, pre


def tree_product(t: torch.Tensor) -> torch.Tensor:
    """Ordered product T_1 ... T_J of 4x4 transforms (N, J, 4, 4), J a power of two, by pairwise
    reduction: log2 J batched matmuls. torch multiplies such small matrices with its plain per-matrix
    loop, so each trial's result is the same bits whatever N is (tests/test_planar_urdf.py checks)."""
    while t.shape[1] > 1:
        t = t[:, 0::2] @ t[:, 1::2]
    return t[:, 0]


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

        consts, revolute, src, end = fused_constants(chain, index_of)
        self._branch_names = [j.name for j in chain if j.type in MOVING]
        nj = len(src)
        sel = torch.zeros(len(joints), nj, dtype=dtype)
        offset = torch.zeros(nj, dtype=dtype)
        for k, (a, mult, off) in enumerate(src):
            if a >= 0:
                sel[a, k] = mult
            offset[k] = off
        # (J', 4, 4) constants, J' = next power of two, padded with identity joints (C0 = I, rest 0).
        jp = 1 << max(0, (nj - 1).bit_length())
        c = np.zeros((4, jp, 4, 4))
        c[0, :, :, :] = np.eye(4)
        for k in range(nj):
            c[0, k] = consts[k, 0]
            c[1 if revolute[k] else 3, k] = consts[k, 1]
            c[2, k] = consts[k, 2] if revolute[k] else 0.0
        c = torch.as_tensor(c, dtype=dtype)                                            # (4, J', 4, 4)
        sel = torch.cat((sel, torch.zeros(len(joints), jp - nj, dtype=dtype)), 1)
        offset = torch.cat((offset, torch.zeros(jp - nj, dtype=dtype)))
        offset = offset + self._centre @ sel          # normalised actions: theta = (centre + half a) sel + offset
        sel = self._half[:, None] * sel
        self.register_buffer("_sel", sel)            # joint values on the branch = q @ sel + offset
        self.register_buffer("_offset", offset)
        for i in range(4):
            self.register_buffer(f"_c{i}", c[i].contiguous())
        self._has_prismatic = not all(revolute)
        self._nj = nj
        self.register_buffer("_end", torch.as_tensor(end[:, 3], dtype=dtype))  # effector point in the last frame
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

    def branch_values(self, q: torch.Tensor) -> torch.Tensor:
        """Values of the moving joints on the effector's branch, (..., J)."""
        return q @ self._sel + self._offset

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
        if self.backend == "pk":
            return self._forward_pk(q)
        th = self.branch_values(q)                               # (..., J)
        batch = th.shape[:-1]
        th = th.reshape(-1, th.shape[-1], 1, 1)                  # (N, J, 1, 1)
        t = self._c0 + torch.sin(th) * self._c1 + (1 - torch.cos(th)) * self._c2   # (N, J, 4, 4)
        if self._has_prismatic:
            t = t + th * self._c3
        p = tree_product(t) @ self._end                          # (N, 4)
        return p[:, self._coord_idx].reshape(*batch, len(self._coord_idx))

    def _forward_pk(self, q: torch.Tensor) -> torch.Tensor:
        th = self.branch_values(q)
        shape = th.shape[:-1]
        th = th[..., : self._nj][..., self._pk_idx]
        m = self._pk.forward_kinematics(th.reshape(-1, th.shape[-1])).get_matrix()
        return m[:, self._coord_idx, 3].reshape(*shape, len(self._coord_idx))

    def describe(self) -> dict:
        return {"type": "urdf", "urdf": self.source if self.source != "<string>" else None,
                "sha256": self.text_hash, "ee": self.ee_link, "coords": self.coords, "joints": self.joints,
                "home": self.joint_home, "lower": self.joint_lower, "upper": self.joint_upper,
                "normalize": self.normalize, "backend": self.backend}
