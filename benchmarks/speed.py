"""Loop and plant speed against the NumPy reference (issue 13), as ratios measured in the same run.

    python benchmarks/speed.py [--dofs 5 20 50] [--batches 1 100 1000] [--seconds 2] [--no-presets] [--compile]
    python benchmarks/speed.py --memory [--compile] [--kernel eager] [--explore-gain 1]   # peak RSS, B = 1000, m = 50
    python benchmarks/speed.py --breakdown     # per-sample microseconds: forward, learn, plant, normals, the rest

Table 1, the whole Algorithm 2 loop (LLM, one learning step per sample) on the closed-form planar arm and
on the committed URDF through the fused FK, in trial-samples/s, with the LLM's fused kernel (the run default with
numba: the sample in two numba passes, babbling/fused.py + llm_fused.py) and, column "eager", the URDF loop with
the eager kernel; next to the NumPy reference
(benchmarks/reference.py: one trial, float64, the same formulas) at the same m, and the ratio URDF / NumPy
with the issue's target (issues 13, 28; B = 1, m = 20: >= 1; B = 100: >= 50; B = 1000: >= 150). Column "limit":
the cache-resident limit, one read + write of every used parameter (W, o) of every trial per sample in numba
and nothing else (`touch`), and "URDF/limit" how far the whole loop is from it. With --compile also the URDF
loop under torch.compile (gbtorch.babbling.compiled, opt-in; compiling takes about a minute per row and is
not timed) and its ratio. Rates are CPU time of this process (time.process_time), not wall time: the machines
here are shared and a waiting process would count the others' work. The NumPy reference and the URDF loops
alternate three times per row and each ratio is the median of the three per-round ratios.
Table 2, plant.step alone (clamp + FK) in microseconds: closed-form planar FK, the fused URDF FK and
pytorch-kinematics (backend "pk"), for the planar URDFs and the 7-DOF presets' chains (built through
gbtorch.config as train.py does, compared with the closed-form arm of the same number of joints);
target URDF / planar <= 3. One thread (torch.set_num_threads(1)).
"""
from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "benchmarks"), str(ROOT)]          # this checkout's gbtorch, not an installed one
import reference  # noqa: E402
from common import URDF, planar_loop, planar_plant  # noqa: E402

from gbtorch.learners.llm_fused import njit  # noqa: E402  (numba's, or a no-op without it)

TARGET = {1: 1.0, 100: 50.0, 1000: 150.0}      # issue 13: URDF loop / NumPy reference (B = 1 at m = 20)
PRESETS = ("panda", "iiwa")


def touch_pass(learner):
    """One read + write of every used W and o entry of every trial (copies), as a numba loop: the floor of a
    fused step that touches each parameter once per sample. None without numba."""
    from gbtorch.learners import llm_fused
    if not llm_fused.AVAILABLE:
        return None
    W, o, count = learner.W.detach().numpy().copy(), learner.o.detach().numpy().copy(), learner.count.numpy().copy()
    c = W.dtype.type(1e-30)
    touch(W, o, count, c)
    return lambda: touch(W, o, count, c)


@njit(cache=True)
def touch(W, o, count, c):
    for b in range(W.shape[0]):
        for j in range(W.shape[1]):
            oj = o[b, j]
            for k in range(count[b]):
                oj[k] += c
            for i in range(W.shape[2]):
                Wji = W[b, j, i]
                for k in range(count[b]):
                    Wji[k] += c


def rate(fn, seconds: float, warm: int = 20) -> float:
    """Calls per CPU second of fn over about `seconds` of CPU time."""
    for _ in range(warm):
        fn()
    n, t0 = 0, time.process_time()
    while time.process_time() - t0 < seconds:
        for _ in range(10):
            fn()
        n += 10
    return n / (time.process_time() - t0)


def numpy_rate(m: int, samples: int = 3000, rule: str = "blend") -> float:
    """The NumPy reference's samples per CPU second (Algorithm 2, LLM, planar arm, `samples` samples from scratch)."""
    t0 = time.process_time()
    reference._speed(m, samples, rule)
    return samples / (time.process_time() - t0)


