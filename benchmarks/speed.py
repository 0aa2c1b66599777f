"""Loop speed: samples/s at B = 1 and trial-samples/s at B = 100, 1000, closed-form vs URDF plant.

    python benchmarks/speed.py [--dofs 5 20 50] [--batches 1 100 1000] [--seconds 2]

Also the plant step alone, URDF (fused FK) vs closed-form planar FK, as a ratio in the same run.
One thread (torch.set_num_threads(1)), as the machines here are shared.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import planar_loop, planar_plant  # noqa: E402


def rate(fn, seconds: float, warm: int = 20) -> float:
    """Calls per second of fn over about `seconds`."""
    for _ in range(warm):
        fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            fn()
        n += 10
    return n / (time.perf_counter() - t0)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--dofs", type=int, nargs="+", default=[5, 20, 50])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 100, 1000])
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    print("# whole loop (Alg. 2, LLM, one learning step per sample), after 100 movements of warm-up (10 at B = 1000)")
    print(f"{'m':>3} {'B':>5} {'planar trial-samples/s':>23} {'URDF trial-samples/s':>21} {'URDF/planar':>11}")
    for m in args.dofs:
        for B in args.batches:
            out = []
            for kind in ("planar", "urdf"):
                loop = planar_loop(m, B, kind=kind)
                loop.run_movements(100 if B <= 100 else 10)
                out.append(B * rate(loop.sample, args.seconds))
            print(f"{m:>3} {B:>5} {out[0]:23,.0f} {out[1]:21,.0f} {out[1] / out[0]:11.2f}", flush=True)
    print()
    print("# plant.step alone (clamp + FK), microseconds per call")
    print(f"{'m':>3} {'B':>5} {'planar us':>10} {'URDF us':>9} {'pk us':>9} {'URDF/planar':>11}")
    for m in args.dofs:
        for B in args.batches:
            q = torch.randn(B, m)
            us = []
            for kind in ("planar", "urdf", "pk"):
                plant = planar_plant(m, "urdf" if kind == "pk" else kind)
                if kind == "pk":
                    from gbtorch.plants import UrdfPlant
                    from common import URDF
                    plant = UrdfPlant(URDF / f"planar_{m}.urdf", "tip", coords="xy", backend="pk")
                with torch.inference_mode():
                    us.append(1e6 / rate(lambda: plant.step(q), args.seconds / 2))
            print(f"{m:>3} {B:>5} {us[0]:10.1f} {us[1]:9.1f} {us[2]:9.1f} {us[1] / us[0]:11.2f}", flush=True)


if __name__ == "__main__":
    main()
