"""Every learner in the same online loop (Algorithm 2) with its preset defaults: the learners table.

    python benchmarks/learners.py                                   # 20 trials x 3000 movements, all rows
    python benchmarks/learners.py --robots planar5 --learners poly mlp --trials 10 --movements 1000
    python benchmarks/learners.py --json out.json ...; python benchmarks/learners.py --merge a.json b.json
    python benchmarks/learners.py --learners mlp --set replay=10000 steps=2 --label mlp-r10k-s2   # a variant

Rows: LLM with each rule, polynomial (recursive least squares), MLP (Adam on a replay) and the README's
user network (`make_net` below, through Ensemble) x planar 5, planar 20 (robots/planar*.toml) and UR5
(robots/ur5.toml). Columns: S50, S90 (movements until 50% / 90% of trials reach 0.1 D^X_0, thesis 6.13),
median D^X at 100 / 1000 / 3000 movements on the training goals, median (and mean over trials) D^X on 400
held-out goals drawn uniformly in the training goals' bounding box, and trial-samples/s of the whole loop.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import parse_set  # noqa: E402

from gbtorch import config as C  # noqa: E402
from gbtorch.babbling.online import LearnerDiverged, make_loop  # noqa: E402
from gbtorch.evaluate import bootstrap_speed, measures  # noqa: E402

MARKS = (100, 1000, 3000)
LEARNERS = {
    "llm-local": {"type": "llm", "rule": "local"},
    "llm-gradient": {"type": "llm", "rule": "gradient"},
    "llm-annealed": {"type": "llm", "rule": "annealed"},
    "llm-blend": {"type": "llm", "rule": "blend"},
    "poly": {"type": "poly"},
    "mlp": {"type": "mlp"},
    # the run defaults before issue 29: batch 1024 on every step, autograd + vmap, uniform replay draws
    "mlp-1024": {"type": "mlp", "batch": 1024, "late_batch": 1024, "kernel": "autograd", "weighted_replay": False,
                 "late_every": 1, "average": 0},
    "user-net": {"type": "learners:make_net"},
}
ROBOTS = ["planar5", "planar20", "ur5"]
EXTRA_ROBOTS = ["planar50"]


def make_net(n, m):
    """The README's user network: an ordinary single-trial module."""
    return nn.Sequential(nn.Linear(n, 64), nn.Tanh(), nn.Linear(64, m))


def held_out(goals: torch.Tensor, count: int = 400, seed: int = 123) -> torch.Tensor:
    """`count` goals uniform in the bounding box of the training goals (the same for every row)."""
    lo, hi = goals.min(0).values, goals.max(0).values
    u = torch.rand(count, goals.shape[1], generator=torch.Generator().manual_seed(seed), dtype=goals.dtype)
    return lo + (hi - lo) * u


def run(robot: str, name: str, trials: int, movements: int, seed: int = 0, overrides=None, label=None) -> dict:
    cfg = C.load_preset(ROOT / "robots" / f"{robot}.toml")
    plant = C.build_plant(cfg["plant"])
    goals = C.build_goals(cfg["goals"], plant.outcome_dim, C.coords_of(plant), plant=plant)
    learner = C.build_learner({**LEARNERS[name], **(overrides or {})}, trials, plant)
    loop = make_loop(plant, learner, goals, C.build_params(cfg.get("babbling", {})), seed=seed)
    evals = sorted({*range(0, min(movements, 300) + 1, 5), *range(0, movements + 1, 100),
                    *(m for m in MARKS if m <= movements), movements})
    marks, curve, busy = [], [], 0.0
    diverged = None
    for r in evals:
        t0 = time.perf_counter()
        try:
            loop.run_movements(r - loop.movements)
        except LearnerDiverged as e:       # reported in the row, the other rows still run
            diverged = str(e)
            break
        busy += time.perf_counter() - t0
        curve.append(measures(plant, learner, goals)["dx"])
        marks.append(r)
    dx = torch.stack(curve)
    ho = measures(plant, learner, held_out(goals))["dx"]
    return {"robot": robot, "learner": label or name, "overrides": overrides or {}, "trials": trials,
            "movements": movements, "S50": bootstrap_speed(marks, dx, 0.5), "S90": bootstrap_speed(marks, dx, 0.9),
            "dx0": float(dx[0].median()),
            "dx": {r: float(dx[marks.index(r)].median()) for r in (*MARKS, movements) if r in marks},
            "dx_max": float(dx[-1].max()),
            "held_out": float(ho.median()), "held_out_mean": float(ho.mean()),
            "finite": all(bool(torch.isfinite(t).all()) for t in (*learner.parameters(), *learner.buffers())),
            "diverged": diverged, "memory_bytes_per_trial": memory_per_trial(learner),
            "rate": loop.t * trials / max(busy, 1e-9)}


def memory_per_trial(learner) -> int:
    """Bytes of parameters and buffers (replay, covariance, optimizer moments excluded) per trial."""
    return sum(t.numel() * t.element_size() for t in (*learner.parameters(), *learner.buffers())) // learner.trials


def table(results: list[dict]) -> str:
    def mm(v):
        return "-" if v is None else f"{1000 * v:.1f}"
    rows = ["| robot | learner | S50 | S90 | D^X_100 mm | D^X_1000 mm | D^X_3000 mm | held-out mm (mean) | "
            "trial-samples/s |", "|" + "---|" * 9]
    for r in results:
        d = {int(k): v for k, v in r["dx"].items()}
        end = max(d)
        last = mm(d.get(3000)) if end in MARKS else f"{mm(d[end])} @{end}"
        note = f" (diverged: {r['diverged'][:60]})" if r.get("diverged") else ""
        rows.append(f"| {r['robot']} | {r['learner']}{note} | {r['S50']} | {r['S90']} | {mm(d.get(100))} "
                    f"| {mm(d.get(1000))} | {last} | {mm(r['held_out'])} ({mm(r.get('held_out_mean'))}) | {r['rate']:,.0f} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="+", default=ROBOTS, choices=ROBOTS + EXTRA_ROBOTS)
    ap.add_argument("--learners", nargs="+", default=list(LEARNERS), choices=list(LEARNERS))
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--movements", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", nargs="+", metavar="KEY=VALUE", help="[learner] keys for every row (JSON values)")
    ap.add_argument("--label", help="the learner column's name for these rows (default: the learner's)")
    ap.add_argument("--json", help="also write the rows to this JSON file (written after every row)")
    ap.add_argument("--merge", nargs="+", metavar="JSON", help="print one table from earlier --json files")
    args = ap.parse_args(argv)
    if args.merge:
        print(table([r for f in args.merge for r in json.loads(Path(f).read_text())]))
        return 0
    torch.set_num_threads(1)
    print(f"# {args.trials} trials x {args.movements} movements per row, preset parameters, seed {args.seed}",
          flush=True)
    results = []
    for robot in args.robots:
        for name in args.learners:
            t0 = time.time()
            results.append(run(robot, name, args.trials, args.movements, args.seed, parse_set(args.set), args.label))
            print(f"{robot} {name}: {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
            if args.json:
                Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
