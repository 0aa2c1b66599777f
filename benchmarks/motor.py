"""Motor vs goal babbling (Sec. 2.4, Fig. 2.6 vs Alg. 1) on the 2D planar task, same learner and budget.

python benchmarks/motor.py [--trials 10 --epochs 2000 --m 3,10]
Motor babbling: uniform random actions in ±π (and, as a kinder variant, in q_home ± 0.5), exact
least-squares fit of the same polynomial on as many samples as goal babbling used (capped by
--max-motor-samples: a least-squares average stops changing long before that).
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from gbtorch.babbling.epochs import epoch_goal_babbling, height_task, make_polynomial, planar_task  # noqa: E402
from gbtorch.babbling.motor import motor_babbling  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--epochs", type=int, default=2000)
    ap.add_argument("--m", default="3,10")
    ap.add_argument("--max-motor-samples", type=int, default=2_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lstsq", action="store_true", help="also run goal babbling with exact WLS steps")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (tiny ops: more threads only spin)")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    print(f"# trials={a.trials}, goal babbling {a.epochs} epochs (V=20, P=3, R=0.2, lr=0.2)")
    print(f"{'task':<16} {'method':<28} {'samples':>10} {'mean D^X cm':>12} {'max cm':>8} {'time s':>7}")
    tasks = [planar_task(int(m)) for m in a.m.split(",")] + [height_task(2)]
    for task in tasks:
        g = make_polynomial(task, a.trials, seed=a.seed)
        t0 = time.time()
        out = epoch_goal_babbling(task.plant, g, task.goals, task.path, a.epochs, seed=a.seed, eval_every=a.epochs)
        budget = out["samples_per_epoch"] * a.epochs
        dx = out["DX"][-1]
        print(f"{task.name:<16} {'goal babbling':<28} {budget:>10} {dx.mean() * 100:>12.2f} {dx.max() * 100:>8.2f}"
              f" {time.time() - t0:>7.1f}")
        if a.lstsq:  # the same exact least-squares regression step the motor baseline gets
            t0 = time.time()
            g = make_polynomial(task, a.trials, seed=a.seed)
            dx = epoch_goal_babbling(task.plant, g, task.goals, task.path, a.epochs, seed=a.seed, solver="lstsq",
                                     eval_every=a.epochs)["DX"][-1]
            print(f"{task.name:<16} {'goal babbling (lstsq step)':<28} {budget:>10} {dx.mean() * 100:>12.2f}"
                  f" {dx.max() * 100:>8.2f} {time.time() - t0:>7.1f}")
        n = min(budget, a.max_motor_samples)
        home = task.plant.home
        for label, lo, hi in (("motor babbling ±π", -math.pi, math.pi),
                              ("motor babbling home ± 0.5", home - 0.5, home + 0.5)):
            t0 = time.time()
            res = motor_babbling(task.plant, make_polynomial(task, a.trials, seed=a.seed), task.goals, n,
                                 low=lo, high=hi, seed=a.seed)
            print(f"{task.name:<16} {label:<28} {n:>10} {res['DX'].mean() * 100:>12.2f} {res['DX'].max() * 100:>8.2f}"
                  f" {time.time() - t0:>7.1f}")


if __name__ == "__main__":
    main()
