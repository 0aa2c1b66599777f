#!/usr/bin/env python
"""Learning on the system, not on its model (issue 22): goal babbling on MuJoCo-executed arms.

For each preset (robots/{ur5,so101,panda}_mujoco.toml), B trials, seed 0, the same goals, and every D^X
measured by executing in MuJoCo (MujocoPlant.reach_from_home: from rest at the settled home, the set-point
ramped to the command in L = 25 samples of the preset's settle):

  setpoint   goal babbling on MujocoPlant, action = "setpoint" (learns the system's input-outcome relation)
  measured   goal babbling on MujocoPlant, action = "measured" (learns the kinematic inverse; sag stays)
  model      the same learner trained on the ideal UrdfPlant (same URDF, goals, seeds): model-based baseline
  pk-ik      pytorch-kinematics' PseudoInverseIK on the same chain (position only, from home)

D^X model is the same learners' D^X through the kinematic FK (what a model-based check sees). Rates:
trial-samples/s of the whole loop at B = 1 and B = 20 on MujocoPlant and UrdfPlant, in the same run.

    OMP_NUM_THREADS=1 python benchmarks/sim.py                      # 20 trials x 3000 movements
    OMP_NUM_THREADS=1 python benchmarks/sim.py --trials 10 --movements 600 --presets so101_mujoco
    for p in ur5_mujoco so101_mujoco panda_mujoco; do python benchmarks/sim.py --presets $p --json /tmp/$p.json; done
    python benchmarks/sim.py --merge /tmp/{ur5,so101,panda}_mujoco.json
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gbtorch import config as C  # noqa: E402
from gbtorch.evaluate import measures  # noqa: E402
from gbtorch.spec.build import build, spec_of  # noqa: E402
from gbtorch.spec.plants import PLANTS, build_section  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import pk_ik_solver  # noqa: E402

PRESETS = ["ur5_mujoco", "so101_mujoco", "panda_mujoco"]


def kinematic(sec: dict) -> dict:
    """The ideal UrdfPlant of a mujoco [plant] section: the same URDF, chain, home and limits."""
    return {k: v for k, v in sec.items() if k not in PLANTS["mujoco"].SIM} | {"type": "urdf"}


def executed_dx(sim, q: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """(B,) executed D^X: commands q (B, K, m) run in MuJoCo from home, mean error over goals."""
    return (sim.reach_from_home(q) - goals).norm(dim=-1).mean(-1)


def pk_ik(plant, goals: torch.Tensor) -> torch.Tensor:
    """PseudoInverseIK on plant's chain, position only, started at home: (K, m) joint solutions."""
    import pytorch_kinematics as pk

    ik, to_q = pk_ik_solver(plant, pos_tolerance=1e-5, rot_tolerance=1e9, orientation_weight=0.0)
    full = torch.zeros(goals.shape[0], 3, dtype=torch.float64)
    full[:, ["xyz".index(c) for c in plant.coords]] = goals.double()
    q = to_q(ik.solve(pk.Transform3d(pos=full, dtype=torch.float64)).solutions[:, 0])
    return plant.from_joint(q.to(plant.home.dtype))


def rate(cfg: dict, trials: int, samples: int) -> float:
    """Trial-samples per second of the whole loop (step, weight, learn) after a short warm-up."""
    r = build({**cfg, "run": {**cfg.get("run", {}), "trials": trials}})
    assert r.loop.trials == trials
    r.loop.run_samples(25)
    t = time.perf_counter()
    r.loop.run_samples(samples)
    return trials * samples / (time.perf_counter() - t)


