#!/usr/bin/env python
"""Train an inverse model by online goal babbling and write metrics.csv, summary.json, checkpoint.pt.

    python train.py                                  # robots/planar5.toml
    python train.py robots/planar20.toml --trials 100
    python train.py urdf/planar_20.urdf --ee tip --coords xy --goals 0.1:0.7:5,-0.3:0.3:5
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import torch

from gbtorch import config as C
from gbtorch.babbling.online import OnlineGoalBabbling
from gbtorch.checkpoint import save_checkpoint
from gbtorch.evaluate import bootstrap_speed, measures, quantiles

HERE = Path(__file__).resolve().parent
DEFAULT_PRESET = HERE / "robots" / "planar5.toml"
METRICS_HEADER = ["movement", "dx_mean", "dx_median", "dx_q10", "dx_q25", "dx_q75", "dx_q90", "home_median"]


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("robot", nargs="?", default=str(DEFAULT_PRESET), help="preset .toml or a .urdf file")
    ap.add_argument("--ee", help="end-effector link (URDF)")
    ap.add_argument("--coords", help="observed coordinates, e.g. xy or xyz (URDF)")
    ap.add_argument("--joints", help="comma-separated action joints (URDF; default: the effector's branch)")
    ap.add_argument("--goals", help="goals file, or lo:hi:num per coordinate, comma-separated")
    ap.add_argument("--trials", type=int, help="independent trials B run at once")
    ap.add_argument("--movements", type=int, help="movements per trial (L samples each)")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--lr", type=float, help="learning rate eta")
    ap.add_argument("--eval-every", type=int, help="evaluate D^X every N movements")
    ap.add_argument("--out", default="runs/latest", help="output directory")
    ap.add_argument("--device", help="cpu or cuda")
    ap.add_argument("--dtype", choices=["float32", "float64"])
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    return ap.parse_args(argv)


def config_from_args(args) -> dict:
    """The preset (or a bare URDF's config) with command-line overrides applied."""
    robot = Path(args.robot)
    if robot.suffix == ".urdf":
        if not args.ee or not args.goals:
            raise C.ConfigError("a bare URDF needs --ee LINK and --goals (file or lo:hi:num,...)")
        plant = {"type": "urdf", "urdf": str(robot), "ee": args.ee, "coords": args.coords or "xyz"}
        if args.joints:
            plant["joints"] = args.joints.split(",")
        cfg = {"name": robot.stem, "plant": plant, "goals": {}, "learner": {"type": "llm"}, "babbling": {}}
    else:
        cfg = C.load_preset(robot)
        if args.ee or args.coords or args.joints:
            pl = cfg.setdefault("plant", {})
            pl.update({k: v for k, v in (("ee", args.ee), ("coords", args.coords)) if v})
            if args.joints:
                pl["joints"] = args.joints.split(",")
    if args.goals:
        cfg["goals"] = {"points": C.parse_goal_spec(args.goals, torch.float64).tolist()}
    if args.lr is not None:
        cfg.setdefault("babbling", {})["lr"] = args.lr
    run = cfg.setdefault("run", {})
    for key, val in (("trials", args.trials), ("movements", args.movements), ("seed", args.seed),
                     ("eval_every", args.eval_every), ("device", args.device), ("dtype", args.dtype)):
        if val is not None:
            run[key] = val
    C.validate(cfg, "configuration")
    return cfg


class Progress:
    """A one-line progress bar on stderr: movements done and the current median D^X."""

    def __init__(self, total: int, quiet: bool = False):
        self.total, self.quiet, self.t0 = total, quiet, time.time()
        self.tty = sys.stderr.isatty()
        self.last = -1.0

    def show(self, done: int, dx_median: float) -> None:
        if self.quiet:
            return
        frac = done / max(self.total, 1)
        if not self.tty and frac < 1 and frac - self.last < 0.1:
            return
        self.last = frac
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        line = (f"[{bar}] {done}/{self.total} movements  median D^X {dx_median:.4f} m  "
                f"{time.time() - self.t0:.1f} s")
        print(("\r" if self.tty else "") + line, end="" if self.tty and frac < 1 else "\n", file=sys.stderr, flush=True)


def train(cfg: dict, out: Path, quiet: bool = False) -> dict:
    """Build everything from cfg, run the loop with periodic evaluation, write the outputs."""
    run = C.run_settings(cfg)
    dtype, device = C.dtype_of(run["dtype"]), C.device_of(run["device"])
    plant = C.build_plant(cfg.get("plant", {}), dtype).to(device)
    goals = C.build_goals(cfg.get("goals", {}), plant.outcome_dim, C.coords_of(plant), dtype).to(device)
    learner = C.build_learner(cfg.get("learner", {}), run["trials"], plant, dtype).to(device)
    params = C.build_params(cfg.get("babbling", {}))
    loop = OnlineGoalBabbling(plant, learner, goals, params, seed=run["seed"])
    out.mkdir(parents=True, exist_ok=True)
    total, every = int(run["movements"]), max(1, int(run["eval_every"]))
    rows, curve, marks = [], [], []
    progress = Progress(total, quiet)

    def evaluate():
        m = measures(plant, learner, goals)
        q = quantiles(m["dx"])
        rows.append([loop.movements, float(m["dx"].mean()), q[2], q[0], q[1], q[3], q[4],
                     float(m["home"].median())])
        curve.append(m["dx"].cpu())
        marks.append(loop.movements)
        progress.show(loop.movements, q[2])

    interrupted = False
    evaluate()
    try:
        while loop.movements < total:
            loop.run_movements(min(every, total - loop.movements))
            evaluate()
    except KeyboardInterrupt:
        interrupted = True
        print("\ninterrupted: writing outputs for the movements done so far", file=sys.stderr)
    dx = torch.stack(curve)
    summary = {
        "name": cfg.get("name", ""), "trials": learner.trials, "movements": loop.movements, "samples": loop.t,
        "dx0_median": rows[0][2], "dx_final_median": rows[-1][2], "dx_final_mean": rows[-1][1],
        "S50": bootstrap_speed(marks, dx, 0.5), "S90": bootstrap_speed(marks, dx, 0.9),
        "skipped_samples": loop.skipped, "interrupted": interrupted, "seconds": round(time.time() - progress.t0, 2),
    }
    with open(out / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(METRICS_HEADER)
        w.writerows(rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    save_checkpoint(out / "checkpoint.pt", loop, cfg)
    return summary


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        cfg = config_from_args(args)
        torch.set_num_threads(max(1, torch.get_num_threads()))
        summary = train(cfg, Path(args.out), args.quiet)
    except (C.ConfigError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(json.dumps(summary, indent=2))
    return 130 if summary["interrupted"] else 0


if __name__ == "__main__":
    sys.exit(main())
