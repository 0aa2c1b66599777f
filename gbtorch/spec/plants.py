"""Plant types as a [plant] section describes them. Each type says in one place its keys, how a section
builds the plant, how a built plant's describe() reads back as a section (the resolved one a spec holds)
and what must agree for a checkpoint to fit. A new plant type is one class like these plus its entry
in PLANTS.

`build_plant` also resolves home = "auto" | "mid" | "zero" (gbtorch.plants.posture) for chain types and
warns about a home near a limit or a (nearly) singular one.
"""
from __future__ import annotations

import hashlib
import inspect
from pathlib import Path
from typing import ClassVar

import torch

from ..errors import ConfigError
from ..plants import wrappers
from ..plants.urdf import UrdfError

NUM = (int, float)
HOME = (list, str)


def _limits(sec: dict) -> dict:
    return {k: sec[k] for k in ("lower", "upper", "home") if k in sec}


class PlantType:
    """Defaults of a plant type; `described_as` is the "type" its plant's describe() writes."""

    name = described_as = ""
    keys: ClassVar[dict] = {}
    identity: tuple = ()      # section keys that must be equal for a checkpoint to fit
    chain = False             # a kinematic chain: home may be auto/mid/zero; a singular home warns

    def build(self, sec: dict, dtype):  # pragma: no cover - every type has its own
        raise NotImplementedError

    def section(self, desc: dict) -> dict:
        """describe() -> this type's [plant] section (None values left out)."""
        return {**{k: v for k, v in desc.items() if v is not None}, "type": self.name}

    def joint_values(self, plant, q: torch.Tensor) -> list:
        """A posture in action units -> the units a section's home is written in."""
        return [float(v) for v in q]

    def portable(self, sec: dict) -> dict:
        """The section with what it refers to embedded, so that it rebuilds on another machine."""
        return sec

    def summary(self, sec: dict) -> str:
        return self.name


class Planar(PlantType):
    """type = "planar": the closed-form planar arm of thesis ch. 6 (PlanarArm)."""

    name = described_as = "planar"
    keys: ClassVar[dict] = {"type": str, "dof": int, "length": NUM, "coords": str, "home": HOME, "lower": list, "upper": list}
    identity = ("dof", "length", "coords")
    chain = True

    def build(self, sec, dtype):
        from ..plants.planar import PlanarArm

        if "dof" not in sec:
            raise ConfigError("plant.dof is required for a planar plant")
        return PlanarArm(sec["dof"], length=sec.get("length", 1.0), coords=sec.get("coords", "xy"), dtype=dtype,
                         **_limits(sec))

    def summary(self, sec):
        return f"planar arm, {sec.get('dof')} DOF ({sec.get('coords', 'xy')})"


def _pose_keys(sec: dict) -> dict:
    """rot_scale and reference of pose coords (issue 25), where the section gives them."""
    return {k: sec[k] for k in ("rot_scale", "reference") if k in sec}


