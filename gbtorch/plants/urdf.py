"""UrdfPlant: any chain of a URDF robot as a plant (effector position, chosen coordinates).

Reading and checking the URDF is urdf_model's job, the forward kinematics fused_fk's; this module wires
them. FK has two backends: "fused" (default, fused_fk) and "pk" (pytorch-kinematics, the reference).
Actions may be any list of actuated joints of a tree; joints off the effector's branch are actions
that change nothing (thesis Sec. 5.4.3). Mimic joints follow their master as the URDF says.
"""
from __future__ import annotations

import math

import torch

from . import fused_fk, pose
from .base import Plant
from .fused_fk import group_constants, joint_groups, tree_product
from .urdf_model import MOVING, UrdfError, branch, check_joints, kinematic_urdf, load_robot, read_chain
from .urdf_model import read_text as _read_text

# the plant, and the parsing / FK functions that gbtorch.info, the benchmarks and the tests import from here
__all__ = [
    "MOVING",
    "UrdfError",
    "UrdfPlant",
    "_read_text",
    "branch",
    "check_joints",
    "group_constants",
    "joint_groups",
    "kinematic_urdf",
    "load_robot",
    "tree_product",
]


def action_scaling(c, normalize: bool):
    """Thesis Sec. 5.4.3: actions normalised to [-1, 1] by the joint limits, q = centre + half * a.
    Returns (centre, half, home, lower, upper) in action units (the identity map without normalize)."""
    m = len(c.joints)
    if not normalize:
        return [0.0] * m, [1.0] * m, c.home, c.lower, c.upper
    inf = [n for n, a, b in zip(c.joints, c.lower, c.upper) if not (math.isfinite(a) and math.isfinite(b))]
    if inf:
        raise UrdfError(f"normalize needs finite limits; give lower/upper for {', '.join(inf)}")
    centre = [(a + b) / 2 for a, b in zip(c.lower, c.upper)]
    half = [(b - a) / 2 for a, b in zip(c.lower, c.upper)]
    home = [(h - ce) / r for h, ce, r in zip(c.home, centre, half)]
    return centre, half, home, [-1.0] * m, [1.0] * m


