"""The slow tail of trials (issue 24, part 1: diagnosis): what makes the worst trials slow.

    OMP_NUM_THREADS=1 python benchmarks/tail.py [--configs planar5 planar20] [--trials 100] [--movements 2000]
        [--seed 0] [--worst 10] [--plot tail.png] [--json FILE] [--set KEY=VALUE ...] [--stall-explore THR CAP]
        [--kernel eager|fused]

Each preset (robots/*.toml as shipped: LLM rule blend) runs B trials batched, seed 0. Every trial is evaluated
on 400 held-out goals drawn uniformly in the goal box (the bounding box of the preset's goals, generator seed
`--goal-seed`) at marks along the run, without perturbation (evaluate.measures). The benchmark only observes:
it wraps the learner's `learn` (the sample's outcome x and weight w, as `_execute_and_learn` passes them) and
the perturbation's call (the amplitude ||E_t(x*_t)|| along the path); no library code changes and nothing
passes between trials. So the LLM runs its eager kernel here (the run default's fused sample makes neither
call; same formulas); `--kernel fused` runs the run default and prints the held-out tables only.

Tables, for the worst trials (highest held-out mean at the end) against typical ones (the trials ranked
around the median, same count):
  histogram  per-trial held-out means, counts per bin; trials above 5 mm / 1 cm / 2 cm
  regions    held-out error per goal region (distance from the base) over time
  units      LLM prototypes per region at the end
  weights    weight mass and effective sample count (sum w)^2 / sum w^2 per region of the outcome x,
             share of samples with w > 0.1 max, mean w
  explore    ||E_t(x*)|| along the path (mean, early / late), the walk's ||A||_F and ||b|| at t = 0
  posture    at the held-out goals: g(x*) total curl sum_i>1 q_i, negative joints, |q - q_home|, per region
  visits     goal-directed movements that ended at each training-goal ring

--stall-explore THR CAP (a candidate fix, off by default, benchmark-side only): each preset runs twice on the
same trials, as shipped and with the perturbation of a goal-directed movement scaled by clamp(e_k / THR, 1, CAP),
e_k the trial's own EMA (0.7 old / 0.3 new) of its reaching error ||x_L - x*|| at the movement's goal k (the
error the selector observes). Only the output E_t(x*) is scaled, not the walk, and no RNG draw changes. The
reaching error under perturbation is ~4 cm in a typical trial (median EMA), so THR = 0.01 boosts almost every
movement (uniformly larger exploration) and THR = 0.1 only the goals a trial keeps missing by > 10 cm.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]                               # this checkout's gbtorch, not an installed one
from gbtorch import config as C  # noqa: E402
from gbtorch.babbling.online import make_loop  # noqa: E402
from gbtorch.babbling.perturbation import LinearPerturbation  # noqa: E402
from gbtorch.evaluate import measures  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import parse_set  # noqa: E402

BINS_MM = (0, 1, 2, 3, 4, 5, 7.5, 10, 15, 20, 30, 50, float("inf"))
RINGS = (0.0, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 10.0)        # distance of a goal from the base, m


def ring_of(x: torch.Tensor) -> torch.Tensor:
    """Index of the ring (RINGS) of points x (..., 2) by their distance from the base."""
    return torch.bucketize(x.norm(dim=-1).contiguous(), torch.tensor(RINGS[1:-1], dtype=x.dtype))


def ring_names() -> list[str]:
    return [f"{a:.1f}-{b:.1f}" if b < 10 else f">{a:.1f}" for a, b in zip(RINGS[:-1], RINGS[1:])]


def marks_for(movements: int) -> list[int]:
    base = [0, 50, 100, 200, 300, 500, 750, 1000, 1500, 2000, 3000, 5000, 10000]
    return sorted({m for m in base if m <= movements} | {movements})


class Recorder:
    """Per-sample observations of the loop, reduced on the fly: per trial and ring of x the weight sum, the sum
    of squares and the count of samples with weight; the perturbation amplitude per trial and sample."""

    def __init__(self, loop, rings: int, stall=None):
        self.loop, B = loop, loop.trials
        dt = loop.plant.home.dtype
        K = loop.goals.shape[0]
        self.reach = torch.full((B, K), float("nan"), dtype=dt)    # --stall-explore: reaching-error EMA per goal
        self.scale_t, self.scale = -1, None
        self.wsum = torch.zeros(B, rings, dtype=torch.float64)
        self.w2sum = torch.zeros(B, rings, dtype=torch.float64)
        self.n = torch.zeros(B, rings, dtype=torch.float64)
        self.wmax = torch.zeros(B, dtype=torch.float64)
        self.ws = []                                       # (B,) per sample, float32: for the share above 0.1 max
        self.amp = []                                      # ||E(x*)|| (B,) per sample
        self.ab0 = loop.perturbation.ab.clone()
        learner, orig = loop.learner, loop.learner.learn
        rec = self

        def learn(x, q, w, lr):
            r = ring_of(x)
            wd = w.to(torch.float64)
            oh = torch.nn.functional.one_hot(r, rings).to(torch.float64)
            rec.wsum += oh * wd[:, None]
            rec.w2sum += oh * (wd * wd)[:, None]
            rec.n += oh
            rec.ws.append(w.to(torch.float32).clone())
            return orig(x, q, w, lr)

        learner.learn = learn                              # instance attribute: the loop calls self.learner.learn

        class Recording(LinearPerturbation):
            def __call__(self, x):
                e = LinearPerturbation.__call__(self, x)
                if stall is not None:                      # amplitude x clamp(EMA error of the goal / thr, 1, cap)
                    mv = rec.loop.t // rec.loop.params.L
                    if rec.scale_t != mv:
                        g = rec.loop.goals
                        k = (rec.loop.x_end.unsqueeze(1) - g).norm(dim=-1).argmin(-1)
                        r = rec.reach[torch.arange(B), k].nan_to_num(0.0)
                        rec.scale_t, rec.scale = mv, (r / stall[0]).clamp(1.0, stall[1]).unsqueeze(-1)
                    e = e * rec.scale
                gd = rec.loop.goal_directed                # homeward trials: NaN (not on a goal path)
                rec.amp.append(torch.where(gd, e.norm(dim=-1), float("nan")).to(torch.float32))
                return e

        loop.perturbation.__class__ = Recording
        del dt


def run(name: str, trials: int, movements: int, seed: int, goal_seed: int, n_goals: int,
        stall: tuple[float, float] | None = None, babbling: dict | None = None, kernel: str = "eager") -> dict:
    cfg = C.load_preset(ROOT / "robots" / f"{name}.toml")
    cfg["babbling"] = {**cfg.get("babbling", {}), **(babbling or {})}
    cfg["learner"] = {**cfg.get("learner", {}), "kernel": kernel}
    plant = C.build_plant(cfg["plant"], goals=cfg["goals"])
    goals = C.build_goals(cfg["goals"], plant.outcome_dim, C.coords_of(plant), plant=plant)
    learner = C.build_learner(cfg.get("learner", {}), trials, plant)
    params = C.build_params(cfg.get("babbling", {}))
    loop = make_loop(plant, learner, goals, params, seed=seed)
    lo, hi = goals.min(0).values, goals.max(0).values
    gen = torch.Generator().manual_seed(goal_seed)
    held = lo + (hi - lo) * torch.rand(n_goals, goals.shape[1], generator=gen, dtype=torch.float64).to(goals.dtype)
    R = len(RINGS) - 1
    rec = Recorder(loop, R, stall) if kernel == "eager" else None       # it observes learner.learn, the eager path
    train_ring = ring_of(goals)
    visits = torch.zeros(trials, R, dtype=torch.float64)
    orig_observe = loop.selector.observe

    def observe(ended, err):                               # a goal-directed movement ended: count its ring
        visits.add_(torch.nn.functional.one_hot(ring_of(loop.x_end), R).to(torch.float64) * ended[:, None])
        if rec is not None and stall is not None:          # per trial and goal: EMA of its own reaching error
            k = (loop.x_end.unsqueeze(1) - goals).norm(dim=-1).argmin(-1)
            row = rec.reach[torch.arange(trials), k]
            new = torch.where(torch.isnan(row), err, 0.7 * row + 0.3 * err)
            rec.reach[torch.arange(trials), k] = torch.where(ended, new, row).to(rec.reach.dtype)
        return orig_observe(ended, err)

    loop.selector.observe = observe
    del train_ring
    marks, errs = [], []
    t0 = time.time()
    for r in marks_for(movements):
        loop.run_movements(r - loop.movements)
        marks.append(r)
        errs.append(measures(plant, learner, held)["errors"].double())
        print(f"  {name}: {r} movements, median held-out {1000 * float(errs[-1].mean(-1).median()):.2f} mm "
              f"({time.time() - t0:.0f} s)", file=sys.stderr, flush=True)
    with torch.no_grad():
        q_held = learner(held.expand(trials, *held.shape))             # (B, K, m) the commands at held-out goals
    P = learner.prototypes[..., :].clone()
    units = torch.stack([(ring_of(P[b, : int(learner.count[b])]).bincount(minlength=R)) for b in range(trials)])
    out = {}
    if rec is not None:
        near = rec.n[:, :2].sum(-1)
        out = {"samples_near": near / rec.n.sum(-1), "w_near": rec.wsum[:, :2].sum(-1) / near.clamp_min(1)}
    return {**out, "name": name, "marks": marks, "errors": torch.stack(errs), "held": held, "q": q_held.double(),
            "home": plant.home.double(), "units": units, "rec": rec, "visits": visits, "seconds": time.time() - t0,
            "count": learner.count.clone()}


def mm(v: float) -> str:
    return f"{1000 * v:.2f}"


def histogram(res: dict) -> dict:
    means = res["errors"][-1].mean(-1)
    B = means.numel()
    print(f"\n# {res['name']}: {B} trials x {res['marks'][-1]} movements, 400 held-out goals uniform in the goal box "
          f"({res['seconds'] / 60:.1f} min)")
    print(f"held-out mean over trials {mm(float(means.mean()))} mm, median {mm(float(means.median()))}, q90 "
          f"{mm(float(means.quantile(0.9)))}, worst {mm(float(means.max()))}; best 90 mean "
          f"{mm(float(means.sort().values[: int(0.9 * B)].mean()))} mm")
    over = {t: int((means > t / 1000).sum()) for t in (5, 10, 20)}
    print(f"trials > 5 mm: {over[5]}, > 1 cm: {over[10]}, > 2 cm: {over[20]}")
    counts = []
    print("bin (mm)      count")
    for a, b in zip(BINS_MM[:-1], BINS_MM[1:]):
        c = int(((means * 1000 >= a) & (means * 1000 < b)).sum())
        counts.append(c)
        print(f"{a:>5g}-{b:<6g} {c:>5}  {'#' * c}")
    return {"mean": float(means.mean()), "median": float(means.median()), "q90": float(means.quantile(0.9)),
            "worst": float(means.max()), "over": over, "bins": list(BINS_MM), "counts": counts}


def groups(res: dict, k: int):
    order = res["errors"][-1].mean(-1).argsort()
    B = order.numel()
    mid = B // 2
    return order[-k:].flip(0), order[max(0, mid - k // 2): mid - k // 2 + k]


def diagnose(res: dict, k: int) -> dict:
    worst, typ = groups(res, k)
    names = ring_names()
    R = len(names)
    held, err = res["held"], res["errors"]                 # err (T, B, K)
    hr = ring_of(held)
    nring = hr.bincount(minlength=R)
    out = {"worst": worst.tolist(), "typical": typ.tolist()}
    print(f"worst trials {worst.tolist()}\ntypical (median-ranked) {typ.tolist()}")
    print("held-out goals per ring (m from base): " + ", ".join(f"{n} {int(c)}" for n, c in zip(names, nring)))

    def ring_mean(e):                                      # e (B', K) -> (R,) mean over goals in a ring and trials
        return torch.stack([e[:, hr == i].mean() if nring[i] else torch.tensor(float("nan")) for i in range(R)])

    print("\n## held-out error (mm) per ring over time: worst / typical")
    print(f"{'movements':>9} " + "".join(f"{n:>15}" for n in names) + f"{'all':>15}")
    table = []
    for t, r in enumerate(res["marks"]):
        w, ty = ring_mean(err[t, worst]), ring_mean(err[t, typ])
        table.append({"movements": r, "worst": w.tolist(), "typical": ty.tolist()})
        print(f"{r:>9} " + "".join(f"{mm(a) + ' / ' + mm(b):>15}" for a, b in zip(w, ty)) +
              f"{mm(float(err[t, worst].mean())) + ' / ' + mm(float(err[t, typ].mean())):>15}")
    out["rings"] = table
    e_end = err[-1]
    share = torch.stack([e_end[:, hr == i].sum(-1) for i in range(R)], -1) / e_end.sum(-1, keepdim=True)
    print("share of a trial's held-out error sum per ring (worst / typical): " +
          ", ".join(f"{n} {float(share[worst, i].mean()):.2f}/{float(share[typ, i].mean()):.2f}"
                    for i, n in enumerate(names)))
    # the worst goals of each worst trial: where they are
    print("each worst trial: mean mm, its 10 worst held-out goals (x, y) and their errors (mm)")
    for b in worst[: min(k, 6)].tolist():
        e = e_end[b]
        top = e.argsort(descending=True)[:10]
        pts = " ".join(f"({held[i, 0]:.2f},{held[i, 1]:+.2f}):{1000 * e[i]:.0f}" for i in top.tolist())
        print(f"  trial {b:>3} {mm(float(e.mean())):>7}  {pts}")
    frac_bad = lambda g: float((e_end[g] > 0.02).double().mean())
    print(f"held-out goals with error > 2 cm: worst {100 * frac_bad(worst):.1f} %, typical {100 * frac_bad(typ):.1f} %")

    units = res["units"].double()
    print("\n## LLM units per ring at the end (mean over trials): worst / typical; total")
    print("".join(f"{n:>13}" for n in names) + f"{'total':>13}")
    print("".join(f"{float(units[worst, i].mean()):>6.1f} / {float(units[typ, i].mean()):<4.1f}" for i in range(R)) +
          f"{float(units[worst].sum(-1).mean()):>6.1f} / {float(units[typ].sum(-1).mean()):<4.1f}")

    rec = res["rec"]
    ws = torch.stack(rec.ws)                               # (T, B)
    neff = rec.wsum ** 2 / rec.w2sum.clamp_min(1e-300)
    print("\n## weights: mass share per ring of the outcome x / effective samples (sum w)^2/sum w^2 per ring "
          "(worst | typical)")
    print("".join(f"{n:>22}" for n in names))
    mass = rec.wsum / rec.wsum.sum(-1, keepdim=True)
    print("".join(f"{float(mass[worst, i].mean()):>5.3f} {float(neff[worst, i].mean()):>5.0f} | "
                  f"{float(mass[typ, i].mean()):>5.3f} {float(neff[typ, i].mean()):>5.0f}" for i in range(R)))
    wmean = rec.wsum / rec.n.clamp_min(1)
    print("mean weight per sample per ring (worst | typical): " + ", ".join(
        f"{n} {float(wmean[worst, i].mean()):.3f}|{float(wmean[typ, i].mean()):.3f}" for i, n in enumerate(names)))
    cover = lambda g: float(rec.n[g].sum(-1).mean())
    print("samples per ring (share, worst | typical): " + ", ".join(
        f"{n} {float((rec.n[worst, i] / rec.n[worst].sum(-1)).mean()):.3f}|"
        f"{float((rec.n[typ, i] / rec.n[typ].sum(-1)).mean()):.3f}" for i, n in enumerate(names)) + f" (of {cover(typ):.0f})")
    T = ws.shape[0]
    for g, label in ((worst, "worst"), (typ, "typical")):
        w = ws[:, g].double()
        big = (w > 0.1 * w.amax(0, keepdim=True)).double().mean()
        halves = [float(w[: T // 10].mean()), float(w[T // 10: T // 2].mean()), float(w[T // 2:].mean())]
        ne = float((w.sum(0) ** 2 / (w * w).sum(0)).mean())
        print(f"  {label:>7}: mean w {float(w.mean()):.3f} (first 10 % / to half / second half "
              f"{halves[0]:.3f} / {halves[1]:.3f} / {halves[2]:.3f}), w > 0.1 max {100 * float(big):.1f} %, "
              f"effective samples {ne:.0f} of {T}")
    amp = torch.stack(rec.amp).double()                     # (S, B) along goal-directed samples
    S = amp.shape[0]
    ab0 = rec.ab0.double()
    print("\n## perturbation: ||E(x*)|| along the path (rad; first 10 % / last half of samples), ||A_0||_F, ||b_0||")
    for g, label in ((worst, "worst"), (typ, "typical")):
        a = amp[:, g]
        print(f"  {label:>7}: mean {float(a.nanmean()):.4f} ({float(a[: S // 10].nanmean()):.4f} / "
              f"{float(a[S // 2:].nanmean()):.4f}), ||A_0|| {float(ab0[g, :, :-1].flatten(1).norm(dim=-1).mean()):.4f}, "
              f"||b_0|| {float(ab0[g, :, -1].norm(dim=-1).mean()):.4f}")
    means = err[-1].mean(-1)
    lm = means.log()
    corr = lambda v: float(torch.corrcoef(torch.stack([v.double(), lm]))[0, 1])
    print(f"  correlation with log held-out mean over all trials: mean ||E|| {corr(amp.nanmean(0)):+.2f}, "
          f"||b_0|| {corr(ab0[:, :, -1].norm(dim=-1)):+.2f}, ||A_0|| {corr(ab0[:, :, :-1].flatten(1).norm(dim=-1)):+.2f}, "
          f"early error (100 mov.) {corr(err[res['marks'].index(100)].mean(-1).log()) if 100 in res['marks'] else 0:+.2f}")

    q, home = res["q"], res["home"]                        # (B, K, m)
    curl = q[..., 1:].sum(-1)                              # the total bend of joints 2..m (home: 2 pi / 3)
    neg = (q[..., 1:] < 0).double().mean(-1)
    dev = (q - home).norm(dim=-1)
    print("\n## posture g(x*) at held-out goals per ring: total curl sum_{i>1} q_i (rad; home 2.09), share of "
          "joints 2..m < 0, ||q - q_home|| (worst / typical)")
    for i, n in enumerate(names):
        if not nring[i]:
            continue
        sel = hr == i
        f = lambda v, g, sel=sel: float(v[g][:, sel].mean())
        print(f"  {n:>8}: curl {f(curl, worst):+.2f} / {f(curl, typ):+.2f}   neg {f(neg, worst):.2f} / "
              f"{f(neg, typ):.2f}   |q-home| {f(dev, worst):.2f} / {f(dev, typ):.2f}   q1 {f(q[..., 0], worst):+.2f} / "
              f"{f(q[..., 0], typ):+.2f}")
    # folding direction: a planar arm reaches a near goal by curling one way (curl > 0 as home) or the other
    near = hr <= 1
    if near.any():
        flip = lambda g: float((curl[g][:, near] < 0).double().mean())
        print(f"  near goals (< {RINGS[2]:.1f} m) reached with the arm curled the other way (curl < 0): "
              f"worst {100 * flip(worst):.1f} %, typical {100 * flip(typ):.1f} %")
        bad = e_end > 0.02
        print(f"  at held-out goals with error > 2 cm (all trials): mean curl {float(curl[bad].mean()):+.2f}, "
              f"q1 {float(q[..., 0][bad].mean()):+.2f}; at goals <= 2 cm in the same rings: curl "
              f"{float(curl[~bad & hr.expand_as(bad).le(1)].mean()):+.2f}")
    lm2 = err[-1].mean(-1).log()
    c2 = lambda v: float(torch.corrcoef(torch.stack([v.double(), lm2]))[0, 1])
    nr = hr <= 2                                            # goals closer than 0.4 m
    share_near = rec_n_near = res["samples_near"]
    print(f"  over all trials, correlation with log held-out mean: |q - q_home| at goals < {RINGS[3]:.1f} m "
          f"{c2(dev[:, nr].mean(-1)):+.2f}, curl there {c2(curl[:, nr].mean(-1)):+.2f}, share of samples with x < "
          f"{RINGS[2]:.1f} m {c2(share_near):+.2f}, units < {RINGS[2]:.1f} m {c2(units[:, :2].sum(-1)):+.2f}, "
          f"mean w there {c2(res['w_near']):+.2f}")
    del rec_n_near
    v = res["visits"]
    print("\n## goal-directed movements ended per training-goal ring (worst / typical): " + ", ".join(
        f"{n} {float(v[worst, i].mean()):.0f}/{float(v[typ, i].mean()):.0f}" for i, n in enumerate(names)
        if float(v[:, i].sum()) > 0))
    return out


def plot(results: list[dict], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 3.5), squeeze=False)
    for ax, res in zip(axes[0], results):
        means = 1000 * res["errors"][-1].mean(-1)
        top = max(100.0, float(means.max()) * 1.1)
        ax.hist(means.clamp(0.5, top).numpy(), bins=[0.5, *BINS_MM[1:-1], top], edgecolor="white")
        ax.set_xscale("log")
        ax.set_xlabel("held-out mean error per trial (mm)")
        ax.set_ylabel("trials")
        ax.set_title(f"{res['name']}: {means.numel()} trials x {res['marks'][-1]} mov.")
        for t in (5, 10, 20):
            ax.axvline(t, color="grey", lw=0.6, ls="--")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", nargs="+", default=["planar5", "planar20"])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--movements", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--goal-seed", type=int, default=1234)
    ap.add_argument("--goals", type=int, default=400)
    ap.add_argument("--worst", type=int, default=10, help="trials in the worst and in the typical group")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--plot", nargs="?", const="tail.png", help="histogram of per-trial held-out means (PNG)")
    ap.add_argument("--json", help="also write the summaries to this file")
    ap.add_argument("--set", nargs="+", metavar="KEY=VALUE", default=[],
                    help="also run each preset with these [babbling] values (e.g. explore_gain=1: the loop without "
                         "re-exploration, as before issue 24); as shipped and set on the same trials in this run")
    ap.add_argument("--kernel", default="eager", choices=["eager", "fused"],
                    help="the LLM kernel (default eager: the diagnosis tables observe learner.learn and the "
                         "perturbation's call, which the fused sample does not make; fused: the held-out tables only)")
    ap.add_argument("--stall-explore", nargs=2, type=float, metavar=("THR", "CAP"),
                    help="candidate fix, off by default: also run each preset with the perturbation of a movement "
                         "scaled by clamp(e_k / THR, 1, CAP), e_k the trial's own reaching-error EMA (0.7/0.3) at "
                         "its goal k; baseline and fix on the same trials in this run")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    results, summary = [], {}
    sets = parse_set(a.set)
    variants = [(None, None)] + ([(None, sets)] if sets else []) + \
        ([(tuple(a.stall_explore), None)] if a.stall_explore else [])
    for name in a.configs:
        for st, over in variants:
            res = run(name, a.trials, a.movements, a.seed, a.goal_seed, a.goals, st, over, a.kernel)
            if st is not None:
                res["name"] = f"{name} stall-explore {st[0]:g} {st[1]:g}"
            if over:
                res["name"] = f"{name} " + " ".join(f"{k}={v}" for k, v in over.items())
            summary[res["name"]] = {"histogram": histogram(res),
                                    **(diagnose(res, a.worst) if res["rec"] is not None else {})}
            results.append(res)
            del res["rec"]                                 # the per-sample records: not kept past the tables
    if len(variants) > 1:
        print("\n# as shipped against the variants (same trials): mean / median / q90 / worst (mm), > 5 mm / 1 cm / 2 cm")
        for name, s in summary.items():
            h = s["histogram"]
            print(f"{name:>32}: {mm(h['mean'])} / {mm(h['median'])} / {mm(h['q90'])} / {mm(h['worst'])}   "
                  f"{h['over'][5]} / {h['over'][10]} / {h['over'][20]}")
    if a.plot:
        plot(results, a.plot)
    if a.json:
        Path(a.json).write_text(json.dumps({"args": vars(a), "results": summary}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
