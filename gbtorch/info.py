"""`gbtorch info ROBOT_OR_URDF [--ee LINK]`: what gbtorch sees of a robot, on one screen.

    gbtorch info                              # the shipped robots' short names (offline) and whether installed
    gbtorch info z1                           # links, actuated joints with types and limits, leaf links
    gbtorch info z1 --ee gripperStator        # + chosen home, f(q_home), reach, the auto goal box
    gbtorch info ur5 --ee tool0 --home zero   # the same for another home (auto, mid, zero or values)
    python train.py z1 --ee gripperStator --info   # the same from train.py (takes its --home/--goals too)
    python -m gbtorch info z1 --ee gripperStator   # without the console script installed (or gbtorch.info info)

The numbers a new robot needs (where the effector is at home, how far the arm reaches, which goals are
reachable) without training anything.
"""
from __future__ import annotations

import argparse
import sys
import textwrap
import warnings

import torch

from . import config as C
from .errors import guarded, is_ours
from .flags import home_value, join_negative_values
from .plants.pose import layout_of
from .spec.goals import build_goals
from .spec.learners import AUTO_RADIUS
from .spec.plants import build_plant

WIDTH = 100


def _fmt(v) -> str:
    return "[" + ", ".join(f"{float(x):.4g}" for x in v) + "]"


def _wrap(label: str, items) -> list[str]:
    return textwrap.wrap(", ".join(items), WIDTH, initial_indent=f"{label}: ", subsequent_indent="    ") or [f"{label}: -"]


def shipped_lines() -> list[str]:
    from .plants.robots import ROBOTS, available

    ok = available()
    have = [n for n in sorted(ROBOTS) if ok[n]]
    missing = [n for n in sorted(ROBOTS) if not ok[n]]
    lines = _wrap("shipped robots (offline)", have)
    if missing:
        lines += _wrap("not installed (pip install -e .[robots])", missing)
    return lines


def robot_lines(urdf: str, ee: str | None = None, home="auto", goals: dict | None = None,
                coords: str = "xyz", joints=None, sim: dict | None = None, pose_keys: dict | None = None) -> list[str]:
    """The info screen for a URDF file or short name: links, joints, and with `ee` the plant's home,
    f(q_home), reach and goals (the auto box unless `goals` gives others); with `sim` (MuJoCo plant keys,
    {} for the defaults) the static sag at home."""
    from .plants.robots import resolve_urdf
    from .plants.urdf import MOVING, _read_text, kinematic_urdf, load_robot

    path = resolve_urdf(urdf) if not str(urdf).lstrip().startswith("<") else None
    robot = load_robot(kinematic_urdf(_read_text(path)), str(path))
    links = [l.name for l in robot.robot.links]
    parents = {j.parent for j in robot.robot.joints}
    lines = [f"robot: {robot.robot.name}  ({path})", *_wrap(f"links ({len(links)})", links),
             *_wrap("leaf links (effector candidates)", [l for l in links if l not in parents])]
    plant = None
    if ee:
        pcfg = {"type": "urdf", "urdf": str(path), "ee": ee, "coords": coords, "home": home, **(pose_keys or {})}
        if joints:
            pcfg["joints"] = list(joints)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            plant = build_plant(pcfg, torch.float64, goals=goals or {})
        on = set(plant.joints)
    act = [j for j in robot.robot.joints if j.type in MOVING and j.mimic is None]
    lines.append(f"actuated joints ({len(act)})" + ("; * = action of this plant, home value" if plant else "") + ":")
    for j in act:
        lim = j.limit
        lo = "-inf" if j.type == "continuous" or lim is None or lim.lower is None else f"{lim.lower:.4g}"
        hi = "inf" if j.type == "continuous" or lim is None or lim.upper is None else f"{lim.upper:.4g}"
        mark, h = " ", ""
        if plant is not None and j.name in on:
            mark, h = "*", f"  home {plant.joint_home[plant.joints.index(j.name)]:.4g}"
        lines.append(f" {mark} {j.name:<28} {j.type:<10} [{lo}, {hi}]{h}")
    if plant is None:
        lines.append("give --ee LINK for the home, f(q_home), reach and auto goals")
        return lines
    from .babbling.goals import AUTO_FRACTION, chain_reach
    from .plants.posture import conditioning

    reach = chain_reach(plant)
    x = plant.home_outcome()
    lines.append(f"effector {ee}, coords {coords}, {plant.action_dim} actions"
                 + (f" ({len(plant.off_branch)} off the effector's branch)" if plant.off_branch else ""))
    lines.append(f"home ({home if isinstance(home, str) else 'given'}): {_fmt(plant.joint_home)}")
    lines.append(f"f(q_home) = {_fmt(x)} m; conditioning sigma_min(J)/reach = "
                 f"{float(conditioning(plant, plant.home[None], reach)):.3f} (0 = singular)")
    lines.append(f"reach (half the sampled workspace's largest extent): {reach:.4g} m; LLM radius (auto) "
                 f"{AUTO_RADIUS} x reach = {AUTO_RADIUS * reach:.4g} m")
    for w in caught:       # gbtorch's own warnings are lines of the report; anyone else's go to the usual filters
        if is_ours(w.category, w.filename):
            lines.append(f"warning: {w.message}")
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if sim is not None:
        lines.append(sag_line({**pcfg, **sim, "type": "mujoco", "home": list(plant.joint_home)}))
    gcfg = goals or {"auto": True}
    try:
        g = build_goals(gcfg, plant.outcome_dim, coords, torch.float64, plant=plant)
    except C.ConfigError as e:
        lines.append(f"goals: not usable: {e}")
        return lines
    kind = "auto" if "auto" in gcfg else "given"
    layout = layout_of(plant)
    if layout is not None:        # pose goals (issue 25): positions in metres, orientations in degrees
        return [*lines, *pose_goal_lines(plant, g, layout, kind)]
    lo, hi = g.min(0).values, g.max(0).values
    edge = float((hi - lo).max())
    size = f", edge {edge:.4g} m"
    if gcfg.get("auto") is True:
        size += f" ({edge / reach:.3g} x reach; default {AUTO_FRACTION} x, shrunk by 0.8 while a goal is unreachable)"
    lines.append(f"goals ({kind}): {g.shape[0]} in the box {_fmt(lo)} .. {_fmt(hi)}{size}")
    return lines


