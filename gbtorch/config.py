"""Configuration as data: a preset TOML (or CLI flags) -> plant, goals, learner and loop parameters.

Every section and key is checked against SCHEMA, so a typo or a wrong type is a one-line error that
names the key. Defaults are the thesis's ch. 6 values (OnlineParams cites them).
"""
from __future__ import annotations

import copy
import math
from pathlib import Path

import torch

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from .babbling.goals import box_goals, grid_goals
from .babbling.online import OnlineParams

NUM = (int, float)
LIST = (list,)
SCHEMA = {
    "name": str,
    "description": str,
    "plant": {"type": str, "dof": int, "length": NUM, "urdf": str, "ee": str, "coords": str, "joints": LIST,
              "home": LIST, "lower": LIST, "upper": LIST, "backend": str},
    "goals": {"x": LIST, "y": LIST, "z": LIST, "points": LIST, "file": str, "box": dict},
    "learner": {"type": str, "radius": NUM, "capacity": int, "max_units": int},
    "babbling": {"L": int, "p_home": NUM, "sigma": NUM, "sigma_delta": NUM, "sigma_b": NUM, "sigma_delta_b": NUM,
                 "lr": NUM},
    "run": {"trials": int, "movements": int, "eval_every": int, "seed": int, "device": str, "dtype": str},
}
DEFAULT_RUN = {"trials": 10, "movements": 1000, "eval_every": 10, "seed": 0, "device": "cpu", "dtype": "float32"}


class ConfigError(ValueError):
    """A preset or flag that cannot be used, with a message naming the key."""


def _typename(t) -> str:
    ts = t if isinstance(t, tuple) else (t,)
    return " or ".join("number" if x is float else x.__name__ for x in ts if not (x is int and float in ts))


def validate(cfg: dict, source: str = "preset") -> dict:
    """Check sections, keys and value types against SCHEMA; returns cfg."""
    for key, val in cfg.items():
        if key not in SCHEMA:
            raise ConfigError(f"{source}: unknown key {key!r}; known: {', '.join(SCHEMA)}")
        spec = SCHEMA[key]
        if isinstance(spec, dict):
            if not isinstance(val, dict):
                raise ConfigError(f"{source}: [{key}] must be a table")
            for k, v in val.items():
                if k not in spec:
                    raise ConfigError(f"{source}: unknown key {key}.{k!r}; known in [{key}]: {', '.join(spec)}")
                t = spec[k]
                if isinstance(v, bool) or not isinstance(v, t):
                    raise ConfigError(f"{source}: {key}.{k} must be {_typename(t)}, got {type(v).__name__} {v!r}")
        elif not isinstance(val, spec):
            raise ConfigError(f"{source}: {key} must be {_typename(spec)}")
    return cfg


