"""`gbtorch train` (also `python train.py`, `python -m gbtorch train`): train an inverse model by online goal
babbling and write metrics.csv, summary.json, checkpoint.pt and the figures.

    gbtorch train                                    # robots/planar5.toml
    gbtorch train robots/planar20.toml --trials 100
    gbtorch train urdf/planar_20.urdf --ee tip --coords xy --goals 0.1:0.7:5,-0.3:0.3:5
    gbtorch train z1 --ee gripperStator              # a shipped robot: auto home, auto goals (--goals auto)
    gbtorch train z1 --ee gripperStator --info       # what gbtorch sees: links, joints, home, reach, goals
    gbtorch train --resume runs/latest/checkpoint.pt --movements 2000   # continue to 2000 movements

Ctrl-C or SIGTERM stops after the current sample and writes every output, checkpoint included; a
second Ctrl-C aborts at once (the last periodic checkpoint, --checkpoint-every, stays valid).
A resumed run gives bit-identical metrics and parameters to an uninterrupted one (same device/dtype).
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import torch

from . import config as C
from .babbling.selection import SELECTORS
from .checkpoint import check_compatible, load_checkpoint
from .errors import ConfigError, guarded
from .flags import check_counts, goals_section, home_value, join_negative_values
from .plants.urdf import UrdfError
from .spec.plants import build_plant
from .train import train

DEFAULT_PRESET = Path(__file__).resolve().parents[1] / "robots" / "planar5.toml"
# flags that define the experiment: fixed by the checkpoint when resuming
_FIXED_ON_RESUME = ("ee", "coords", "joints", "goals", "home", "trials", "seed", "lr", "learner", "dtype",
                    "goal_selection")
# (flag, lowest allowed value, what it counts): every whole-number flag, checked before any work
_COUNTS = (("trials", 1, "trials"), ("movements", 1, "movements"), ("eval_every", 1, "movements"),
           ("checkpoint_every", 1, "movements"), ("seed", 0, "seed"))


def parse_args(argv=None, prog: str | None = None):
    ap = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("robot", nargs="?", help="preset .toml, a .urdf file or a shipped robot's short name "
                    "(default robots/planar5.toml)")
    ap.add_argument("--ee", help="end-effector link (URDF)")
    ap.add_argument("--coords", help="observed coordinates, e.g. xy or xyz (URDF)")
    ap.add_argument("--joints", help="comma-separated action joints (URDF; default: the effector's branch)")
    ap.add_argument("--goals", help="goals file, lo:hi:num per coordinate comma-separated (negative values need no "
                    "'='), or auto[:SIZE]: a reachable cube of edge SIZE m (default from the reach) around the "
                    "home effector; default for a URDF or robot name: auto")
    ap.add_argument("--home", help="home posture: comma-separated joint values (URDF units), mid (middle of "
                    "every range), zero (zeros clamped into the limits) or auto (well-conditioned, away from "
                    "limits; default for a URDF or robot name)")
    ap.add_argument("--info", action="store_true", help="print what gbtorch sees of the robot (links, joints, "
                    "limits, home, f(q_home), reach, auto goals) and exit")
    ap.add_argument("--trials", type=int, help="independent trials B run at once")
    ap.add_argument("--movements", type=int, help="movements per trial (L samples each); with --resume the total to reach")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--lr", type=float, help="learning rate eta")
    ap.add_argument("--goal-selection", choices=list(SELECTORS), help="which goal to practise next (default random)")
    ap.add_argument("--learner", help="inverse model: llm (default), poly, mlp, or your own single-trial network "
                    "as 'package.module:function' (replicated over the trials); learner settings of another type "
                    "in the preset are dropped")
    ap.add_argument("--eval-every", type=int, help="evaluate D^X every N movements")
    ap.add_argument("--out", help="output directory (default runs/latest; with --resume the checkpoint's directory)")
    ap.add_argument("--device", help="cpu or cuda")
    ap.add_argument("--dtype", choices=["float32", "float64"])
    ap.add_argument("--quiet", action="store_true", help="no progress output (the final summary is still printed)")
    ap.add_argument("--resume", metavar="CHECKPOINT", help="continue the run saved in CHECKPOINT (file or its directory)")
    ap.add_argument("--checkpoint-every", type=int, metavar="N", help="also write checkpoint.pt every N movements")
    ap.add_argument("--no-plots", action="store_true", help="do not write the figures")
    ap.add_argument("--compile", action="store_true", help="run Algorithm 2 with the llm learner under "
                    "torch.compile: faster per sample after a one-off compile of a minute or more (cached on disk); "
                    "numbers agree with eager to float rounding; stops fall on movement ends")
    ap.add_argument("--address", metavar="ADDR", help="the robot server of a remote preset ([plant] type = "
                    "\"remote\"), e.g. tcp://127.0.0.1:5556; also with --resume")
    ap.add_argument("--tensorboard", metavar="DIR", help="also log the learning curve to TensorBoard in DIR "
                    "(needs the tensorboard package)")
    return ap.parse_args(join_negative_values(sys.argv[1:] if argv is None else argv, ("--goals", "--home")))


def _bare_robot_config(robot: Path, args) -> dict:
    """The config of a URDF file or a shipped robot's short name without a preset: auto home, goals, radius."""
    if not args.ee:
        raise ConfigError("a bare URDF or robot name needs --ee LINK (see: python train.py ROBOT --info)")
    key = "urdf" if robot.suffix == ".urdf" or robot.is_file() else "robot"
    plant = {"type": "urdf", key: str(robot), "ee": args.ee, "coords": args.coords or "xyz", "home": "auto"}
    return {"name": robot.stem, "plant": plant, "goals": {"auto": True}, "learner": {"type": "llm", "radius": "auto"},
            "babbling": {}}