class Urdf(PlantType):
    """type = "urdf": a URDF chain (UrdfPlant) from a file (urdf), a shipped robot's short name (robot,
    gbtorch.plants.robots) or embedded text (urdf_text, with urdf as its name); sha256 pins the file."""

    name = described_as = "urdf"
    keys: ClassVar[dict] = {"type": str, "urdf": str, "robot": str, "urdf_text": str, "sha256": str, "ee": str, "coords": str,
            "joints": list, "home": HOME, "lower": list, "upper": list, "backend": str, "actions": str,
            "rot_scale": NUM, "reference": list}
    identity = ("coords", "sha256", "ee", "joints", "rot_scale", "reference")
    chain = True

    def build(self, sec, dtype, cls=None, **extra):
        from ..plants.urdf import UrdfPlant

        if not {"urdf", "robot", "urdf_text"} & set(sec) or "ee" not in sec:
            raise ConfigError("a urdf plant needs plant.urdf (file) or plant.robot (shipped robot's short name, "
                              "see gbtorch.plants.robots) and plant.ee (end-effector link)")
        if "urdf" in sec and "robot" in sec:
            raise ConfigError("give plant.urdf or plant.robot, not both")
        actions = sec.get("actions", "joint")
        if actions not in ("joint", "normalized"):
            raise ConfigError(f"plant.actions must be 'joint' (URDF units) or 'normalized' ([-1, 1] by the joint "
                              f"limits, thesis Sec. 5.4.3), got {actions!r}")
        plant = (cls or UrdfPlant)(sec.get("urdf_text") or sec.get("urdf") or sec["robot"], sec["ee"],
                                   coords=sec.get("coords", "xyz"), joints=sec.get("joints"),
                                   backend=sec.get("backend", "fused"), normalize=actions == "normalized", dtype=dtype,
                                   **_limits(sec), **_pose_keys(sec), **extra)
        if "urdf_text" in sec:
            plant.source = sec.get("urdf") or "<string>"
        elif sec.get("sha256", plant.text_hash) != plant.text_hash:
            raise ConfigError(f"URDF {plant.source} changed since this run was made (its sha256 differs); use the "
                              "original file")
        return plant

    def section(self, desc):
        sec = super().section({k: v for k, v in desc.items() if k != "normalize"})
        return {**sec, "actions": "normalized" if desc.get("normalize") else "joint"}

    def joint_values(self, plant, q):
        return [float(v) for v in plant.to_joint(q)]

    def portable(self, sec):
        path = sec.get("urdf")
        if "urdf_text" in sec or not path or not Path(path).is_file():
            return sec
        text = Path(path).read_text(errors="replace")
        return {**sec, "urdf_text": text} if hashlib.sha256(text.encode()).hexdigest() == sec.get("sha256") else sec

    def summary(self, sec):
        name = Path(str(sec.get("urdf") or sec.get("robot"))).name
        return f"URDF {name} (ee {sec.get('ee')}, {len(sec.get('joints') or [])} joints, {sec.get('coords')})"


class Bha(PlantType):
    """type = "bha": the Bionic Handling Assistant torus model (thesis Sec. 7.4.1) with the Table 7.1 hulls;
    home: Table 7.2, all nine lengths 0.225 m."""

    name, described_as = "bha", "BionicHandlingAssistant"
    keys: ClassVar[dict] = {"type": str, "home": (list, str, int, float), "radii": list, "offsets": list, "tool_length": NUM,
            "corners": list, "sensor_noise": NUM, "lag": NUM, "seed": int, "trials": int}
    identity = ("radii", "corners")

    def build(self, sec, dtype):
        from ..plants.bha import BionicHandlingAssistant

        return BionicHandlingAssistant(dtype=dtype, **{k: v for k, v in sec.items() if k != "type"})

    def section(self, desc):
        return super().section({k: v for k, v in desc.items() if k != "dtype"})

    def summary(self, sec):
        return "BHA torus model"


class Linear(PlantType):
    """type = "linear": x = M q (thesis eq. 4.1, LinearPlant); M (n, m), or (B, n, m) one per trial."""

    name, described_as = "linear", "LinearPlant"
    keys: ClassVar[dict] = {"type": str, "M": list, "home": list}
    identity = ("M",)

    def build(self, sec, dtype):
        from ..plants.linear import LinearPlant

        if "M" not in sec:
            raise ConfigError("plant.M (the matrix of x = M q) is required for a linear plant")
        return LinearPlant(torch.tensor(sec["M"], dtype=dtype), home=sec.get("home"), dtype=dtype)


