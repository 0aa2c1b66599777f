"""Command-line values shared by the commands (train, eval, info): goals and home given as flags, negative
values without '=', and the range checks of numeric flags."""
from __future__ import annotations

import math
from pathlib import Path

import torch

from .babbling.goals import grid_goals
from .errors import ConfigError
from .spec.goals import read_goals_file


def join_negative_values(argv, flags=("--goals", "--home")) -> list:
    """`--goals -0.06:0.14:4,...` -> `--goals=-0.06:0.14:4,...`: argparse reads a value that starts with
    '-' as a flag; for these flags a following '-<digit>' or '-.' is always meant as the value."""
    argv, out, i = [str(a) for a in argv], [], 0
    while i < len(argv):
        a = argv[i]
        if a in flags and i + 1 < len(argv) and argv[i + 1][:1] == "-" and argv[i + 1][1:2] in tuple("0123456789."):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def home_value(spec: str):
    """--home: 'auto' | 'mid' | 'zero' -> that string; 'v1,v2,...' -> finite floats (URDF units)."""
    s = spec.strip().lower()
    if s in ("auto", "mid", "zero"):
        return s
    try:
        vals = [float(v) for v in spec.split(",")]
    except ValueError:
        raise ConfigError(f"--home {spec!r}: expected auto, mid, zero or comma-separated joint values") from None
    if not all(math.isfinite(v) for v in vals):
        raise ConfigError(f"--home {spec!r}: joint values must be finite numbers")
    return vals


def parse_auto_goals(spec: str):
    """`auto` -> True, `auto:SIZE` -> SIZE (metres, finite, > 0); anything else -> None (not auto goals)."""
    s = spec.strip()
    if s.lower() == "auto":
        return True
    if not s.lower().startswith("auto:"):
        return None
    try:
        size = float(s[5:])
    except ValueError:
        size = math.nan
    if not (math.isfinite(size) and size > 0):
        raise ConfigError(f"--goals {spec!r}: auto:SIZE needs a box edge SIZE > 0 in metres, e.g. auto:0.2")
    return size


def parse_goal_spec(spec: str, dtype=torch.float32) -> torch.Tensor:
    """`lo:hi:num,lo:hi:num[,...]` (one linspace per coordinate, product) or a goals file path."""
    if Path(spec).is_file():
        return read_goals_file(spec, dtype)
    if ":" not in spec or Path(spec).suffix.lower() in (".csv", ".txt", ".npy", ".pt", ".dat", ".tsv"):
        raise ConfigError(f"goals file not found: {spec} (or give lo:hi:num per coordinate, or auto)")
    axes = []
    for part in spec.split(","):
        try:
            lo, hi, num = part.split(":")
            lo, hi, num = float(lo), float(hi), int(num)
        except ValueError:
            raise ConfigError(f"--goals {spec!r}: expected a file, auto[:SIZE] or 'lo:hi:num,lo:hi:num' per "
                              "coordinate") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or num < 1:
            raise ConfigError(f"--goals {spec!r}: {part!r} needs finite lo, hi and num >= 1")
        axes.append([lo] if num == 1 else [lo + (hi - lo) * i / (num - 1) for i in range(num)])
    return grid_goals(*axes, dtype=dtype)


def goals_section(spec: str) -> dict:
    """--goals as a [goals] table: {"auto": True | SIZE} or {"points": [...]} (a grid or a file)."""
    from .spec.goals import file_orientation

    auto = parse_auto_goals(spec)
    if auto is not None:
        return {"auto": auto}
    sec = {"points": parse_goal_spec(spec, torch.float64).tolist()}
    orientation = file_orientation(spec) if Path(spec).is_file() else None     # pose goals (issue 25)
    return {**sec, "orientation": orientation} if orientation else sec


def check_counts(args, counts) -> None:
    """Range-check numeric flags before any work: counts is (attribute, lowest value, what it counts) for each
    whole-number flag; args.lr, where present, must be a finite number > 0. NaN and inf are never accepted."""
    for key, low, what in counts:
        v = getattr(args, key, None)
        if v is not None and v < low:
            raise ConfigError(f"--{key.replace('_', '-')} must be a whole number >= {low} ({what}), got {v}")
    lr = getattr(args, "lr", None)
    if lr is not None and not (math.isfinite(lr) and lr > 0):
        raise ConfigError(f"--lr must be a finite number > 0 (the learning rate eta, e.g. 0.1), got {lr}")