def config_from_args(args) -> dict:
    """The preset (or a bare URDF's config) with command-line overrides applied, validated."""
    robot = Path(args.robot or DEFAULT_PRESET)
    cfg = C.load_preset(robot) if robot.suffix == ".toml" else _bare_robot_config(robot, args)
    plant = cfg.setdefault("plant", {})
    plant.update({k: v for k, v in (("ee", args.ee), ("coords", args.coords)) if v})
    if args.joints:
        plant["joints"] = args.joints.split(",")
    if args.home:
        plant["home"] = home_value(args.home)
    if args.address:
        cfg["plant"] = with_address(plant, args.address, str(robot))
    if args.goals:
        cfg["goals"] = goals_section(args.goals)
    if args.lr is not None:
        cfg.setdefault("babbling", {})["lr"] = args.lr
    if args.goal_selection:
        cfg.setdefault("babbling", {})["goal_selection"] = args.goal_selection
    if args.learner and args.learner != cfg.get("learner", {}).get("type", "llm"):
        cfg["learner"] = {"type": args.learner}       # the preset's learner keys belong to its type
    run = cfg.setdefault("run", {})
    for key, val in (("trials", args.trials), ("movements", args.movements), ("seed", args.seed),
                     ("eval_every", args.eval_every), ("device", args.device), ("dtype", args.dtype)):
        if val is not None:
            run[key] = val
    return C.validate(cfg, "configuration")


def resume_config(ckpt: dict, args) -> dict:
    """The checkpoint's config with the flags a resume may change (--movements, --eval-every, --device)."""
    given = [f"--{k.replace('_', '-')}" for k in _FIXED_ON_RESUME if getattr(args, k, None) is not None]
    if given:
        raise ConfigError(f"{', '.join(given)} cannot change when resuming: the checkpoint fixes the experiment")
    if args.robot:  # a robot named next to --resume must be the checkpoint's robot
        other = config_from_args(argparse.Namespace(**{**vars(args), "movements": None, "eval_every": None}))
        try:
            plant = build_plant(other.get("plant", {}), torch.float64, goals=other.get("goals", {}), warn=False)
        except (ConfigError, UrdfError, OSError) as e:
            raise ConfigError(f"{args.robot}: {e}") from None
        check_compatible(ckpt, plant=plant)
    cfg = copy.deepcopy(ckpt["config"])
    run = cfg.setdefault("run", {})
    for key, val in (("movements", args.movements), ("eval_every", args.eval_every), ("device", args.device)):
        if val is not None:
            run[key] = val
    return C.validate(cfg, "configuration")


def with_address(sec: dict, address: str, where: str) -> dict:
    """--address ADDR: the [plant] section of a remote preset with its address replaced."""
    if sec.get("type") != "remote":
        raise ConfigError(f"--address applies to a remote plant ([plant] type = \"remote\"); {where} has a "
                          f"{sec.get('type', 'urdf' if 'urdf' in sec or 'robot' in sec else 'planar')} plant")
    return {**sec, "address": address}


def _info(args) -> int:
    from .info import info

    goals = goals_section(args.goals) if args.goals else None
    robot = args.robot or (None if args.ee else str(DEFAULT_PRESET))
    print(info(robot, args.ee, home_value(args.home) if args.home else "auto", goals, args.coords or "xyz",
               args.joints.split(",") if args.joints else None))
    return 0


def command(argv=None, prog: str | None = None) -> int:
    """The train command without the error guard (a user error propagates as its exception)."""
    args = parse_args(argv, prog)
    check_counts(args, _COUNTS)
    if args.info:
        return _info(args)
    if args.resume:
        ckpt = load_checkpoint(args.resume)
        if args.address:                      # the server may be back elsewhere: the one setting a resume may move
            for part in (ckpt.get("spec") or {}, ckpt.get("config") or {}):
                if "plant" in part:
                    part["plant"] = with_address(part["plant"], args.address, args.resume)
        cfg = resume_config(ckpt, args)
        out = Path(args.out) if args.out else Path(ckpt["path"]).parent
    else:
        ckpt, cfg = None, config_from_args(args)
        out = Path(args.out or "runs/latest")
    torch.set_num_threads(max(1, torch.get_num_threads()))
    summary = train(cfg, out, args.quiet, resume=ckpt, checkpoint_every=args.checkpoint_every,
                    plots=not args.no_plots, tensorboard=args.tensorboard, compile=args.compile)
    print(json.dumps(summary, indent=2))     # --quiet hides progress only, never the result
    return 130 if summary["interrupted"] else 0


def main(argv=None, prog: str | None = None) -> int:
    """`gbtorch train ...`: exit 0, 130 when interrupted, 2 with one line `error: ...` for a user error."""
    return guarded(lambda a: command(a, prog), argv)
