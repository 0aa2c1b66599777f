"""Learner types as a [learner] section describes them, each in one place: its keys and how it is built for
a task (dims and home). A built learner is described by its record, class + constructor arguments
(Learner.config(), recorded automatically), which rebuilds any Learner subclass; that is what a spec holds.
A new learner type is one class like these plus its entry in LEARNERS.
"""
from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import torch

from ..errors import ConfigError
from ..learners.base import Learner
from ..learners.internal import TRANSFORMS, InternalCoordinates

NUM = (int, float)
COORDS = ("cartesian", *TRANSFORMS)
AUTO_RADIUS = 0.1    # LLM radius per metre of reach: the thesis's d = 0.1 m for its 1 m planar arm (Sec. 6.3.1)


@dataclass
class Task:
    """What a learner is built for: trials, goal and action dims, the home pair (q_home, x_home) with x_home in
    the coordinates it learns in (psi(x_home) for internal coordinates, Sec. 7.2), and the chain's reach
    (a function, for radius = "auto"; None where the coordinates are not metres)."""

    trials: int
    in_dim: int
    out_dim: int
    home: torch.Tensor
    x_home: torch.Tensor
    reach: Callable[[], float] | None


def task_for(plant, trials: int, coords: str = "cartesian") -> Task:
    from ..babbling.goals import chain_reach

    if coords not in COORDS:
        raise ConfigError(f"babbling.coords must be one of {', '.join(COORDS)} (Sec. 7.2), got {coords!r}")
    x_home = plant.home_outcome()
    if coords == "cartesian":
        return Task(trials, plant.outcome_dim, plant.action_dim, plant.home, x_home, lambda: chain_reach(plant))
    if plant.outcome_dim != 3:
        raise ConfigError(f"babbling.coords = {coords!r} needs a plant with 3 observed coordinates")
    return Task(trials, plant.outcome_dim, plant.action_dim, plant.home, TRANSFORMS[coords](x_home), None)


def _radius(value, reach) -> float:
    """learner.radius: a number, or "auto" = AUTO_RADIUS x the chain's reach, so a small arm gets proportionally
    finer local models (the linear error of a unit grows with d^2 / reach)."""
    if not isinstance(value, str):
        return value
    if value != "auto":
        raise ConfigError(f"learner.radius must be a number > 0 or 'auto', got {value!r}")
    if reach is None:
        raise ConfigError("learner.radius = 'auto' needs cartesian coordinates (metres); give a number")
    return AUTO_RADIUS * reach()


def auto_radius(plant, spec: str = "auto") -> float:
    """learner.radius = "auto" for `plant` (see _radius)."""
    return _radius(spec, task_for(plant, 1).reach)


def _given(sec: dict, *keys) -> dict:
    kw = {k: sec[k] for k in keys if k in sec}
    if "adam_lr" in kw:       # [learner] adam_lr is the network optimizer's rate `lr` (babbling.lr is the loop's eta)
        kw["lr"] = kw.pop("adam_lr")
    return kw


class LLM:
    """type = "llm" (the default): the locally linear map with prototype insertion (Sec. 6.2.3). Run default
    rule "blend" (issue 11; the constructor's default stays "local", so old checkpoints resume as they were).
    Run default kernel "fused" (issue 28, llm_fused.py: the numba step; README "Speed") where numba is installed
    (extra [fast]), else "eager" without a warning; both are the same formulas and agree to float
    rounding (tests/test_reference.py, tests/test_llm_fused.py). The constructor's default stays "eager", so a
    checkpoint recorded without the key resumes as it ran; the 5fd1412 fixture configs say kernel = "eager"."""

    keys: ClassVar[dict] = {"type": str, "radius": (int, float, str), "capacity": int, "max_units": int, "rule": str,
                            "kernel": str}
    DEFAULTS: ClassVar[dict] = {"rule": "blend"}

    def build(self, sec, task, dtype):
        from ..learners import llm_fused
        from ..learners.llm import LocallyLinearMap

        kw = {**self.DEFAULTS, "kernel": llm_fused.run_default(),
              **_given(sec, "capacity", "max_units", "rule", "kernel")}
        if "radius" in sec:
            kw["radius"] = _radius(sec["radius"], task.reach)
        return LocallyLinearMap(task.trials, task.in_dim, task.out_dim, task.home, task.x_home, dtype=dtype, **kw)