class UrdfPlant(Plant):
    """Effector position of `ee_link` (coordinates `coords`, a subset of "xyz") as a function of `joints`."""

    def __init__(self, urdf, ee_link: str, coords: str = "xyz", joints=None, home=None, lower=None, upper=None,
                 backend: str = "fused", normalize: bool = False, dtype=torch.float32, rot_scale=None, reference=None):
        if backend not in ("fused", "pk"):
            raise ValueError(f"backend must be 'fused' or 'pk', got {backend!r}")
        pos, rot = pose.split_coords(coords)               # "xyz+rot": position then orientation (issue 25)
        c = read_chain(urdf, ee_link, pos, joints, home, lower, upper)      # parsed and checked: urdf_model
        self.normalize = bool(normalize)
        centre, half, home, lo, hi = action_scaling(c, self.normalize)
        super().__init__(len(c.joints), len(pos) + {None: 0, "rot": 3, "theta": 1}[rot], home, lo, hi, dtype)
        self.source, self.text_hash, self._kin_text = c.source, c.sha256, c.kin_text
        self.ee_link, self.coords, self.joints, self.backend = ee_link, coords, c.joints, backend
        self.joint_lower, self.joint_upper, self.joint_home = list(c.lower), list(c.upper), list(c.home)
        self._branch_names = c.branch_names
        self._coord_idx = ["xyz".index(a) for a in pos]
        self.pose_layout = self.rot_scale = self.reference = None
        if rot is None and (rot_scale is not None or reference is not None):
            raise ValueError("rot_scale and reference apply to pose coords only (e.g. 'xyz+rot', 'xy+theta')")
        self.register_buffer("_centre", torch.tensor(centre, dtype=dtype))
        self.register_buffer("_half", torch.tensor(half, dtype=dtype))
        groups, end = joint_groups(c.chain, c.sources)
        tensors, self._fk = fused_fk.fused_constants(groups, end, len(c.joints), self._centre.double().numpy(),
                                                     self._half.double().numpy(), self._coord_idx, dtype)
        origins, axes, self._link_kinds = fused_fk.chain_frames(c.chain)
        tensors.update(_link_origins=torch.as_tensor(origins, dtype=dtype), _link_axes=torch.as_tensor(axes, dtype=dtype))
        for name, t in tensors.items():    # derived from the URDF, never state: not in state_dict
            self.register_buffer(name, t, persistent=False)
        if rot is not None:
            self._setup_pose(groups, end, centre, half, rot, rot_scale, reference, dtype)
        self._pk = self._build_pk() if backend == "pk" else None

    def _setup_pose(self, groups, end, centre, half, rot, rot_scale, reference, dtype):
        """Pose constants, the reference frame (default: the home orientation, kept as its rotation vector so that
        a rebuilt plant has the same bits) and rot_scale (default 0.1 x the reach, rounded to 0.1 mm/rad)."""
        c64, self._fk_pose = fused_fk.fused_constants(groups, end, self.action_dim, centre, half, [0, 1, 2],
                                                      torch.float64, pose=True)
        home64 = self.home.double()
        if reference is None:
            R, _ = fused_fk.fused_pose(home64[None], c64, self._fk_pose)
            reference = [float(v) for v in pose.log_so3(R[0])]
        if rot_scale is None:
            lo = torch.where(torch.isfinite(self.lower), self.lower.double(), home64 - math.pi)
            hi = torch.where(torch.isfinite(self.upper), self.upper.double(), home64 + math.pi)
            reach = pose.chain_reach_positions(lambda q: fused_fk.fused_pose(q, c64, self._fk_pose)[1], lo, hi)
            rot_scale = round(pose.ROT_SCALE_OF_REACH * reach, 4)
        if not (isinstance(rot_scale, (int, float)) and math.isfinite(rot_scale) and rot_scale > 0):
            raise ValueError(f"rot_scale must be a positive number of metres per radian, got {rot_scale!r}")
        if len(reference) != 3:
            raise ValueError(f"reference is a rotation vector (3 values, radians), got {reference!r}")
        self.rot_scale, self.reference = float(rot_scale), [float(v) for v in reference]
        self.pose_layout = pose.PoseLayout(len(self._coord_idx), rot, self.rot_scale)
        ref_t = pose.exp_so3(torch.tensor(self.reference, dtype=torch.float64)).T
        self.register_buffer("_ref_t", ref_t.to(dtype), persistent=False)
        for name, t in c64.items():          # derived from the URDF, never state
            if name.startswith("_fk"):
                self.register_buffer(name + "_pose", t.to(dtype), persistent=False)

    def _pose_constants(self) -> dict:
        return {k[:-5]: v for k, v in self._buffers.items() if k.endswith("_pose")}

    def frame(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The effector frame (rotation (..., 3, 3), position (..., 3)) for actions (..., m); pose coords only."""
        if self._pk is not None:
            th = self.branch_values(q)
            m = self._pk.forward_kinematics(th[..., self._pk_idx].reshape(-1, th.shape[-1])).get_matrix()
            return m[:, :3, :3].reshape(*q.shape[:-1], 3, 3), m[:, :3, 3].reshape(*q.shape[:-1], 3)
        return fused_fk.fused_pose(q, self._pose_constants(), self._fk_pose)

    def _build_pk(self):
        import pytorch_kinematics as pk

        chain = pk.build_serial_chain_from_urdf(self._kin_text, self.ee_link)
        self._pk_idx = [self._branch_names.index(n) for n in chain.get_joint_parameter_names()]
        return chain.to(dtype=self.home.dtype, device=self.home.device)

    def _apply(self, fn, *args, **kwargs):
        """.to() / .double() / .cuda() move the pytorch-kinematics chain too (it is no nn.Module)."""
        out = super()._apply(fn, *args, **kwargs)
        if getattr(self, "_pk", None) is not None:
            self._pk = self._pk.to(dtype=self.home.dtype, device=self.home.device)
        return out

    # the buffers of the earlier 4x4 formulation that older checkpoints carry are dropped on load
    _LEGACY_KEYS = ("_sel", "_offset", "_c0", "_c1", "_c2", "_c3", "_end")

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
        """Effector coordinates (..., n) for actions (..., m) (fused_fk.fused_forward, or pytorch-kinematics)."""
        if self.pose_layout is not None:
            R, p = self.frame(q)
            return pose.pose_outcome(R, p, self._ref_t, self._coord_idx, self.pose_layout)
        if self._pk is not None:
            return self._forward_pk(q)
        return fused_fk.fused_forward(q, self._buffers, self._fk)

    def link_positions(self, q: torch.Tensor) -> torch.Tensor:
        """Positions (..., links, 3) of every link of the effector's chain, base (the root link, at the origin)
        to effector, in all of x, y, z, for actions q (..., m); the last equals forward(q) (all coordinates)."""
        return fused_fk.link_positions(self.branch_values(q), self._link_origins.to(q.dtype),
                                       self._link_axes.to(q.dtype), self._link_kinds)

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
                "normalize": self.normalize, "backend": self.backend,
                **({"rot_scale": self.rot_scale, "reference": self.reference} if self.pose_layout else {})}