def pose_goal_lines(plant, g: torch.Tensor, layout, kind: str) -> list[str]:
    """The pose goal box: positions' box, the orientations' range in degrees about each reference axis, rot_scale,
    and which outcome directions the effector cannot reach (pose.pose_deficit)."""
    from .plants.pose import pose_deficit

    k = layout.npos
    lo, hi = g[:, :k].min(0).values, g[:, :k].max(0).values
    deg = torch.rad2deg(g[:, k:] / layout.scale)
    names = ["rx", "ry", "rz"] if layout.kind == "rot" else ["theta"]
    rng = ", ".join(f"{n} {float(a):.1f}..{float(b):.1f}" for n, a, b in zip(names, deg.min(0).values, deg.max(0).values))
    miss = pose_deficit(plant, plant.coords)
    return [f"goals ({kind}): {g.shape[0]} poses; positions in the box {_fmt(lo)} .. {_fmt(hi)} "
            f"(edge {float((hi - lo).max()):.4g} m), orientations [deg from the reference] {rng}",
            f"pose outcome: position [m], then rot_scale {plant.rot_scale:.4g} m/rad x rotation vector from the reference "
            f"{_fmt(plant.reference)} (rad)" + (f"; cannot reach: {', '.join(miss)}" if miss else "")]


def sag_line(sec: dict) -> str:
    """Static sag at home of the MuJoCo plant of `sec` (gbtorch.plants.mujoco): rad per action joint, cm at the
    effector, after HOME_SETTLE seconds at the home set-point under gravity."""
    from .plants.mujoco import HOME_SETTLE

    p = build_plant(sec, torch.float64, warn=False)
    sag, m = p.static_sag()
    return (f"static sag at home (MuJoCo, kp {_fmt(p.kp)}, kv {_fmt(p.kv)}, after {HOME_SETTLE:g} s): "
            f"[{', '.join(f'{v:.4f}' for v in sag)}] rad; {100 * m:.3g} cm at the effector")


def info(robot: str | None = None, ee: str | None = None, home="auto", goals: dict | None = None,
         coords: str = "xyz", joints=None, sim: dict | None = None) -> str:
    """The whole info screen as text; a preset .toml is read for its plant and goals."""
    pose_keys = None
    if robot is None:
        return "\n".join(shipped_lines())
    if str(robot).endswith(".toml"):
        cfg = C.load_preset(robot)
        pl = cfg.get("plant", {})
        if pl.get("type") == "mujoco":        # a MuJoCo preset: its servo keys, and the sag at home
            from .spec.plants import PLANTS

            sim = {**{k: pl[k] for k in PLANTS["mujoco"].SIM if k in pl}, **(sim or {})}
        elif pl.get("type", "urdf") != "urdf":
            raise C.ConfigError(f"{robot}: info describes URDF robots; this preset's plant is {pl.get('type')!r}")
        robot = pl.get("urdf", pl.get("robot"))
        ee, coords, joints = ee or pl.get("ee"), pl.get("coords", coords), joints or pl.get("joints")
        home = pl.get("home", home) if home == "auto" else home
        goals = goals or cfg.get("goals")
        pose_keys = {k: pl[k] for k in ("rot_scale", "reference") if k in pl}      # pose presets (issue 25)
    return "\n".join([*robot_lines(robot, ee, home, goals, coords, joints, sim, pose_keys), *shipped_lines()])


def command(argv, prog: str = "gbtorch info") -> int:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("robot", nargs="?", help="URDF file, shipped short name or preset .toml (none: list the shipped)")
    ap.add_argument("--ee", help="end-effector link")
    ap.add_argument("--coords", default="xyz")
    ap.add_argument("--joints", help="comma-separated action joints")
    ap.add_argument("--home", default="auto", help="auto (default), mid, zero or comma-separated values")
    ap.add_argument("--sim", action="store_true", help="also the static sag at home in MuJoCo (extra [sim]; "
                    "default gains, or a MuJoCo preset's)")
    args = ap.parse_args(join_negative_values(argv, ("--home",)))
    print(info(args.robot, args.ee, home_value(args.home), None, args.coords,
               args.joints.split(",") if args.joints else None, {} if args.sim else None))
    return 0


def main(argv=None, prog: str = "gbtorch info") -> int:
    """`gbtorch info ...`; as a module, `python -m gbtorch.info info ...` (the leading "info" is the command)."""
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    if argv[:1] == ["info"]:
        argv = argv[1:]
    return guarded(lambda a: command(a, prog), argv)


if __name__ == "__main__":
    sys.exit(main())
