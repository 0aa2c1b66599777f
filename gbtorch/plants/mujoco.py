"""MujocoPlant: the same URDF chain as UrdfPlant, executed by MuJoCo physics (issue 22).

Goal babbling is for robots whose commands are not what they do (thesis Sec. 7.2, Alg. 3): here a command
becomes the set-point of a position servo per action joint (gains kp, kv; force limits from the URDF's
`effort`), the simulation runs `settle` seconds under gravity from where the trial's robot stands, and the
outcome is the effector's position read from MuJoCo. `forward(q)` stays the differentiable kinematic FK of
the same URDF (UrdfPlant's), so the model and the system can be compared.

What the learner learns is `action`: "setpoint" (the servo's clamped set-point: the inverse model learns to
compensate sag) or "measured" (the joint angles reached: the kinematic inverse, sag stays).

The URDF is reduced to links (inertial only) and joints before MuJoCo sees it: meshes are never loaded.
B trials are B MjData, stepped in a thread pool (MuJoCo releases the GIL); each trial's numbers depend on
nothing but its own commands, so they do not change with B. The simulation state (mjSTATE_INTEGRATION:
time, qpos, qvel, act, ctrl, warm start) of every trial is the plant's extra state, so checkpoint and resume
are bit-identical. A trial whose simulation blows up (MuJoCo's bad qpos/qvel/qacc warnings, or non-finite
values) returns NaN for that sample, which the loop skips and counts, and is reset to the settled home.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from .urdf import UrdfError, UrdfPlant
from .urdf_model import urdf_source

ACTIONS = ("setpoint", "measured")
INSTALL = 'pip install -e ".[sim]"'
_KEEP_JOINT = ("origin", "axis", "limit", "mimic", "parent", "child", "dynamics")
_PRIMITIVES = ("box", "cylinder", "sphere")
HOME_SETTLE = 5.0      # seconds of simulation at the home set-point before a trial starts (the static sag)


class SimError(UrdfError):
    """A simulation that cannot be built: mujoco missing, a URDF MuJoCo cannot compile, unusable gains."""


def import_mujoco():
    try:
        import mujoco
    except ImportError:
        raise SimError(f"the MuJoCo plant needs the mujoco package: {INSTALL}") from None
    return mujoco


def dynamic_urdf(text: str, collisions: bool = False) -> str:
    """The URDF reduced to what dynamics needs: links with their <inertial> (and, with `collisions`, their
    primitive <collision> shapes; meshes never), joints with origin, axis, limit, mimic, dynamics."""
    from lxml import etree

    root = etree.fromstring(text.encode(), parser=etree.XMLParser(remove_comments=True))
    for el in list(root):
        if not isinstance(el.tag, str) or el.tag not in ("link", "joint"):
            root.remove(el)
            continue
        for child in list(el):
            keep = child.tag in _KEEP_JOINT if el.tag == "joint" else child.tag == "inertial" or (
                collisions and child.tag == "collision"
                and any(child.find(f"geometry/{p}") is not None for p in _PRIMITIVES))
            if not keep:
                el.remove(child)
    return etree.tostring(root, encoding="unicode")


def _efforts(text: str) -> dict:
    """joint name -> <limit effort> where the URDF gives one > 0 (the top-level joints only)."""
    from lxml import etree

    out = {}
    for j in etree.fromstring(text.encode()).findall("joint"):
        lim = j.find("limit")
        if lim is not None and lim.get("effort") is not None and float(lim.get("effort")) > 0:
            out[j.get("name")] = float(lim.get("effort"))
    return out


def _gains(name: str, v, m: int) -> list[float]:
    vals = [float(x) for x in (v if isinstance(v, (list, tuple)) else [v] * m)]
    if len(vals) != m:
        raise SimError(f"{name} needs one value or one per action joint ({m}), got {len(vals)}")
    if not all(math.isfinite(x) for x in vals):
        raise SimError(f"{name} must be finite numbers, got {vals}")
    return vals


def _mujoco():
    import mujoco

    return mujoco


class MujocoPlant(UrdfPlant):
    """UrdfPlant's chain, executed in MuJoCo: step(q_cmd) -> (setpoint or measured q, simulated effector x)."""

    def __init__(self, urdf, ee_link: str, coords: str = "xyz", joints=None, home=None, lower=None, upper=None,
                 kp=500.0, kv=50.0, armature=0.0, settle: float = 0.3, gravity: bool = True, action: str = "setpoint",
                 floor: bool = False, collisions: bool = False, timestep: float = 0.002, threads: int | None = None,
                 backend: str = "fused", normalize: bool = False, dtype=torch.float32):
        if "+" in coords:
            raise ValueError(f"coords {coords!r}: pose outcomes (issue 25) are not measured by the MuJoCo plant yet; "
                             "use type = 'urdf' or position coords")
        super().__init__(urdf, ee_link, coords, joints, home, lower, upper, backend, normalize, dtype)
        mj = import_mujoco()
        if action not in ACTIONS:
            raise SimError(f"plant.action must be one of {', '.join(ACTIONS)}, got {action!r}")
        m = self.action_dim
        self.kp, self.kv = _gains("plant.kp", kp, m), _gains("plant.kv", kv, m)
        self.armature = _gains("plant.armature", armature, m)
        if min(self.kp) <= 0 or min(self.kv) < 0 or min(self.armature) < 0:
            raise SimError(f"plant.kp must be > 0, plant.kv and plant.armature >= 0, got kp {kp}, kv {kv}, "
                           f"armature {armature}")
        for what, v in (("settle", settle), ("timestep", timestep)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise SimError(f"plant.{what} must be a number of seconds > 0, got {v!r}")
        self.settle, self.timestep, self.gravity, self.action = float(settle), float(timestep), bool(gravity), action
        self.floor, self.collisions, self.threads = bool(floor), bool(collisions), threads
        self.model = self._compile(urdf_source(urdf)[0])
        self.nstep = max(1, round(self.settle / self.timestep))
        self._sig = mj.mjtState.mjSTATE_INTEGRATION
        self._bad = [mj.mjtWarning.mjWARN_BADQPOS, mj.mjtWarning.mjWARN_BADQVEL, mj.mjtWarning.mjWARN_BADQACC]
        self._qadr = np.array([self.model.jnt_qposadr[self.model.joint(n).id] for n in self.joints])
        self._ee = self.model.body(ee_link).id
        self._home_state = self._settled_home()
        self._datas: list = []
        self._pool = None
        self.blowups = 0

    def _compile(self, text: str):
        """MjModel from the reduced URDF: a position servo on every moving joint (the action joints' gains
        and armature, the others held at home with the largest), effort limits, gravity, implicit-fast integration."""
        mj = _mujoco()
        try:
            spec = mj.MjSpec.from_string(dynamic_urdf(text, self.collisions))
            spec.compiler.fusestatic = False             # keep fixed links: the effector may be one
            spec.option.timestep = self.timestep
            spec.option.integrator = mj.mjtIntegrator.mjINT_IMPLICITFAST
            if not self.gravity:
                spec.option.gravity = [0.0, 0.0, 0.0]
            if self.floor:
                spec.worldbody.add_geom(type=mj.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], name="floor")
            effort, hold = _efforts(text), dict(zip(self.joints, self.joint_home))
            for j in spec.joints:
                i = self.joints.index(j.name) if j.name in self.joints else None
                kp, kv = (self.kp[i], self.kv[i]) if i is not None else (max(self.kp), max(self.kv))
                j.armature = self.armature[i] if i is not None else max(self.armature)
                a = spec.add_actuator(name=f"servo_{j.name}", target=j.name, trntype=mj.mjtTrn.mjTRN_JOINT)
                a.set_to_position(kp=kp, kv=kv)
                if j.name in effort:
                    a.forcelimited, a.forcerange = True, [-effort[j.name], effort[j.name]]
                hold.setdefault(j.name, float(np.clip(0.0, *j.range)) if j.range[0] < j.range[1] else 0.0)
            model = spec.compile()
        except (ValueError, RuntimeError) as e:          # MuJoCo's reason, one line
            reason = " ".join(str(e).split())
            raise SimError(f"MuJoCo cannot compile {self.source}: {reason}") from None
        self._hold = np.array([hold[model.joint(model.actuator_trnid[k, 0]).name] for k in range(model.nu)])
        self._act = np.array([self.joints.index(model.joint(model.actuator_trnid[k, 0]).name)
                              if model.joint(model.actuator_trnid[k, 0]).name in self.joints else -1
                              for k in range(model.nu)])
        return model

    def _settled_home(self) -> np.ndarray:
        """The state every trial starts from (and returns to after a blow-up): HOME_SETTLE seconds at the
        home set-point from rest at home, time reset to 0."""
        mj, m = _mujoco(), self.model
        d = mj.MjData(m)
        for k in range(m.nu):
            d.qpos[m.jnt_qposadr[m.actuator_trnid[k, 0]]] = d.ctrl[k] = self._hold[k]
        mj.mj_step(m, d, nstep=max(1, round(HOME_SETTLE / self.timestep)))
        d.time = 0.0
        state = np.empty(mj.mj_stateSize(m, self._sig))
        mj.mj_getState(m, d, state, self._sig)
        return state

    def static_sag(self) -> tuple[np.ndarray, float]:
        """(settled minus commanded home per action joint in URDF units, effector offset in m): the sag of
        the servos at home under gravity after HOME_SETTLE seconds."""
        mj = _mujoco()
        d = mj.MjData(self.model)
        mj.mj_setState(self.model, d, self._home_state, self._sig)
        mj.mj_kinematics(self.model, d)
        home = torch.tensor(self.joint_home, dtype=torch.float64)
        x_model = self.forward(self.from_joint(home.to(self.home.dtype))[None])[0].double().numpy()
        x = d.xpos[self._ee][self._coord_idx]
        return d.qpos[self._qadr] - home.numpy(), float(np.linalg.norm(x - x_model))

    def _ensure(self, trials: int) -> None:
        if len(self._datas) == trials:
            return
        if self._datas:
            raise ValueError(f"this MuJoCo plant simulates {len(self._datas)} trials, got a batch of {trials}")
        self._datas = [_mujoco().MjData(self.model) for _ in range(trials)]
        for d in self._datas:
            _mujoco().mj_setState(self.model, d, self._home_state, self._sig)

    def _run(self, b: int, target: np.ndarray, out_q: np.ndarray, out_x: np.ndarray) -> None:
        """Trial b: set-point, `settle` seconds of physics, read q and x; on a blow-up NaN and reset to home."""
        mj, m, d = _mujoco(), self.model, self._datas[b]
        d.ctrl[:] = np.where(self._act >= 0, target[np.maximum(self._act, 0)], self._hold)
        before = sum(d.warning[w].number for w in self._bad)
        mj.mj_step(m, d, nstep=self.nstep)
        mj.mj_kinematics(m, d)                           # xpos of the state reached, not of the last step's start
        q, x = d.qpos[self._qadr], d.xpos[self._ee][self._coord_idx]
        if sum(d.warning[w].number for w in self._bad) != before or not (np.isfinite(q).all() and np.isfinite(x).all()):
            out_q[b], out_x[b] = np.nan, np.nan
            mj.mj_resetData(m, d)
            mj.mj_setState(m, d, self._home_state, self._sig)
        else:
            out_q[b], out_x[b] = q, x

    def step(self, q_cmd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One sample of every trial: the clamped command is the servo set-point, `settle` seconds of physics."""
        if q_cmd.dim() != 2:
            raise ValueError(f"MujocoPlant.step takes commands (trials, {self.action_dim}), got {tuple(q_cmd.shape)}")
        B = q_cmd.shape[0]
        self._ensure(B)
        q_set = self.execute(q_cmd)
        target = self.to_joint(q_set).detach().cpu().double().numpy()
        out_q, out_x = np.empty((B, self.action_dim)), np.empty((B, self.outcome_dim))
        if B == 1 or self.threads == 1:
            for b in range(B):
                self._run(b, target[b], out_q, out_x)
        else:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.threads or min(B, os.cpu_count() or 1))
            list(self._pool.map(lambda b: self._run(b, target[b], out_q, out_x), range(B)))
        bad = np.isnan(out_x).any(1)
        self.blowups += int(bad.sum())
        x = torch.as_tensor(out_x, dtype=q_cmd.dtype, device=q_cmd.device)
        if self.action == "measured":
            q = self.from_joint(torch.as_tensor(out_q, dtype=q_cmd.dtype, device=q_cmd.device))
        else:
            q = torch.where(torch.as_tensor(bad, device=q_cmd.device)[:, None], float("nan"), q_set)
        return q, x

    def reach_from_home(self, q: torch.Tensor, ramp: int = 25) -> torch.Tensor:
        """Outcomes (..., n) of commands q (..., m), each executed from rest at the settled home: the set-point
        ramps linearly from home to q in `ramp` samples of `settle` seconds (a homeward movement, thesis
        (6.7), backwards). Fresh simulations, one per command: the trials' own states are untouched. The
        executed D^X of a model is the mean over goals of ||reach_from_home(g(x*)) - x*||."""
        shape = q.shape[:-1]
        flat = self.execute(q.reshape(-1, self.action_dim).detach())
        trials, self._datas = self._datas, []
        blowups = self.blowups
        try:
            self._ensure(flat.shape[0])
            for k in range(1, ramp + 1):
                _, x = self.step(self.home + (flat - self.home) * (k / ramp))
        finally:
            self._datas, self.blowups = trials, blowups
        return x.reshape(*shape, self.outcome_dim)

    def __getstate__(self):
        """Copies (deepcopy, pickle) leave the thread pool behind; a copy makes its own."""
        return {**super().__getstate__(), "_pool": None}

    def get_extra_state(self) -> dict:
        """Every trial's simulation state (float64, mjSTATE_INTEGRATION) and the blow-up count."""
        sim = np.empty((len(self._datas), self._home_state.size))
        for b, d in enumerate(self._datas):
            _mujoco().mj_getState(self.model, d, sim[b], self._sig)
        return {"sim": torch.from_numpy(sim), "blowups": self.blowups}

    def set_extra_state(self, state: dict) -> None:
        sim = state["sim"].double().numpy()
        if sim.shape[0] and sim.shape[1] != self._home_state.size:
            raise RuntimeError(f"simulation state has {sim.shape[1]} values per trial, this model {self._home_state.size}")
        self._datas = []
        self._ensure(sim.shape[0]) if sim.shape[0] else None
        for b, d in enumerate(self._datas):
            _mujoco().mj_setState(self.model, d, np.ascontiguousarray(sim[b]), self._sig)
        self.blowups = int(state.get("blowups", 0))

    def describe(self) -> dict:
        return {**super().describe(), "type": "mujoco", "kp": self.kp, "kv": self.kv, "armature": self.armature, "settle": self.settle,
                "gravity": self.gravity, "action": self.action, "floor": self.floor, "collisions": self.collisions,
                "timestep": self.timestep}
