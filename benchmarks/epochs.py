"""Chapter 5 benchmark: epoch goal babbling (Alg. 1) on the planar arm, 1D height and 2D tasks.

python benchmarks/epochs.py [--trials 20 --epochs 10000 --epochs-2d 10000 --which R,P,m,2d --solver gradient]
Prints mean / min / max final D^X (5.14) per setting with the thesis's number beside it.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import time

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from gbtorch.babbling.epochs import epoch_goal_babbling, height_task, make_polynomial, planar_task  # noqa: E402

THESIS_R = {0.05: "not all converged", 0.1: "1-2 cm", 0.2: "1-2 cm", 0.5: "1-2 cm", 1.0: "higher (~2+ cm)"}
THESIS_P = {1: "inaccurate", 2: "inaccurate", 3: "1-2 cm", 5: "few mm", 10: "~3 mm"}
THESIS_M = {2: "1-2 cm", 5: "~2 cm", 10: "~2 cm", 20: "~2 cm", 50: "~2 cm"}
THESIS_2D = {3: "< 2 cm", 10: "< 2 cm (Fig. 5.6c)"}


def run(task, trials, epochs, degree=3, radius=0.2, solver="gradient", seed=0, lstsq_rate=1.0):
    g = make_polynomial(task, trials, degree, seed=seed)
    t0 = time.time()
    out = epoch_goal_babbling(task.plant, g, task.goals, task.path, epochs, radius=radius, solver=solver,
                              lstsq_rate=lstsq_rate,
                              seed=seed, eval_every=max(1, epochs // 10))
    return out, time.time() - t0


def row(label, dx, thesis, secs):
    print(f"{label:<22} {dx.mean().item() * 100:>8.2f} {dx.min().item() * 100:>8.2f} {dx.max().item() * 100:>8.2f}"
          f"   {thesis:<22} {secs:>6.1f}")


def header(title):
    print(f"\n{title}\n{'setting':<22} {'mean cm':>8} {'min cm':>8} {'max cm':>8}   {'thesis':<22} {'time s':>6}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--epochs", type=int, default=10000)
    ap.add_argument("--epochs-2d", type=int, default=10000)
    ap.add_argument("--which", default="R,P,m,2d")
    ap.add_argument("--solver", default="gradient", choices=["gradient", "lstsq"])
    ap.add_argument("--lstsq-rate", type=float, default=1.0, help="lstsq: step toward the epoch's exact fit")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (tiny ops: more threads only spin)")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    which = a.which.split(",")
    T, E = a.trials, a.epochs
    print(f"# trials={T} epochs(1D)={E} epochs(2D)={a.epochs_2d} solver={a.solver} V=20, lr=0.2")
    if "R" in which:
        header("1D height task, m=2, P=3, exploration range R (one batch, R per trial)")
        Rs = [0.05, 0.1, 0.2, 0.5, 1.0]
        radius = torch.tensor(Rs).repeat_interleave(T)
        out, secs = run(height_task(2), T * len(Rs), E, radius=radius, solver=a.solver, seed=a.seed)
        for i, R in enumerate(Rs):
            row(f"R={R}", out["DX"][-1][i * T:(i + 1) * T], THESIS_R[R], secs / len(Rs))
    if "P" in which:
        header("1D height task, m=2, R=0.2, polynomial degree P")
        for P in (1, 2, 3, 5, 10):
            out, secs = run(height_task(2), T, E, degree=P, solver=a.solver, seed=a.seed)
            row(f"P={P}", out["DX"][-1], THESIS_P[P], secs)
    if "m" in which:
        header("1D height task, P=3, R=0.2, degrees of freedom m")
        for m in (2, 5, 10, 20, 50):
            out, secs = run(height_task(m), T, E, solver=a.solver, seed=a.seed)
            row(f"m={m}", out["DX"][-1], THESIS_M[m], secs)
    if "2d" in which:
        header(f"2D task, K=15, L=7, P=3, R=0.2, {a.epochs_2d} epochs")
        for m in (3, 10):
            out, secs = run(planar_task(m), T, a.epochs_2d, solver=a.solver, seed=a.seed, lstsq_rate=a.lstsq_rate)
            curve = " ".join(f"{d.mean().item() * 100:.1f}" for d in out["DX"][:: max(1, len(out["DX"]) // 5)])
            row(f"m={m}", out["DX"][-1], THESIS_2D[m], secs)
            print(f"{'':<22} mean cm along the run: {curve}")


if __name__ == "__main__":
    main()
