"""Bootstrapping speed and accuracy of online goal babbling on planar arms (thesis Sec. 6.3).

    python benchmarks/bootstrap.py                      # 100 trials, m in {2,5,10,20,50}, eta in {0.01,0.1,0.5}
    python benchmarks/bootstrap.py --trials 20 --dofs 5 --rates 0.1
    python benchmarks/bootstrap.py --dofs 5 50 --rates 0.1 0.5 --kernels eager fused   # both LLM kernels, same rows

Prints S(0.5, 0.1 D0), S(0.9, 0.1 D0) and median D^X after 100 and 1000 movements next to the thesis.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Timer, at, planar_loop, run_curve, speeds  # noqa: E402

# (m, eta) -> what the thesis reports (SPEC "Reference numbers"); '' where it gives no number
THESIS = {
    (5, 0.1): "D100 ~0.04",
    (5, 0.01): "~2000 mv to D 0.04",
    (5, 0.5): "S50 = 34",
    (50, 0.1): "S50 = 128, S90 = 364",
}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--dofs", type=int, nargs="+", default=[2, 5, 10, 20, 50])
    ap.add_argument("--rates", type=float, nargs="+", default=[0.01, 0.1, 0.5])
    ap.add_argument("--movements", type=int, default=1000, help="movements for eta >= 0.1 (x3 for eta < 0.1)")
    ap.add_argument("--rule", default="blend", choices=["local", "gradient", "annealed", "blend"])
    ap.add_argument("--plant", default="planar", choices=["planar", "urdf"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--explore-gain", type=float, default=None,
                    help="re-exploration gain (default: the run default, 5; 1: the thesis's loop, before issue 24)")
    ap.add_argument("--kernels", nargs="+", default=[None], choices=["eager", "fused"],
                    help="LLM kernels, one row each (default: the run default, fused with numba)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    gain = "run default" if args.explore_gain is None else f"{args.explore_gain:g}"
    print(f"# {args.trials} trials per row, LLM rule={args.rule}, plant={args.plant}, explore_gain {gain}; S in movements (None: not "
          f"reached), D^X medians in m")
    head = f"{'m':>3} {'eta':>5} {'kernel':>6} {'D0':>7} {'S50':>6} {'S90':>6} {'D^X@100':>8} {'D^X@1000':>8} {'last':>9} {'s':>6}  thesis"
    print(head)
    print("-" * len(head))
    for m in args.dofs:
        for lr, kernel in ((lr, k) for lr in args.rates for k in args.kernels):
            total = args.movements * (3 if lr < 0.1 else 1)
            loop = planar_loop(m, args.trials, lr, args.seed, args.plant, args.rule, kernel=kernel,
                               explore_gain=args.explore_gain)
            with Timer() as tm:
                marks, curve = run_curve(loop, total)
            s50, s90 = speeds(marks, curve)
            print(f"{m:>3} {lr:>5} {loop.learner.kernel:>6} {float(curve[0].median()):7.3f} {str(s50):>6} {str(s90):>6} "
                  f"{at(marks, curve, 100):8.4f} {at(marks, curve, 1000):8.4f} "
                  f"{float(curve[-1].median()):.4f}@{marks[-1]} {tm.seconds:6.0f}  {THESIS.get((m, lr), '')}",
                  flush=True)


if __name__ == "__main__":
    main()
