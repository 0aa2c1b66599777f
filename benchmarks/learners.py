"""Online goal babbling with each learner on the same planar task and budget (thesis Sec. 6.3 setup).

    python benchmarks/learners.py [--trials 20] [--dofs 5 20] [--movements 1000]

Prints S50, S90 (movements to 0.1 D^X_0 for 50% / 90% of trials), final median D^X and trial-samples/s
for llm / poly / mlp. Learning rates: llm eta = 0.1 (thesis); poly and mlp have no thesis value for the
online loop, so each row states the rate used (--lr-poly, --lr-mlp).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Timer, planar_plant, run_curve, speeds  # noqa: E402

from gbtorch.babbling.goals import planar_grid_goals  # noqa: E402
from gbtorch.babbling.online import OnlineGoalBabbling, OnlineParams  # noqa: E402
from gbtorch.babbling.perturbation import planar_sigma  # noqa: E402
from gbtorch.config import build_learner  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--dofs", type=int, nargs="+", default=[5, 20])
    ap.add_argument("--movements", type=int, default=1000)
    ap.add_argument("--lr-llm", type=float, default=0.1)
    ap.add_argument("--lr-poly", type=float, default=0.1)
    ap.add_argument("--lr-mlp", type=float, default=0.05)
    ap.add_argument("--degree", type=int, default=3)
    ap.add_argument("--hidden", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    learners = {"llm": ({"type": "llm"}, args.lr_llm),
                "poly": ({"type": "poly", "degree": args.degree}, args.lr_poly),
                "mlp": ({"type": "mlp", "hidden": [args.hidden]}, args.lr_mlp)}
    print(f"# {args.trials} trials, {args.movements} movements each, planar arm, 5x5 goals")
    head = f"{'m':>3} {'learner':>10} {'eta':>6} {'S50':>6} {'S90':>6} {'D^X final':>10} {'trial-samples/s':>16}"
    print(head)
    print("-" * len(head))
    for m in args.dofs:
        for name, (lcfg, lr) in learners.items():
            plant = planar_plant(m)
            s = planar_sigma(m)
            g = build_learner(lcfg, args.trials, plant)
            loop = OnlineGoalBabbling(plant, g, planar_grid_goals(), OnlineParams(sigma=s, sigma_delta=0.1 * s, lr=lr),
                                      seed=args.seed)
            with Timer() as tm:
                marks, curve = run_curve(loop, args.movements, fine_until=200)
            s50, s90 = speeds(marks, curve)
            label = name if name != "poly" else f"poly(P={args.degree})"
            label = label if name != "mlp" else f"mlp({args.hidden})"
            print(f"{m:>3} {label:>10} {lr:>6} {str(s50):>6} {str(s90):>6} {float(curve[-1].median()):10.4f} "
                  f"{loop.t * args.trials / tm.seconds:16,.0f}", flush=True)


if __name__ == "__main__":
    main()
