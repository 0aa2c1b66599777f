"""Configuration as data: a preset TOML (or CLI flags) as a checked dict of sections.

Each section is checked against its own keys: [goals], [babbling] and [run] here, [plant] and [learner]
against the keys of their type (gbtorch.spec.plants, gbtorch.spec.learners), so a typo or a wrong type is
a one-line error that names the key. Defaults are the thesis's ch. 6 values (OnlineParams cites them).
gbtorch.spec.build turns a config into plant, goals, learner and loop.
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

from .babbling.online import OnlineParams, params_from_dict
from .errors import ConfigError
from .spec import goals as _goals
from .spec import learners as _learners
from .spec import plants as _plants
from .spec.goals import build_goals, read_goals_file  # noqa: F401 - the preset-level builders, here for callers
from .spec.learners import AUTO_RADIUS, auto_radius, build_learner  # noqa: F401
from .spec.plants import build_plant  # noqa: F401

NUM = (int, float)
BABBLING = {"L": int, "p_home": NUM, "sigma": NUM, "sigma_delta": NUM, "sigma_b": NUM, "sigma_delta_b": NUM,
            "lr": NUM, "delta_psi": NUM, "delta_q": NUM, "goal_selection": str,
            "explore_gain": NUM, "explore_from": int, "explore_until": int,      # re-exploration (issue 24)
            "coords": str}   # the coordinates the loop explores and learns in: cartesian or psi (Sec. 7.2)
RUN = {"trials": int, "movements": int, "eval_every": int, "seed": int, "device": str, "dtype": str}
SECTIONS = {"name": str, "description": str, "plant": dict, "goals": _goals.KEYS, "learner": dict,
            "babbling": BABBLING, "run": RUN}
RUN_MIN = {"trials": 1, "movements": 1, "eval_every": 1, "seed": 0}
DEFAULT_RUN = {"trials": 10, "movements": 1000, "eval_every": 10, "seed": 0, "device": "cpu", "dtype": "float32"}
MOVED = {("learner", "coords"): ("babbling", "coords")}   # old place (presets before issue 12) -> where it belongs


def _types(t) -> tuple:
    return t if isinstance(t, tuple) else (t,)


def _typename(t) -> str:
    ts = _types(t)
    return " or ".join("number" if x is float else "string" if x is str else x.__name__
                       for x in ts if not (x is int and float in ts))


def _union(tables) -> dict:
    out: dict = {}
    for table in tables:
        for k, t in table.items():
            out[k] = tuple(dict.fromkeys((*out.get(k, ()), *_types(t))))
    return out


# every key any type of a section has, for tools that address a key by path (sweeps); validate() checks a
# [plant] or [learner] section against its own type's keys
SCHEMA = {**SECTIONS,
          "plant": _union(k.keys for k in _plants.PLANTS.values() if not isinstance(k, _plants.Wrapped)),
          "learner": _union(k.keys for k in (*_learners.LEARNERS.values(), _learners.NET))}


def _keys_of(name: str, sec: dict) -> tuple[dict, str | None]:
    """The keys section `name` may have, and for a typed section ([plant], [learner]) which type it is."""
    if name == "plant":
        kind = _plants.plant_type(sec)
        return kind.keys, f"plant type {kind.name!r}"
    if name == "learner":
        kind = _learners.learner_type(sec)
        return kind.keys, "a learner record" if "class" in sec else f"learner type {sec.get('type', 'llm')!r}"
    return SECTIONS[name], None


def _check_value(source: str, path: str, t, v) -> None:
    ts = _types(t)
    if (isinstance(v, bool) and bool not in ts and object not in ts) or not isinstance(v, ts):
        raise ConfigError(f"{source}: {path} must be {_typename(t)}, got {type(v).__name__} {v!r}")
    if isinstance(v, float) and not math.isfinite(v):
        raise ConfigError(f"{source}: {path} must be a finite number, got {v}")


def _check_section(source: str, name: str, sec: dict) -> None:
    keys, kind = _keys_of(name, sec)
    for k, v in sec.items():
        if k not in keys and k in SCHEMA[name]:
            raise ConfigError(f"{source}: {name}.{k} does not apply to {kind}; its keys: {', '.join(keys)}")
        if k not in keys:
            raise ConfigError(f"{source}: unknown key {name}.{k!r}; known "
                              f"{f'in [{name}]' if kind is None else f'for {kind}'}: {', '.join(keys)}")
        _check_value(source, f"{name}.{k}", keys[k], v)
        low = RUN_MIN.get(k) if name == "run" else None
        if low is not None and v < low:
            raise ConfigError(f"{source}: run.{k} must be >= {low}, got {v}")


def moved_keys(cfg: dict) -> dict:
    """cfg with keys from their old place in MOVED (learner.coords) moved to where they belong; a copy."""
    cfg = dict(cfg)
    for (old, key), (new, key2) in MOVED.items():
        if isinstance(cfg.get(old), dict) and key in cfg[old]:
            cfg[old], cfg[new] = dict(cfg[old]), dict(cfg.get(new, {}))
            cfg[new].setdefault(key2, cfg[old].pop(key))
    return cfg


def validate(cfg: dict, source: str = "preset") -> dict:
    """Check sections, keys and value types (each section against its own keys); returns cfg with moved keys
    in their new place (moved_keys)."""
    for key, val in cfg.items():
        if key not in SECTIONS:
            raise ConfigError(f"{source}: unknown key {key!r}; known: {', '.join(SECTIONS)}")
        if SECTIONS[key] is str:
            if not isinstance(val, str):
                raise ConfigError(f"{source}: {key} must be string")
        elif not isinstance(val, dict):
            raise ConfigError(f"{source}: [{key}] must be a table")
    cfg = moved_keys(cfg)
    for key, val in cfg.items():
        if isinstance(val, dict):
            _check_section(source, key, val)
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
    cfg = copy.deepcopy(validate(cfg, str(p)))
    base = p.resolve().parent
    for sec, key in (("plant", "urdf"), ("goals", "file")):
        rel = cfg.get(sec, {}).get(key)
        if rel and not Path(rel).is_absolute():
            cand = [base / rel, base.parent / rel, Path.cwd() / rel]
            cfg[sec][key] = str(next((c for c in cand if c.exists()), cand[0]))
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


def run_settings(cfg: dict) -> dict:
    return {**DEFAULT_RUN, **cfg.get("run", {})}


INT_PARAMS = ("L", "explore_from", "explore_until")     # [babbling] keys that are counts


def build_params(bcfg: dict) -> OnlineParams:
    """[babbling] -> the loop's parameters (coords is the loop's coordinates, see loop_coords)."""
    bad = [k for k, v in bcfg.items() if isinstance(v, float) and not math.isfinite(v)]
    if bad:
        raise ConfigError(f"babbling.{bad[0]} must be a finite number, got {bcfg[bad[0]]}")
    if ("delta_psi" in bcfg) != ("delta_q" in bcfg) or not all(bcfg.get(k, 1) > 0 for k in ("delta_psi", "delta_q")):
        raise ConfigError("babbling.delta_psi and babbling.delta_q (Algorithm 3 step lengths) go together and must be > 0")
    try:
        p = params_from_dict({k: v if isinstance(v, str) else int(v) if k in INT_PARAMS else float(v)
                              for k, v in bcfg.items() if k != "coords"})
    except ValueError as e:                                   # e.g. an unknown goal_selection
        raise ConfigError(f"babbling: {e}") from None
    if p.L < 1 or not 0 <= p.p_home <= 1 or p.lr <= 0 or p.sigma < 0 or p.sigma_delta < 0:
        raise ConfigError(f"babbling parameters out of range: {p}")
    return p


def loop_coords(cfg: dict) -> str:
    """The coordinates the loop explores and learns in: "cartesian" or "psi" (Sec. 7.2); learner.coords, where
    presets before issue 12 put it, counts too."""
    return moved_keys(cfg).get("babbling", {}).get("coords", "cartesian")


def coords_of(plant) -> str:
    """The observed coordinates' names of a built plant (for goal axis lists)."""
    return _plants.coords_of(_plants.section_of(plant), plant)