def run_preset(name: str, trials: int, movements: int, seed: int, rates: bool) -> dict:
    cfg = C.load_preset(str(ROOT / "robots" / f"{name}.toml"))
    cfg["run"] = {**cfg.get("run", {}), "trials": trials, "movements": movements, "seed": seed}
    t0 = time.perf_counter()
    first = build(cfg)
    spec = spec_of(first.loop, cfg)                                  # home and goals resolved once, shared
    goals = first.goals
    sim = build_section(spec["plant"])                               # the executing simulation
    sag, sag_cm = sim.static_sag()
    out = {"robot": name, "trials": trials, "movements": movements, "m": sim.action_dim,
           "sag_rad": [round(float(v), 4) for v in sag], "sag_cm": 100 * sag_cm, "rows": {}}
    variants = {"setpoint": spec, "measured": copy.deepcopy(spec), "model": copy.deepcopy(spec)}
    variants["measured"]["plant"]["action"] = "measured"
    variants["model"]["plant"] = kinematic(spec["plant"])
    for row, sp in variants.items():
        r = first if row == "setpoint" else build(sp)
        t = time.perf_counter()
        r.loop.run_movements(movements)
        with torch.no_grad():
            q = r.learner(goals.expand(trials, *goals.shape))
            dx = executed_dx(sim, q, goals)
            dx_model = measures(r.plant, r.learner, goals)["dx"]
        out["rows"][row] = {"dx_median_cm": 100 * float(dx.median()), "dx_q90_cm": 100 * float(dx.quantile(0.9)),
                            "dx_model_cm": 100 * float(dx_model.median()), "skipped": int(r.loop.skipped),
                            "seconds": time.perf_counter() - t}
        print(f"  {name} {row}: {out['rows'][row]}", flush=True)
    with torch.no_grad():
        q_ik = pk_ik(sim, goals)
        dx = executed_dx(sim, q_ik[None], goals)
        dx_model = (sim.forward(q_ik) - goals).norm(dim=-1).mean()
    out["rows"]["pk-ik"] = {"dx_median_cm": 100 * float(dx.median()), "dx_q90_cm": 100 * float(dx.median()),
                            "dx_model_cm": 100 * float(dx_model), "skipped": 0, "seconds": 0.0}
    if rates:
        base = {**cfg, "plant": spec["plant"], "goals": spec["goals"]}   # the preset's learner, sized per B
        kin = {**base, "plant": kinematic(spec["plant"])}
        out["rates"] = {f"{kind}_B{b}": rate(c, b, 250 if b == 1 else 50)
                        for kind, c in (("mujoco", base), ("urdf", kin)) for b in (1, 20)}
    out["seconds"] = time.perf_counter() - t0
    return out


ROWS = (("setpoint", "MujocoPlant, action = setpoint"), ("measured", "MujocoPlant, action = measured"),
        ("model", "trained on UrdfPlant (model-based)"), ("pk-ik", "PseudoInverseIK (pytorch-kinematics)"))


def table(results: list[dict]) -> str:
    lines = ["| robot | static sag at home | row | executed D^X median | q90 | D^X in the model | skipped |",
             "|---|---|---|---|---|---|---|"]
    for res in results:
        for key, label in ROWS:
            r = res["rows"][key]
            lines.append(f"| {res['robot']} (m = {res['m']}) | {res['sag_cm']:.2f} cm | {label} | "
                         f"{r['dx_median_cm']:.2f} cm | {r['dx_q90_cm']:.2f} cm | {r['dx_model_cm']:.2f} cm | {r['skipped']} |")
    if all("rates" in r for r in results):
        lines += ["", "| robot | MuJoCo B = 1 | MuJoCo B = 20 | UrdfPlant B = 1 | UrdfPlant B = 20 |", "|---|---|---|---|---|"]
        for res in results:
            rt = res["rates"]
            lines.append(f"| {res['robot']} | {rt['mujoco_B1']:,.0f} | {rt['mujoco_B20']:,.0f} | {rt['urdf_B1']:,.0f} | "
                         f"{rt['urdf_B20']:,.0f} |")
    lines.append("")
    for res in results:
        sp, base = res["rows"]["setpoint"]["dx_median_cm"], res["rows"]["model"]["dx_median_cm"]
        verdict = [f"set-point {sp:.2f} cm {'<=' if sp <= 0.5 else '>'} 0.5 cm"]
        if res["sag_cm"] >= 1:
            verdict.append(f"{sp / base:.2f} x the model-based {base:.2f} cm ({'met' if sp <= base / 3 else 'missed'}: <= 1/3)")
        lines.append(f"- {res['robot']}: " + "; ".join(verdict))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=PRESETS)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--movements", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-rates", action="store_true")
    ap.add_argument("--json", help="also write the results here")
    ap.add_argument("--merge", nargs="+", help="print one table from these --json files (runs nothing)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.merge:
        results = [r for f in args.merge for r in json.loads(Path(f).read_text())]
        args.trials, args.movements = results[0]["trials"], results[0]["movements"]
    else:
        results = [run_preset(p, args.trials, args.movements, args.seed, not args.no_rates) for p in args.presets]
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    print(f"\n{args.trials} trials x {args.movements} movements, seed {args.seed}\n")
    print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