class Wrapped(PlantType):
    """A plant around a plant (gbtorch.plants.wrappers), as describe() writes it: the wrapper's class name,
    its constructor arguments and the inner plant's section under "plant"."""

    def __init__(self, cls):
        self.cls, self.name = cls, cls.__name__
        self.described_as = cls.__name__
        params = [p for p in inspect.signature(cls).parameters if p != "plant"]
        self.keys = {"type": str, "plant": dict, **{p: (object,) for p in params}}

    def build(self, sec, dtype):
        rest = {k: v for k, v in sec.items() if k not in ("type", "plant")}
        return self.cls(build_section(sec["plant"], dtype), **rest)

    def section(self, desc):
        return {**super().section(desc), "plant": section_of_description(desc["plant"])}

    def portable(self, sec):
        return {**sec, "plant": portable(sec["plant"])}

    def summary(self, sec):
        return f"{self.name} around {summary(sec['plant'])}"


class Mujoco(Urdf):
    """type = "mujoco": the same URDF chain executed by MuJoCo physics (gbtorch.plants.mujoco, extra [sim]):
    position servos (kp, kv, armature; one value or one per action joint), `settle` seconds per sample under
    gravity, `action` = "setpoint" | "measured" is what the learner learns. The dynamics keys are identity too."""

    name = described_as = "mujoco"
    SIM: ClassVar[dict] = {"kp": (int, float, list), "kv": (int, float, list), "armature": (int, float, list),
                           "settle": NUM, "gravity": bool, "action": str, "floor": bool, "collisions": bool,
                           "timestep": NUM, "threads": int}
    keys: ClassVar[dict] = {**Urdf.keys, **SIM}
    identity = (*Urdf.identity, "kp", "kv", "armature", "settle", "gravity", "action", "floor", "collisions",
                "timestep")

    def build(self, sec, dtype):
        from ..plants.mujoco import MujocoPlant

        return super().build(sec, dtype, cls=MujocoPlant, **{k: sec[k] for k in self.SIM if k in sec})

    def summary(self, sec):
        return f"MuJoCo {super().summary(sec)} (action {sec.get('action', 'setpoint')})"


class Remote(PlantType):
    """type = "remote": a robot in another process behind `gbtorch serve` or a driver (RemotePlant, extra [remote]);
    forward() is the model the server's hello carries. home, joints, coords and model, where given, are checked
    against the server's; timeout (s), retries and max_step (largest joint change per sample, URDF units) are
    the client's."""

    name, described_as = "remote", "RemotePlant"
    keys: ClassVar[dict] = {"type": str, "address": str, "timeout": NUM, "retries": int, "max_step": NUM,
                            "home": list, "joints": list, "coords": str, "model": dict}

    def build(self, sec, dtype):
        from ..plants.remote import connect

        if isinstance(sec.get("model"), dict):          # a preset's model, resolved, so that misfit compares e.g. sha256
            sec = {**sec, "model": portable(section_of(build_section(sec["model"], dtype)))}
        return connect(sec, dtype, build_section, misfit)

    def summary(self, sec):
        served = f", serving {summary(sec['model'])}" if isinstance(sec.get("model"), dict) else ""
        return f"remote plant at {sec.get('address')}{served}"


PLANTS = {"planar": Planar(), "urdf": Urdf(), "bha": Bha(), "linear": Linear(), "mujoco": Mujoco(), "remote": Remote(),
          **{c.__name__: Wrapped(c) for c in vars(wrappers).values()
             if isinstance(c, type) and issubclass(c, wrappers.PlantWrapper) and c is not wrappers.PlantWrapper}}


def plant_type(sec: dict) -> PlantType:
    """The type of a [plant] section; without `type`: urdf if it names a file or robot, else planar."""
    name = sec.get("type", "urdf" if {"urdf", "robot", "urdf_text"} & set(sec) else "planar")
    if name not in PLANTS:
        raise ConfigError(f"unknown plant.type {name!r}; use one of {', '.join(PLANTS)}")
    return PLANTS[name]


def build_section(sec: dict, dtype=torch.float32):
    """A resolved [plant] section -> the plant. A constructor's ValueError is about the section's values,
    so it is the user's (ConfigError); UrdfError already is."""
    kind = plant_type(sec)
    try:
        return kind.build(sec, dtype)
    except (ConfigError, UrdfError):
        raise
    except ValueError as e:
        raise ConfigError(f"plant (type {kind.name}): {e}") from None


