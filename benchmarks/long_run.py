#!/usr/bin/env python
"""Long-run stability: planar 20 DOF online goal babbling for many movements (default 10^5).

Checks that every learner parameter stays finite and that D^X keeps falling or stays flat: the median
D^X over each decade window of evaluations (log-spaced) may not rise above `--tol` times the previous
window's. Prints a table (movements, D^X median/max over trials, LLM units, samples/s) and writes
long_run.json plus long_run.png (learning curve) to --out. Partial results are written at every
evaluation, so a run stopped early still leaves its numbers.

    python benchmarks/long_run.py                        # 10^5 movements, 1 trial (~70 min on one core)
    python benchmarks/long_run.py --movements 10000      # the short version
    python benchmarks/long_run.py --trials 8 --rule blend --compile    # a rule, under torch.compile
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gbtorch import config as C  # noqa: E402
from gbtorch.babbling.online import make_loop  # noqa: E402
from gbtorch.evaluate import measures  # noqa: E402


def eval_points(total: int, per_decade: int = 5) -> list[int]:
    """0, then about `per_decade` log-spaced movement counts per decade up to total."""
    pts = {0, total}
    k = 0
    while True:
        r = int(round(10 ** (k / per_decade)))
        if r >= total:
            break
        pts.add(r)
        k += 1
    return sorted(pts)


def trend_ok(marks, dx_median, tol: float) -> tuple[bool, list]:
    """Median D^X per decade window [10^k, 10^(k+1)) (k >= 1); each at most tol x the previous."""
    windows = {}
    for r, d in zip(marks, dx_median):
        if r >= 10:
            windows.setdefault(int(math.floor(math.log10(r))), []).append(d)
    meds = [(10 ** k, float(torch.tensor(v).median())) for k, v in sorted(windows.items())]
    ok = all(b[1] <= tol * a[1] for a, b in zip(meds, meds[1:]))
    return ok, meds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default=str(ROOT / "robots" / "planar20.toml"))
    ap.add_argument("--movements", type=int, default=100_000)
    ap.add_argument("--trials", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--tol", type=float, default=1.10, help="allowed rise of a decade's median D^X (x previous)")
    ap.add_argument("--out", default="runs/long_run")
    ap.add_argument("--rule", help="LLM rule instead of the preset's (local, gradient, annealed, blend)")
    ap.add_argument("--compile", action="store_true", help="run the loop under torch.compile (gbtorch.babbling.compiled)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = C.load_preset(args.preset)
    if args.rule:
        cfg.setdefault("learner", {})["rule"] = args.rule
    plant = C.build_plant(cfg["plant"])
    goals = C.build_goals(cfg["goals"], plant.outcome_dim, C.coords_of(plant))
    learner = C.build_learner(cfg.get("learner", {}), args.trials, plant)
    loop = make_loop(plant, learner, goals, C.build_params(cfg.get("babbling", {})), seed=args.seed)
    if args.compile:
        from gbtorch.babbling.compiled import compile_loop

        compile_loop(loop)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    marks, curve, rows = [], [], []
    t0 = time.time()
    finite = True
    print(f"{'movements':>10} {'D^X median':>11} {'D^X max':>9} {'units':>6} {'samples/s':>10} {'elapsed s':>10}")
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM stops like Ctrl-C: table and plot still written
    ok, windows = True, []
    for target in eval_points(args.movements):
        t1, s1 = time.time(), loop.t
        try:
            loop.run_movements(target - loop.movements)
        except KeyboardInterrupt:
            print(f"stopped at movement {loop.movements} (sample {loop.t})", flush=True)
            break
        rate = (loop.t - s1) / max(time.time() - t1, 1e-9)
        dx = measures(plant, learner, goals)["dx"]
        finite = finite and all(bool(torch.isfinite(p).all()) for p in learner.state_dict().values()
                                if torch.is_tensor(p) and p.is_floating_point())
        marks.append(loop.movements)
        curve.append(dx.clone())
        units = int(learner.count.max()) if hasattr(learner, "count") else None
        rows.append({"movements": loop.movements, "dx_median": float(dx.median()), "dx_max": float(dx.max()),
                     "units": units, "samples_per_s": round(rate, 1), "elapsed_s": round(time.time() - t0, 1)})
        r = rows[-1]
        print(f"{r['movements']:>10} {r['dx_median']:>11.5f} {r['dx_max']:>9.5f} {units!s:>6} "
              f"{r['samples_per_s']:>10.0f} {r['elapsed_s']:>10.1f}", flush=True)
        ok, windows = trend_ok(marks, [x["dx_median"] for x in rows], args.tol)
        result = {"preset": args.preset, "movements_target": args.movements, "trials": args.trials,
                  "seed": args.seed, "rows": rows, "params_finite": finite, "trend_ok": ok,
                  "decade_medians": windows, "complete": loop.movements >= args.movements}
        (out / "long_run.json").write_text(json.dumps(result, indent=2) + "\n")
    from gbtorch.plots import learning_curve

    learning_curve(marks, torch.stack(curve), out / "long_run.png",
                   title=f"planar 20 DOF, {args.trials} trial(s), {marks[-1]} movements")
    print(f"parameters finite: {finite}; D^X falling or flat per decade: {ok} {windows}")
    return 0 if finite and ok else 1


if __name__ == "__main__":
    sys.exit(main())