class Poly:
    """type = "poly": a polynomial (Sec. 5.4) by RLS or gradient. Run defaults (the constructor's stay the old ones,
    so old checkpoints resume as they were): degree 6, forgetting 0.9998 with the trace of P capped at 1e5 against
    windup; measured (benchmarks/learners.py, 20 trials x 3000): planar5 6.9 mm, planar20 9.0 mm, UR5 2.8 mm."""

    keys: ClassVar[dict] = {"type": str, "degree": int, "online": str, "forgetting": NUM, "prior": NUM, "max_trace": NUM}
    DEFAULTS: ClassVar[dict] = {"degree": 6, "forgetting": 0.9998, "max_trace": 1e5}

    def build(self, sec, task, dtype):
        from ..learners.polynomial import Polynomial

        kw = {**self.DEFAULTS, **_given(sec, "degree", "online", "forgetting", "prior", "max_trace")}
        return Polynomial(task.trials, task.in_dim, task.out_dim, home=task.home, dtype=dtype, **kw)


ENSEMBLE_KEYS = {"seed": int, "input_scale": NUM, "adam_lr": NUM, "replay": int, "batch": int, "lr_decay": NUM,
                 "steps": int, "output_scale": NUM, "weight_decay": NUM, "late_batch": int, "late_after": int,
                 "average": NUM, "average_after": int,
                 "weighted_replay": bool, "late_every": int}   # learners/ensemble.py


class Mlp:
    """type = "mlp": a batched MLP trained by Adam on a bounded replay. Run defaults (issue 29; the constructor's
    stay the old ones, batch 64 and nothing else, so old checkpoints resume as they were): minibatch 1024 for the
    first 625 samples, then falling as 1024 * 625 / t to 32, steps on every second sample from there, draws by
    weight, the hand-written kernel, and the acting model a Polyak average (0.998) from sample 2500 on. The
    issue 11 run defaults (batch 1024 on every step) are batch = late_batch = 1024, kernel = "autograd",
    weighted_replay = false, late_every = 1, average = 0 (0: no average). Measured (benchmarks/learners.py, 20
    trials x 3000, 2026-12-19): S50 20 / 20 (planar 5 / 20), D^X_3000 3.4 / 4.8 mm, 16-30x the issue 11 settings'
    trial-samples/s (late_after 250 was faster but missed: S50 25 on planar 5, 5.6 mm on planar 20); README,
    "The MLP at a fraction of its cost"."""

    keys: ClassVar[dict] = {"type": str, "hidden": list, "activation": str, "kernel": str, **ENSEMBLE_KEYS}
    DEFAULTS: ClassVar[dict] = {"batch": 1024, "late_after": 625, "late_batch": 32, "late_every": 2,
                                "weighted_replay": True, "kernel": "manual", "average": 0.998, "average_after": 2500}

    def build(self, sec, task, dtype):
        from ..learners.mlp import MLP

        kw = {**self.DEFAULTS, **_given(sec, "hidden", "activation", "kernel", *ENSEMBLE_KEYS)}
        if kw.get("average") == 0:          # [learner] average = 0: the acting model is the trained one
            kw["average"] = None
        if "hidden" in kw:
            kw["hidden"] = tuple(int(h) for h in kw["hidden"])
        return MLP(task.trials, task.in_dim, task.out_dim, home=task.home, x_home=task.x_home, dtype=dtype, **kw)