def build_plant(sec: dict, dtype=torch.float32, goals=None, warn: bool = True):
    """[plant] -> Plant. plant.home may be a list or "auto" / "mid" / "zero" (auto aims at `goals`, a [goals]
    table or a (K, n) tensor, when given); warns when a home joint is on or within 2% of a limit, and when
    a chain's home is (nearly) singular."""
    from ..plants.pose import layout_of as pose_layout_of
    from ..plants.pose import warn_pose_deficit
    from ..plants.posture import warn_near_limits, warn_singular

    kind = plant_type(sec)
    if isinstance(sec.get("home"), str):
        sec = {**sec, "home": _chosen_home(kind, sec, goals)}
    plant = build_section(sec, dtype)
    if warn:
        warn_near_limits(plant)
        if kind.chain and not (pose_layout_of(plant) and warn_pose_deficit(plant, coords_of(sec, plant))):
            warn_singular(plant)      # a pose plant that misses a direction has said which (warn_pose_deficit)
    return plant


def _chosen_home(kind: PlantType, sec: dict, goals) -> list:
    from ..plants.posture import HOME_CHOICES, choose_home
    from .goals import build_goals

    home = sec["home"]
    if home not in HOME_CHOICES:
        raise ConfigError(f"plant.home must be a list of joint values or one of {', '.join(HOME_CHOICES)}, got {home!r}")
    if not kind.chain:
        raise ConfigError(f"plant.home = {home!r} does not apply to a {kind.name} plant (give its values)")
    probe = build_section({k: v for k, v in sec.items() if k != "home"}, torch.float64)
    if isinstance(goals, dict):          # a [goals] table: aim at its points unless they are auto goals
        try:
            goals = None if "auto" in goals else build_goals(goals, probe.outcome_dim, coords_of(sec, probe),
                                                             torch.float64, layout=getattr(probe, "pose_layout", None))
        except ConfigError:
            goals = None                 # build_goals reports it again, after the plant is built
    if goals is not None:
        goals = torch.as_tensor(goals, dtype=torch.float64)
        if goals.dim() != 2 or goals.shape[1] != probe.outcome_dim or goals.shape[0] == 0:
            goals = None                 # the goals' own check reports the wrong shape
    return kind.joint_values(probe, choose_home(probe, home, goals))


def coords_of(sec: dict, plant) -> str:
    """The observed coordinates' names (x, y, z) of a plant built from `sec`."""
    return sec.get("coords", "xyz"[: plant.outcome_dim])


def section_of_description(desc: dict) -> dict:
    """A plant's describe() (today's or a format-2 checkpoint's) -> its resolved [plant] section."""
    kind = next((k for k in PLANTS.values() if k.described_as == desc.get("type")), None)
    if kind is None:
        raise ConfigError(f"plant type {desc.get('type')!r} cannot be rebuilt by this gbtorch")
    return kind.section(desc)


def section_of(plant) -> dict:
    """The resolved [plant] section of a built plant."""
    return section_of_description(plant.describe())


def portable(sec: dict) -> dict:
    return plant_type(sec).portable(sec)


def summary(sec: dict) -> str:
    return plant_type(sec).summary(sec)


def misfit(mine: dict, theirs: dict) -> str:
    """"" if plant section `theirs` fits `mine`, else "X, not Y (differs in ...)". The keys compared are each
    type's identity (type first); a wrapper in `mine` around what `theirs` is compares its inner plant."""
    while "plant" in mine and "plant" not in theirs:
        mine = mine["plant"]
    if plant_type(mine) is not plant_type(theirs):
        diff = ["type"]
    else:
        diff = [k for k in plant_type(mine).identity if k in mine and k in theirs and mine[k] != theirs[k]]
        if not diff and "plant" in mine:
            return misfit(mine["plant"], theirs["plant"])
    return f"{summary(mine)}, not {summary(theirs)} (differs in {', '.join(diff)})" if diff else ""
