"""[goals] -> a goal set (K, n): per-axis value lists, explicit points, a file, a box, or auto goals around
the home effector (babbling/goals.py); validated against the plant when one is given."""
from __future__ import annotations

import math
from pathlib import Path

import torch

from ..babbling.goals import box_goals, grid_goals
from ..errors import ConfigError

KEYS = {"x": list, "y": list, "z": list, "theta": list, "points": list, "file": str, "box": dict, "check": str,
        "auto": (bool, int, float), "angle": (int, float), "orientation": str}
ORIENTATIONS = ("rotvec", "quat")    # pose goals given as position + rotation vector (radians) or + quaternion x y z w
KINDS = ("x", "y", "z", "points", "file", "box")    # besides auto: the ways to give goals


def build_goals(gcfg: dict, n: int, coords: str = "xyz", dtype=torch.float32, plant=None, layout=None) -> torch.Tensor:
    """[goals] -> (K, n): per-axis value lists (x, y, z as observed), explicit points, a file, a box, or
    auto = true | SIZE (a reachable grid around the home effector, babbling/goals.auto_goals).
    With `plant` (and goals.check not "off") the set is validated against it: an error if the home outcome
    is far outside, a warning for goals a sampled workspace estimate cannot reach (babbling/goals.py)."""
    from ..babbling.goals import GoalSetError, check_goals
    from ..plants.pose import layout_of

    layout = layout or (layout_of(plant) if plant is not None else None)
    if "+" in coords and layout is None:
        raise ConfigError(f"goals for pose coords {coords!r} need the plant (its rot_scale)")
    if layout is None and ("orientation" in gcfg or "angle" in gcfg or "theta" in gcfg):
        raise ConfigError("goals.orientation, goals.angle and goals.theta apply to pose coords only "
                          "(plant.coords like 'xyz+rot' or 'xy+theta')")
    if "auto" in gcfg:
        goals = _auto(gcfg, plant, dtype)
        if layout is not None:
            _check_orientations(layout, goals)
        return goals
    orientation = gcfg.get("orientation")
    if orientation is not None and orientation not in ORIENTATIONS:
        raise ConfigError(f"goals.orientation must be 'rotvec' (radians) or 'quat' (x y z w), got {orientation!r}")
    if "points" in gcfg:             # without goals.orientation: outcome units, as a run's spec writes them
        goals = torch.tensor(gcfg["points"], dtype=dtype)
    elif "file" in gcfg:
        goals = read_goals_file(gcfg["file"], dtype)
        orientation = orientation or file_orientation(gcfg["file"])
        if layout is not None and orientation is None:
            raise ConfigError(f"goals file {gcfg['file']}: pose goals need their orientation stated: a header line "
                              "'# orientation: rotvec' (position + rotation vector, radians) or '# orientation: "
                              "quat' (position + quaternion x y z w), or goals.orientation")
    elif layout is not None and ("box" in gcfg or not {"x", "y", "z", "theta"} & set(gcfg)):
        raise ConfigError(f"goals for pose coords {coords!r}: give auto, a file, points, or (planar) x, y and theta "
                          "lists (theta in radians from the reference); a box is positions only")
    elif "box" in gcfg:
        b = gcfg["box"]
        if set(b) != {"centre", "size", "points"}:
            raise ConfigError("goals.box needs exactly centre, size, points")
        try:
            goals = box_goals(b["centre"], b["size"], b["points"], dtype=dtype)
        except ValueError as e:
            raise ConfigError(f"goals.box: {e}") from None
    else:
        from ..plants.pose import component_names

        names = component_names(coords) if layout is not None else list(coords)
        axes = [gcfg[c] for c in names if c in gcfg]
        if len(axes) != len(names):
            raise ConfigError(f"goals: give one value list per observed coordinate ({', '.join(names)}), "
                              "or points / file / box / auto")
        goals = grid_goals(*axes, dtype=dtype)
        orientation = "rotvec" if layout is not None else None
    if layout is not None and orientation is not None:
        goals = _pose_from_radians(goals, layout, orientation, dtype)
    if goals.dim() != 2 or goals.shape[1] != n:
        raise ConfigError(f"goals have dimension {tuple(goals.shape)[1:]} but the plant observes {n} coordinates")
    if not torch.isfinite(goals).all():
        raise ConfigError("goals contain NaN or inf")
    if layout is not None:
        _check_orientations(layout, goals)
    check = gcfg.get("check", "on")
    if check not in ("on", "off"):
        raise ConfigError(f"goals.check must be 'on' or 'off', got {check!r}")
    if plant is not None and check == "on":
        try:
            check_goals(plant, goals)
        except GoalSetError as e:
            raise ConfigError(str(e)) from None
    return goals