class Net:
    """type = "package.module:function": a user's single-trial network, replicated over the trials (Ensemble)."""

    keys: ClassVar[dict] = {"type": str, **ENSEMBLE_KEYS}

    def build(self, sec, task, dtype):
        from ..learners.ensemble import Ensemble

        kw = _given(sec, *ENSEMBLE_KEYS)
        if kw.get("average") == 0:
            kw["average"] = None
        try:
            return Ensemble(sec["type"], task.trials, task.in_dim, task.out_dim, home=task.home, x_home=task.x_home,
                            dtype=dtype, **kw)
        except ValueError as e:
            raise ConfigError(f"learner.type {sec['type']!r}: {e}") from None


class Record:
    """class = "package.module.Class", args = {...}: any Learner subclass by its recorded constructor arguments."""

    keys: ClassVar[dict] = {"class": str, "args": dict}

    def build(self, sec, task, dtype):
        return from_record(sec, dtype)


LEARNERS = {"llm": LLM(), "poly": Poly(), "mlp": Mlp()}
NET, RECORD = Net(), Record()


def learner_type(sec: dict):
    """The type of a [learner] section: a record (class + args), a user's network (type with ':') or LEARNERS."""
    if "class" in sec:
        return RECORD
    name = sec.get("type", "llm")
    if ":" in name:
        return NET
    if name not in LEARNERS:
        raise ConfigError(f"unknown learner.type {name!r}; use one of {', '.join(LEARNERS)} or a network's import "
                          "path 'package.module:function'")
    return LEARNERS[name]


def build_model(sec: dict, task: Task, dtype=torch.float32) -> Learner:
    """[learner] -> the learned model for `task`. A constructor's ValueError is about the section's values."""
    kind = learner_type(sec)
    try:
        model = kind.build(sec, task, dtype)
    except ConfigError:
        raise
    except ValueError as e:
        raise ConfigError(f"learner ({sec.get('class') or sec.get('type', 'llm')}): {e}") from None
    if (model.in_dim, model.out_dim) != (task.in_dim, task.out_dim):
        raise ConfigError(f"the learner maps {model.in_dim} -> {model.out_dim}, but the plant observes {task.in_dim} "
                          f"and has {task.out_dim} actions")
    return model


def build_learner(sec: dict, trials: int, plant, dtype=torch.float32, coords: str = "cartesian") -> Learner:
    """[learner] -> an inverse model for `plant` starting at g = q_home, taking cartesian goals (for coords
    "psi" an InternalCoordinates around a model built in psi)."""
    return join(build_model(sec, task_for(plant, trials, coords), dtype), coords)


def split(learner: Learner) -> tuple[Learner, str]:
    """(model, coords): the learned model and the coordinates it learns in (InternalCoordinates: its inner)."""
    if isinstance(learner, InternalCoordinates):
        return learner.inner, learner.transform
    return learner, "cartesian"


def join(model: Learner, coords: str) -> Learner:
    """The learner that takes cartesian goals for a model that learns in `coords`."""
    return model if coords == "cartesian" else InternalCoordinates(model, coords)


def record(learner: Learner) -> dict:
    """A learner's record: its class and recorded constructor arguments (nested learners as records)."""
    return {"class": f"{type(learner).__module__}.{type(learner).__qualname__}", "args": learner.config()}


def from_record(rec: dict, dtype=torch.float32) -> Learner:
    """cls(**args) for a record, with dtype where the constructor takes one; nested records rebuilt first."""
    name = rec["class"]
    mod, _, attr = name.rpartition(".")
    try:
        cls = importlib.import_module(mod)
        for part in attr.split("."):
            cls = getattr(cls, part)
    except (ImportError, AttributeError, ValueError):
        raise ConfigError(f"learner class {name} cannot be imported here") from None
    if not (isinstance(cls, type) and issubclass(cls, Learner)):
        raise ConfigError(f"{name} is not a gbtorch Learner")
    args = {k: from_record(v, dtype) if isinstance(v, dict) and set(v) == {"class", "args"} else v
            for k, v in rec.get("args", {}).items()}
    if "dtype" in inspect.signature(cls).parameters:
        args["dtype"] = dtype
    try:
        return cls(**args)
    except TypeError as e:
        raise ConfigError(f"learner {name} cannot be rebuilt from its recorded arguments: {e}") from None
