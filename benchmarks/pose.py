"""Pose goal babbling (issue 25): position and orientation of the effector, against the targets and a model-based
reference.

For each preset (planar5_pose: x-y-theta on the 5x5 grid x 3 angles; ur5_pose and panda_pose: 6-D, the 189 auto
goals) train `--trials` trials from `--seed` for the preset's movements (or --movements), then report over
trials x goals the median and q90 of the position error [mm] and of the geodesic angle [deg], the same of each
trial's mean over goals (the D^X convention), S50 / S90 of the combined D^X, and pytorch-kinematics'
PseudoInverseIK on the same goals (full pose, started at home, 200 iterations; success = within its default
tolerances 1 mm and 0.01 rad) with its time per goal.

    OMP_NUM_THREADS=1 python benchmarks/pose.py                                  # the issue's run (20 trials)
    OMP_NUM_THREADS=1 python benchmarks/pose.py --presets ur5_pose --movements 2000 --trials 10
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import torch

from gbtorch import train as T
from gbtorch.checkpoint import restore
from gbtorch.config import load_preset
from gbtorch.evaluate import measures
from gbtorch.plants import pose

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import pk_ik_solver  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MOVEMENTS = {"planar5_pose": 3000, "ur5_pose": 10000, "panda_pose": 10000}
TARGETS = {"planar5_pose": (3.0, 1.0, None, None), "ur5_pose": (5.0, 1.0, 10.0, 2.0), "panda_pose": (5.0, 1.0, 10.0, 2.0)}


def pk_reference(plant, goals: torch.Tensor) -> dict:
    """PseudoInverseIK on the plant's chain for the full goal poses, from home: success rate, errors, time/goal."""
    import pytorch_kinematics as pk

    ik, to_q = pk_ik_solver(plant)
    pos, rot = pose.frames_of(plant, goals)
    t = time.perf_counter()
    sol = ik.solve(pk.Transform3d(pos=pos, rot=rot, dtype=torch.float64)).solutions[:, 0]
    seconds = time.perf_counter() - t
    q = to_q(sol)
    p64 = copy.deepcopy(plant).double()
    x = p64(p64.from_joint(q))
    pe, ae = pose.pose_errors(p64.pose_layout, x, goals.double())
    ok = (pe <= 1e-3) & (ae <= math.degrees(1e-2))
    return {"success": float(ok.double().mean()), "pos_median_mm": 1000 * float(pe.median()),
            "angle_median_deg": float(ae.median()), "ms_per_goal": 1000 * seconds / goals.shape[0]}


def goal_box(plant, goals: torch.Tensor) -> dict:
    """The goal set's position extent [mm] and largest angle from the reference [deg]."""
    lay = plant.pose_layout
    k = lay.npos
    ext = float((goals[:, :k].max(0).values - goals[:, :k].min(0).values).max())
    ang = float((goals[:, k:] / lay.scale).norm(dim=-1).max())
    return {"goal_extent_mm": round(1000 * ext, 1), "goal_angle_deg": round(math.degrees(ang), 2)}


def run(name: str, trials: int, movements: int, seed: int, out: Path, rot_scale=None, lr=None) -> dict:
    cfg = load_preset(ROOT / "robots" / f"{name}.toml")
    cfg["run"].update(trials=trials, movements=movements, seed=seed, eval_every=max(10, movements // 60))
    if rot_scale is not None:                      # probes beside the presets (--rot-scale, --lr)
        cfg["plant"]["rot_scale"] = rot_scale
    if lr is not None:
        cfg["babbling"]["lr"] = lr
    t = time.perf_counter()
    s = T.train(cfg, out / name, quiet=True, plots=False)
    seconds = time.perf_counter() - t
    r = restore(out / name / "checkpoint.pt")
    m = measures(r.plant, r.learner, r.goals)
    q = lambda v, k: float(torch.quantile(v.double().reshape(-1), k))
    name += "".join(f" ({k} {v})" for k, v in (("rot_scale", rot_scale), ("lr", lr)) if v is not None)
    res = {"name": name, "trials": trials, "movements": movements, "goals": int(r.goals.shape[0]),
           "rot_scale": r.plant.unwrapped.rot_scale, **goal_box(r.plant.unwrapped, r.goals),
           "pos_median_mm": 1000 * q(m["pos_errors"], 0.5), "pos_q90_mm": 1000 * q(m["pos_errors"], 0.9),
           "angle_median_deg": q(m["ang_errors"], 0.5), "angle_q90_deg": q(m["ang_errors"], 0.9),
           "trial_pos_median_mm": 1000 * q(m["pos"], 0.5), "trial_angle_median_deg": q(m["ang"], 0.5),
           "S50": s["S50"], "S90": s["S90"], "train_seconds": round(seconds, 1),
           "pk": pk_reference(r.plant.unwrapped, r.goals)}
    pm, am, pq, aq = TARGETS[name.split()[0]]
    res["targets"] = {"pos_median_mm": pm, "angle_median_deg": am, "pos_q90_mm": pq, "angle_q90_deg": aq}
    return res


def table(rows) -> str:
    head = ("| preset | trials x movements | goals | position median / q90 [mm] | angle median / q90 [deg] | "
            "per-trial mean: position [mm] / angle [deg] | S50 | S90 | PseudoInverseIK: success, ms/goal |")
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        p = r["pk"]
        lines.append(f"| {r['name']} | {r['trials']} x {r['movements']} | {r['goals']} | {r['pos_median_mm']:.2f} / "
                     f"{r['pos_q90_mm']:.2f} | {r['angle_median_deg']:.2f} / {r['angle_q90_deg']:.2f} | "
                     f"{r['trial_pos_median_mm']:.2f} / {r['trial_angle_median_deg']:.2f} | {r['S50']} | {r['S90']} | "
                     f"{100 * p['success']:.0f}%, {p['ms_per_goal']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=list(MOVEMENTS))
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--movements", type=int, help="movements per trial (default: 3000 planar, 10^4 UR5 / Panda)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="directory for the runs (default: a temporary one)")
    ap.add_argument("--json", help="also write the results here")
    ap.add_argument("--rot-scale", type=float, help="override plant.rot_scale (m/rad; default the preset's: 0.1 x reach)")
    ap.add_argument("--lr", type=float, help="override babbling.lr")
    a = ap.parse_args(argv)
    out = Path(a.out or tempfile.mkdtemp(prefix="pose-bench-"))
    rows = []
    for name in a.presets:
        rows.append(run(name, a.trials, a.movements or MOVEMENTS[name], a.seed, out, a.rot_scale, a.lr))
        print(json.dumps(rows[-1]), flush=True)
    print(table(rows))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