def load_preset(path) -> dict:
    """Read and validate a preset TOML; relative file paths inside it are resolved against the repo/preset."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"preset not found: {p}")
    try:
        cfg = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None
    validate(cfg, str(p))
    cfg = copy.deepcopy(cfg)
    base = p.resolve().parent
    for sec, key in (("plant", "urdf"), ("goals", "file")):
        rel = cfg.get(sec, {}).get(key)
        if rel and not Path(rel).is_absolute():
            cand = [base / rel, base.parent / rel, Path.cwd() / rel]
            hit = next((c for c in cand if c.exists()), cand[0])
            cfg[sec][key] = str(hit)
    return cfg


def dtype_of(name: str) -> torch.dtype:
    try:
        return {"float32": torch.float32, "float64": torch.float64}[name]
    except KeyError:
        raise ConfigError(f"dtype must be float32 or float64, got {name!r}") from None


def device_of(name: str) -> torch.device:
    """A torch device, with a clear error where it is not available."""
    try:
        dev = torch.device(name)
    except RuntimeError:
        raise ConfigError(f"unknown device {name!r} (use cpu or cuda)") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda was asked for but CUDA is not available on this machine (use --device cpu)")
    return dev


def build_plant(pcfg: dict, dtype=torch.float32):
    """[plant] -> Plant."""
    from .plants.planar import PlanarArm
    from .plants.urdf import UrdfPlant

    kind = pcfg.get("type", "urdf" if "urdf" in pcfg else "planar")
    lim = {k: pcfg[k] for k in ("lower", "upper", "home") if k in pcfg}
    if kind == "planar":
        if "dof" not in pcfg:
            raise ConfigError("plant.dof is required for a planar plant")
        return PlanarArm(pcfg["dof"], length=pcfg.get("length", 1.0), coords=pcfg.get("coords", "xy"), dtype=dtype, **lim)
    if kind == "urdf":
        if "urdf" not in pcfg or "ee" not in pcfg:
            raise ConfigError("a urdf plant needs plant.urdf (file) and plant.ee (end-effector link)")
        return UrdfPlant(pcfg["urdf"], pcfg["ee"], coords=pcfg.get("coords", "xyz"), joints=pcfg.get("joints"),
                         backend=pcfg.get("backend", "fused"), dtype=dtype, **lim)
    raise ConfigError(f"unknown plant.type {kind!r}; use planar or urdf")


def build_goals(gcfg: dict, n: int, coords: str = "xyz", dtype=torch.float32) -> torch.Tensor:
    """[goals] -> (K, n): per-axis value lists (x, y, z as observed), explicit points, a file, or a box."""
    if "points" in gcfg:
        goals = torch.tensor(gcfg["points"], dtype=dtype)
    elif "file" in gcfg:
        goals = read_goals_file(gcfg["file"], dtype)
    elif "box" in gcfg:
        b = gcfg["box"]
        unknown = set(b) - {"centre", "size", "points"}
        if unknown or not {"centre", "size", "points"} <= set(b):
            raise ConfigError("goals.box needs exactly centre, size, points")
        goals = box_goals(b["centre"], b["size"], b["points"], dtype=dtype)
    else:
        axes = [gcfg[c] for c in coords if c in gcfg]
        if len(axes) != len(coords):
            raise ConfigError(f"goals: give one value list per observed coordinate ({', '.join(coords)}), "
                              "or points / file / box")
        goals = grid_goals(*axes, dtype=dtype)
    if goals.dim() != 2 or goals.shape[1] != n:
        raise ConfigError(f"goals have dimension {tuple(goals.shape)[1:]} but the plant observes {n} coordinates")
    if not torch.isfinite(goals).all():
        raise ConfigError("goals contain NaN or inf")
    return goals


def read_goals_file(path, dtype=torch.float32) -> torch.Tensor:
    """Goals from a text/CSV file (one goal per row, comma or whitespace separated) or a .pt/.npy file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"goals file not found: {p}")
    if p.suffix == ".npy":
        import numpy as np

        return torch.as_tensor(np.load(p), dtype=dtype)
    if p.suffix == ".pt":
        return torch.as_tensor(torch.load(p, weights_only=True), dtype=dtype)
    rows = []
    for line in p.read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            try:
                rows.append([float(v) for v in line.replace(",", " ").split()])
            except ValueError:
                raise ConfigError(f"goals file {p}: cannot read row {line!r}") from None
    if not rows or len({len(r) for r in rows}) != 1:
        raise ConfigError(f"goals file {p}: needs rows of equal length")
    return torch.tensor(rows, dtype=dtype)


def parse_goal_spec(spec: str, dtype=torch.float32) -> torch.Tensor:
    """`lo:hi:num,lo:hi:num[,...]` (one linspace per coordinate, product) or a goals file path."""
    if Path(spec).is_file():
        return read_goals_file(spec, dtype)
    try:
        axes = []
        for part in spec.split(","):
            lo, hi, num = part.split(":")
            num = int(num)
            axes.append([float(lo)] if num == 1 else
                        [float(lo) + (float(hi) - float(lo)) * i / (num - 1) for i in range(num)])
    except ValueError:
        raise ConfigError(f"--goals {spec!r}: expected a file or 'lo:hi:num,lo:hi:num' per coordinate") from None
    return grid_goals(*axes, dtype=dtype)


def build_params(bcfg: dict) -> OnlineParams:
    p = OnlineParams(**{k: (float(v) if k != "L" else int(v)) for k, v in bcfg.items()})
    if p.L < 1 or not 0 <= p.p_home <= 1 or p.lr <= 0 or p.sigma < 0 or p.sigma_delta < 0:
        raise ConfigError(f"babbling parameters out of range: {p}")
    return p


def build_learner(lcfg: dict, trials: int, plant, dtype=torch.float32):
    """[learner] -> an inverse model starting at g = q_home."""
    from .learners.llm import LocallyLinearMap

    kind = lcfg.get("type", "llm")
    if kind == "llm":
        kw = {k: lcfg[k] for k in ("radius", "capacity", "max_units") if k in lcfg}
        return LocallyLinearMap(trials, plant.outcome_dim, plant.action_dim, plant.home, plant.home_outcome(),
                                dtype=dtype, **kw)
    raise ConfigError(f"unknown learner.type {kind!r}; use llm")


def run_settings(cfg: dict) -> dict:
    return {**DEFAULT_RUN, **cfg.get("run", {})}


def coords_of(plant) -> str:
    return getattr(plant, "coords", "xyz"[: plant.outcome_dim])