def _check_orientations(layout, goals: torch.Tensor) -> None:
    from ..plants.pose import check_goal_orientations

    try:
        check_goal_orientations(layout, goals)
    except ValueError as e:
        raise ConfigError(str(e)) from None


def _pose_from_radians(goals: torch.Tensor, layout, orientation: str, dtype) -> torch.Tensor:
    """Rows of position + rotation vector (radians) or + quaternion (x y z w) -> outcome units."""
    from ..plants.pose import goals_from_radians, rotvec_of_quat

    want = layout.npos + (4 if orientation == "quat" and layout.kind == "rot" else layout.nrot)
    if goals.dim() != 2 or goals.shape[1] != want:
        raise ConfigError(f"pose goals ({orientation}) need {want} values per goal (position, then "
                          f"{'quaternion x y z w' if want - layout.npos == 4 else 'orientation in radians'}), "
                          f"got {tuple(goals.shape)[1:]}")
    if want - layout.npos == 4:
        if not torch.isfinite(goals).all() or bool((goals[:, layout.npos:].norm(dim=-1) < 1e-9).any()):
            raise ConfigError("pose goals: a quaternion is zero or not finite")
        goals = torch.cat((goals[:, :layout.npos], rotvec_of_quat(goals[:, layout.npos:].double()).to(dtype)), 1)
    return goals_from_radians(layout, goals).to(dtype)


def file_orientation(path) -> str | None:
    """The orientation a goals text file states in a header line '# orientation: rotvec | quat', or None."""
    p = Path(path)
    if p.suffix in (".npy", ".pt") or not p.is_file():
        return None
    for line in p.read_text(errors="replace").splitlines()[:20]:
        key, _, val = line.strip().lstrip("#").partition(":")
        if line.strip().startswith("#") and key.strip().lower() == "orientation":
            val = val.split("#")[0].strip().lower()
            if val not in ORIENTATIONS:
                raise ConfigError(f"goals file {p}: orientation must be 'rotvec' or 'quat', got {val!r}")
            return val
    return None


def _auto(gcfg: dict, plant, dtype) -> torch.Tensor:
    from ..babbling.goals import GoalSetError, auto_goals

    other = sorted(set(gcfg) & set(KINDS))
    if other:
        raise ConfigError(f"goals.auto and goals.{other[0]} exclude each other: give one kind of goals")
    a = gcfg["auto"]
    if a is False or (not isinstance(a, bool) and not (math.isfinite(a) and a > 0)):
        raise ConfigError(f"goals.auto must be true (size from the reach) or a box edge > 0 in metres, got {a!r}")
    if plant is None:
        raise ConfigError("goals.auto needs the plant (auto goals are built around its home effector)")
    angle = gcfg.get("angle")
    if angle is not None and not (math.isfinite(angle) and 0 < angle <= 90):
        raise ConfigError(f"goals.angle (degrees about each reference axis, pose auto goals) must be in (0, 90], got {angle!r}")
    try:
        return auto_goals(plant, None if a is True else float(a), dtype=dtype,
                          angle=None if angle is None else math.radians(angle))
    except GoalSetError as e:
        raise ConfigError(str(e)) from None


def read_goals_file(path, dtype=torch.float32) -> torch.Tensor:
    """Goals from a text/CSV file (one goal per row, comma or whitespace separated) or a .pt/.npy file;
    a ConfigError says what is wrong: not found, empty, a row that is no numbers, rows of unequal length."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"goals file not found: {p}")
    if p.suffix in (".npy", ".pt"):
        try:
            if p.suffix == ".npy":
                import numpy as np

                goals = torch.as_tensor(np.load(p), dtype=dtype)
            else:
                goals = torch.as_tensor(torch.load(p, weights_only=True), dtype=dtype)
        except Exception as e:  # noqa: BLE001 - numpy/torch raise assorted errors on bad files
            raise ConfigError(f"goals file {p}: cannot read it ({type(e).__name__}: {e})") from None
        if goals.dim() != 2 or goals.shape[0] == 0:
            raise ConfigError(f"goals file {p}: expected a (K, n) table of K >= 1 goals, got shape {tuple(goals.shape)}")
        return goals
    rows = []
    for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
        line = line.split("#")[0].strip()
        if line:
            try:
                rows.append([float(v) for v in line.replace(",", " ").split()])
            except ValueError:
                raise ConfigError(f"goals file {p}: line {i} is not numbers: {line!r}") from None
            if len(rows[-1]) != len(rows[0]):
                raise ConfigError(f"goals file {p}: line {i} has {len(rows[-1])} values, the first goal has "
                                  f"{len(rows[0])}: every row must be one goal with the same coordinates")
    if not rows:
        raise ConfigError(f"goals file {p} is empty: expected one goal per row (comma or space separated)")
    return torch.tensor(rows, dtype=dtype)