def loop_row(m: int, B: int, seconds: float, compiled: bool, rounds: int = 3, rule: str = "blend"):
    """Rates {planar, urdf, [compiled], numpy} and the ratios {urdf, [compiled]} / NumPy for one row. gbtorch's
    loops are warmed up by 100 movements (10 at B > 100); the URDF loops and the NumPy reference then alternate
    `rounds` times and each ratio is the median of the per-round ratios, so a change in the machine's load hits
    both sides. The compiled loop runs blocks of samples, so it is timed by movements."""
    from gbtorch.babbling.compiled import compile_loop

    kinds = ("planar", "urdf", "eager", "compiled") if compiled else ("planar", "urdf", "eager")
    loops = {}
    for kind in kinds:
        loops[kind] = planar_loop(m, B, kind="planar" if kind == "planar" else "urdf", rule=rule,
                                  kernel="eager" if kind == "eager" else "fused")
        if kind == "compiled":
            compile_loop(loops[kind])
        loops[kind].run_movements(100 if B <= 100 else 10)
    calls = {k: (lambda lp=lp: lp.run_movements(1)) if k == "compiled" else lp.sample for k, lp in loops.items()}
    per_call = {k: B * (loops[k].params.L if k == "compiled" else 1) for k in kinds}
    limit = touch_pass(loops["urdf"].learner)                 # at the units the fused loop has after warm-up
    if limit is not None:
        kinds, calls["limit"], per_call["limit"] = (*kinds, "limit"), limit, B
    with torch.no_grad():
        rates = {"planar": [per_call["planar"] * rate(calls["planar"], seconds)]}
        for _ in range(rounds):
            rates.setdefault("numpy", []).append(numpy_rate(m, rule=rule))
            for k in kinds[1:]:
                rates.setdefault(k, []).append(per_call[k] * rate(calls[k], seconds / rounds, warm=2 if k == "compiled" else 20))
    med = {k: sorted(v)[len(v) // 2] for k, v in rates.items()}
    ratios = {k: sorted(u / r for u, r in zip(rates[k], rates["numpy"]))[rounds // 2] for k in kinds[1:]}
    return med, ratios


def loop_table(dofs, batches, seconds, compiled=False, rule="blend"):
    print("# whole loop (Alg. 2, LLM, one learning step per sample), trial-samples per CPU second; NumPy =")
    print("# benchmarks/reference.py (one trial at the same m), alternated with the URDF loops 3 times: medians,")
    print("# ratios = median ratios; planar, URDF: the fused LLM kernel; 'eager' = the URDF loop with the eager kernel;")
    print("# 'compiled' = the URDF loop under gbtorch.babbling.compiled (torch.compile); 'limit' = one read + write of")
    print("# the parameters per sample (touch_pass); target on URDF/NumPy (the fused kernel, no --compile)")
    cols = ["urdf", "eager", *(["compiled"] if compiled else []), "limit"]
    names = {"urdf": "URDF", "eager": "eager", "compiled": "comp", "limit": "limit"}
    print(f"{'m':>3} {'B':>5} {'planar':>10} " + " ".join(f"{names[k]:>10}" for k in cols) + f" {'NumPy ref':>10} "
          + " ".join(f"{names[k] + '/NumPy':>11}" for k in cols) + f" {'URDF/limit':>10}  target")
    for m in dofs:
        for B in batches:
            med, ratios = loop_row(m, B, seconds, compiled, rule=rule)
            target = TARGET.get(B) if (B != 1 or m == 20) else None
            mark = "" if target is None else f">= {target:g} {'met' if ratios['urdf'] >= target else 'MISSED'}"
            line = f"{m:>3} {B:>5} {med['planar']:10,.0f} " + " ".join(f"{med.get(k, 0):10,.0f}" for k in cols)
            line += f" {med['numpy']:10,.0f} " + " ".join(f"{ratios.get(k, 0):11.2f}" for k in cols)
            line += f" {med['urdf'] / med['limit'] if 'limit' in med else 0:10.3f}"
            print(f"{line}  {mark}", flush=True)


def step_us(plant, q, seconds: float) -> float:
    with torch.inference_mode():
        return 1e6 / rate(lambda: plant.step(q), seconds)


def preset_plants(name: str):
    """The preset's URDF plant (fused) and the same through pytorch-kinematics, built as train.py does."""
    from gbtorch import config as C

    pcfg = C.load_preset(ROOT / "robots" / f"{name}.toml")["plant"]
    return C.build_plant(pcfg), C.build_plant({**pcfg, "backend": "pk"})


def step_table(dofs, batches, seconds, presets):
    from gbtorch.plants import PlanarArm, UrdfPlant

    print("# plant.step alone (clamp + FK), microseconds per call; target URDF/planar <= 3")
    print(f"{'chain':>8} {'B':>5} {'planar us':>10} {'URDF us':>9} {'pk us':>9} {'URDF/planar':>11}")
    cases = [(f"planar{m}", m, planar_plant(m, "urdf"),
              UrdfPlant(URDF / f"planar_{m}.urdf", "tip", coords="xy", backend="pk")) for m in dofs]
    if presets:
        try:
            cases += [(name, 7, *preset_plants(name)) for name in PRESETS]
        except Exception as e:  # the robots extra (example-robot-data, pybullet) is optional
            print(f"# presets skipped: {e}")
    for label, m, urdf, pk in cases:
        closed = PlanarArm(m)
        for B in batches:
            g = torch.Generator().manual_seed(B)
            qp = closed.home + 0.3 * torch.randn(B, m, generator=g)
            qu = urdf.home + 0.3 * torch.randn(B, urdf.action_dim, generator=g)
            us = [step_us(closed, qp, seconds / 2), step_us(urdf, qu, seconds / 2), step_us(pk, qu, seconds / 4)]
            print(f"{label:>8} {B:>5} {us[0]:10.1f} {us[1]:9.1f} {us[2]:9.1f} {us[1] / us[0]:11.2f}", flush=True)


def memory(movements: int = 1000, B: int = 1000, m: int = 50, every: int = 25, compiled: bool = False,
           rule: str = "blend", kernel: str = "fused", explore_gain: float | None = None) -> None:
    """Peak resident set size (getrusage) of a fresh process while B trials at m DOF (URDF) run `movements`
    movements; printed every `every` movements, so a run cut short still tells how far it got."""
    t0 = time.perf_counter()
    loop = planar_loop(m, B, kind="urdf", rule=rule, kernel=kernel, explore_gain=explore_gain)
    if compiled:
        from gbtorch.babbling.compiled import compile_loop

        compile_loop(loop)
    while loop.movements < movements:
        loop.run_movements(min(every, movements - loop.movements))
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024          # KiB on Linux
        units = loop.learner.count
        print(f"# B = {B}, m = {m}, kernel {kernel}, explore_gain {loop.params.explore_gain:g}, {loop.movements} "
              f"movements: peak RSS {peak:,.0f} MiB, {time.perf_counter() - t0:,.0f} s, "
              f"units per trial {int(units.min())}-{int(units.max())} "
              f"(capacity {loop.learner.capacity})", flush=True)


def breakdown(m: int = 20, batches=(1, 100, 1000)) -> None:
    """Where a sample's CPU time goes (URDF loop, one thread): the whole sample, then timed alone on the loop's
    state: the LLM's forward and learning step (w = 0, state restored), the plant's step and the walk's normals
    (one chunk of the TrialRNG stream per CHUNK samples, amortised); "rest" is what the sample spends besides
    (weights, path, walk, glue; with the fused kernel the sample's two kernels replace forward + learn + most of it)."""
    from gbtorch.rng import CHUNK

    def us(fn, n):
        for _ in range(10):
            fn()
        t0 = time.process_time()
        for _ in range(n):
            fn()
        return (time.process_time() - t0) / n * 1e6

    print(f"# m = {m}, CPU microseconds per sample\n{'B':>5} {'kernel':>6} {'sample':>8} {'forward':>8} {'learn':>8} "
          f"{'plant':>8} {'normals':>8} {'rest':>8} {'units':>5}")
    for B in batches:
        for kernel in ("fused", "eager"):
            loop, n = planar_loop(m, B, kind="urdf", kernel=kernel), 400 if B < 1000 else 40
            with torch.no_grad():
                loop.run_movements(40 if B <= 100 else 10)
                g, x, q = loop.learner, loop.x_prev.clone(), loop.q_prev.clone()
                sample, state = us(loop.sample, n), {k: v.clone() for k, v in g.state_dict().items()}
                w = torch.zeros(B)
                fwd = us(lambda g=g, x=x: g(x), n)
                learn = us(lambda g=g, x=x, q=q, w=w: g.learn(x, q, w, 0.1), n)
                g.load_state_dict(state)
                plant = us(lambda lp=loop, q=q: lp.plant.step(q), n)
                rng, shape = loop.rng, (loop.perturbation.m, loop.perturbation.n + 1)
                normals = us(lambda r=rng, s=shape: r._block("perturbation/walk", "normal", 0, s, CHUNK), max(4, n // 20))
                normals /= CHUNK
            rest = sample - fwd - learn - plant - normals
            print(f"{B:>5} {kernel:>6} {sample:8.0f} {fwd:8.0f} {learn:8.0f} {plant:8.0f} {normals:8.0f} {rest:8.0f} "
                  f"{int(g.count.max()):>5}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--dofs", type=int, nargs="+", default=[5, 20, 50])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 100, 1000])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--no-presets", action="store_true", help="skip the 7-DOF presets in the plant table")
    ap.add_argument("--memory", action="store_true", help="only the peak-RSS run (B = 1000, m = 50, 1000 movements)")
    ap.add_argument("--compile", action="store_true", help="also the URDF loop under torch.compile (compiled.py)")
    ap.add_argument("--rule", default="blend", help="the LLM rule of every loop and of the NumPy reference (default: "
                    "the run default, blend)")
    ap.add_argument("--breakdown", action="store_true", help="only where a sample's time goes (m = 20, both kernels)")
    ap.add_argument("--kernel", default="fused", help="the LLM kernel of the --memory run (default: fused, the run default with numba)")
    ap.add_argument("--explore-gain", type=float, default=None, help="the --memory run's re-exploration gain (default: "
                    "the run default, 5; 1: the loop the 559 MiB of 2026-12-15 were measured on, before issue 24)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.memory:
        return memory(compiled=args.compile, rule=args.rule, kernel=args.kernel, explore_gain=args.explore_gain)
    if args.breakdown:
        return breakdown()
    loop_table(args.dofs, args.batches, args.seconds, args.compile, args.rule)
    print()
    step_table(args.dofs, args.batches, args.seconds, not args.no_presets)


if __name__ == "__main__":
    main()
