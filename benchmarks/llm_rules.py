#!/usr/bin/env python
"""Candidate LLM learning rules between "local" and "gradient" (issue 11, part 3), and their measurements.

Every candidate is `RuleLLM`, a `LocallyLinearMap` whose `update` moves unit k's parameters
theta_k = (o_k, W_k) by one step with a per-unit rate on a per-unit mixture of the two shipped losses

    E_L = w sum_k a_k ||q - g_k(x)||^2   (rule "local", [Ritter 1991])
    E_G = w ||q - g(x)||^2               (rule "gradient", the thesis's E_w^Q, Sec. 6.2.3)

    theta_k -= rate_k * [(1 - beta_k) dE_L/dtheta_k + beta_k dE_G/dtheta_k], i.e.
    e_k = q - [(1 - beta_k) g_k(x) + beta_k g(x)],  o_k += 2 rate_k w a_k e_k,  W_k += 2 rate_k w a_k e_k z_k^T

With one beta for all units this is exactly the gradient of (1 - beta) E_L + beta E_G (times rate); with
per-unit beta_k and rate_k it is that mixture's gradient with a per-unit (block-diagonal) preconditioner.
As every beta_k -> 1 it is SGD on E_G = E_w^Q with per-unit rates. All state is per trial ((B, K) buffers),
all ops are elementwise or reductions over the innermost unit axis: trial b's bits do not depend on B.

SHIPPED: LocallyLinearMap(rule="blend"), the run default since issue 11 closed, is the winner below without
the a_k/a_max boost at eta <= 0.1 (--beta unit:50 --rate sched:0.1:20:1000 here): the boost cost the BHA preset
0.44 -> 0.84 cm after 45000 samples; see README.md's rules table for blend's numbers.

WINNER (`--rule annealed`; = --beta unit:50 --rate sched:0.1:20:1000 --amax amax:1000). With c_k the
responsibility unit k has accumulated, c_k = sum_t a_k(x_t) (in samples; 0 for a new unit), a_max = max_j a_j(x):

    beta_k = c_k / (c_k + 50)                                   local -> gradient as the unit gains experience
    r_k    = a_k / (a_max + (1 - a_max) c_k / (c_k + 1000))     a_k / a_max for a new unit -> a_k
    rate_k = eta * max(1 / (1 + c_k / 20), min(1, 0.1 / eta) / sqrt(1 + c_k / 1000))
    e_k    = q - [(1 - beta_k) g_k(x) + beta_k g(x)]
    o_k   += 2 rate_k w r_k e_k,   W_k += 2 rate_k w r_k e_k z_k^T,   then c_k += a_k

It is theta_k -= rate_k (r_k / a_k) [(1 - beta_k) dE_L/dtheta_k + beta_k dE_G/dtheta_k]: a step of the mixture
loss above with unit k's rate rate_k r_k / a_k (>= rate_k: a sample's most responsible unit learns at the full
rate while the unit is young); for an experienced unit (c_k >> 1000) it is SGD on E_w^Q with rate
min(eta, 0.1) / sqrt(1 + c_k / 1000). The rate starts at eta and settles to min(eta, 0.1) within ~20
samples of the unit, then decays slowly (precision); units born late (bootstrapping regions) start fresh.
(For eta <= 0.1 the transient never binds: rate_k = eta / sqrt(1 + c_k / 1000).) c_k counts every sample's
responsibility whatever its weight w; a new unit (inserted by `grow`) starts at c_k = 0.

Options (spec strings, see `RuleLLM.__init__`):
  beta  = "0" (local) | "1" (gradient) | "unit:C" (beta_k = c_k / (c_k + C)) | "unitlin:C" (min(1, c_k / C))
          | "time:T" (one beta = min(1, t / T), t in samples)
  rate  = "+"-joined factors on 2 eta w a_k: "const" | "unit:C:floor" (max(floor, 1 / (1 + c_k / C)))
          | "cap:E:C" (max(min(1, E/eta), 1 / (1 + c_k / C))) | "sched:E:C1:C2" (max(1 / (1 + c_k/C1),
          min(1, E/eta) / sqrt(1 + c_k/C2)); C2 = 0: no decay) | "hsched:E:C1:C2" (as sched with the
          transient 1 / (1 + eta c_k / C1)) | "clip:G" (2 rate w a_k (1 + ||z_k||^2) <= G: unit k's own
          residual shrinks by at most G per step)
  norm  = divide unit k's step by 1 + ||z_k||^2 (NLMS on the local model's input (1, z_k))
  amax  = responsibilities relative to the most responsible unit, a_k / a_max; "amax:C" fades that to a_k
          as c_k / (c_k + C) -> 1

CLI (one measurement per call; prints a table):

    python benchmarks/llm_rules.py speed --rule annealed --dofs 5 --rates 0.1 0.5 --trials 100 --movements 100
    python benchmarks/llm_rules.py speed --rule annealed --dofs 50 --rates 0.1 --trials 100 --movements 500
    python benchmarks/llm_rules.py precision --rule annealed --preset planar20 --trials 8 --movements 3000 6000 10000
    python benchmarks/llm_rules.py precision --rule annealed --preset ur5 --trials 10 --movements 1000 3000
    python benchmarks/llm_rules.py speed --beta local ...      # the shipped rules: --beta local | gradient

Measured (2 shared cores, one thread, seed 0; S in movements, D^X medians; see the issue-11 report for all
variants): annealed: m = 5, 100 trials: eta 0.1 D^X@100 0.0211 m (target <= 0.04), eta 0.5 S50 30 (<= 34);
m = 50, eta 0.1, 100 trials: S50 46 (<= 128), S90 152 (<= 364); planar 20 DOF, 8 trials: 2.00 / 1.49 /
1.33 mm after 3000 / 6000 / 10^4 movements (<= 1.5 mm; but q75 8.7 mm: 2 of 8 trials stay at 5-50 mm);
the first 4 of those trials to 3 10^4: median 0.84 / 0.91 / 0.72 mm at 10^4 / 2 10^4 / 3 10^4 (the two good
trials at ~0.71 mm, the two bad at 8.9 and 32.9 mm, still falling);
UR5, 10 trials: 0.143 cm after 3000 (<= 0.2 cm). Shipped rules, same harness: local 6.28 mm (planar 20,
3000), gradient 4.29 mm (planar 20, 3000) and 0.160 cm (UR5, 3000).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import Timer, at, planar_plant, run_curve, speeds  # noqa: E402

from gbtorch import config as C  # noqa: E402
from gbtorch.babbling.goals import planar_grid_goals  # noqa: E402
from gbtorch.babbling.online import OnlineGoalBabbling, OnlineParams, make_loop  # noqa: E402
from gbtorch.babbling.perturbation import planar_sigma  # noqa: E402
from gbtorch.evaluate import measures  # noqa: E402
from gbtorch.learners.llm import LocallyLinearMap  # noqa: E402


def _parse(spec: str):
    parts = str(spec).split(":")
    return parts[0], [float(p) for p in parts[1:]]


class RuleLLM(LocallyLinearMap):
    """LLM whose update is the per-unit mixture step of the module doc: unit k moves by
    -rate_k (r_k / a_k) [(1 - beta_k) dE_L/dtheta_k + beta_k dE_G/dtheta_k], E_L = w sum_k a_k ||q - g_k(x)||^2,
    E_G = w ||q - g(x)||^2 (= E_w^Q); beta_k, rate_k, r_k from the option specs (ANNEALED: the winner)."""

    def __init__(self, *args, beta: str = "0", rate: str = "const", norm: bool = False, amax=False, **kw):
        kw.pop("rule", None)
        super().__init__(*args, rule="local", **kw)
        self.beta_spec, self.norm, self.amax = _parse(beta), bool(norm), bool(amax)
        self.amax_c = float(amax.split(":")[1]) if isinstance(amax, str) and ":" in amax else None
        self.rate_specs = [_parse(r) for r in str(rate).split("+")]
        self.register_buffer("resp", torch.zeros(self.trials, self.capacity, dtype=self.o.dtype))
        self.register_buffer("steps", torch.zeros((), dtype=torch.long))

    def _grow_capacity(self, need: int) -> None:
        super()._grow_capacity(need)
        pad = self.capacity - self.resp.shape[1]
        self.resp = torch.cat((self.resp, self.resp.new_zeros(self.trials, pad)), 1)

    def _beta(self):
        kind, p = self.beta_spec
        if kind in ("0", "1"):
            return float(kind)
        if kind == "unit":
            return (self.resp / (self.resp + p[0])).unsqueeze(1)              # (B, 1, K)
        if kind == "unitlin":
            return (self.resp / p[0]).clamp(max=1.0).unsqueeze(1)
        if kind == "time":
            return min(1.0, float(self.steps) / p[0])
        raise ValueError(f"beta spec {kind!r}")

    def _scale(self, sa, z0):
        """Per-unit step factors sa_k = 2 rate_k w a_k (B, K) after the rate options."""
        for kind, p in self.rate_specs:
            if kind == "const":
                continue
            if kind == "unit":
                sa = sa * (1.0 / (1.0 + self.resp / p[0])).clamp(min=p[1])
            elif kind == "cap":        # rate_k = max(min(eta, p0), eta / (1 + c_k / p1)): experienced units at most p0
                f = 1.0 / (1.0 + self.resp / p[1])
                sa = torch.maximum(sa * f, sa * torch.clamp(p[0] / self._eta, max=1.0))
            elif kind == "sched":      # rate_k = max(eta / (1 + c_k/p1), min(eta, p0) / sqrt(1 + c_k/p2)); p2 = 0: no decay
                late = torch.clamp(p[0] / self._eta, max=1.0)
                if len(p) > 2 and p[2] > 0:
                    late = late * torch.rsqrt(1.0 + self.resp / p[2])
                sa = sa * torch.maximum(1.0 / (1.0 + self.resp / p[1]), late)
            elif kind == "hsched":     # rate_k = max(1 / (1/eta + c_k/p1), min(eta, p0) / sqrt(1 + c_k/p2)); p2 = 0: no decay
                late = torch.clamp(p[0] / self._eta, max=1.0)
                if len(p) > 2 and p[2] > 0:
                    late = late * torch.rsqrt(1.0 + self.resp / p[2])
                sa = sa * torch.maximum(1.0 / (1.0 + self._eta * self.resp / p[1]), late)
            elif kind == "clip":       # unit k's own residual shrinks by at most the fraction p[0] per step
                sa = torch.minimum(sa, p[0] / (1.0 + (z0 * z0).sum(-1)))
            else:
                raise ValueError(f"rate spec {kind!r}")
        return sa

    @torch.no_grad()
    def update(self, x, q, w, lr) -> None:
        seen = getattr(self, "_seen", None)
        z, a = seen[1:] if seen is not None and seen[0] is x else self._activations(x.unsqueeze(1))
        self._seen = None
        z0, a0 = z[:, 0], a[:, 0]                                            # (B, K, n), (B, K)
        rate = lr.reshape(-1, 1) if torch.is_tensor(lr) else lr
        gk = self.o + sum(self.W[:, :, i] * z0[:, None, :, i] for i in range(self.in_dim))   # g_k (B, m, K)
        beta = self._beta()
        if isinstance(beta, float) and beta == 0.0:
            pred = gk
        else:
            g = (a0.unsqueeze(1) * gk).sum(-1, keepdim=True)                  # (B, m, 1)
            pred = gk + beta * (g - gk) if not (isinstance(beta, float) and beta == 1.0) else g
        e = q.unsqueeze(-1) - pred                                           # (B, m, K) or (B, m, 1)
        if self.amax:              # a_k / a_max (amax:C: fading to a_k as c_k / (c_k + C) -> 1)
            amx = a0.amax(-1, keepdim=True)
            ar = a0 / (amx if self.amax_c is None else amx + (1 - amx) * (self.resp / (self.resp + self.amax_c)))
        else:
            ar = a0
        sa = (2 * rate * w.unsqueeze(-1)) * ar                               # (B, K)
        self._eta = rate if torch.is_tensor(rate) else torch.tensor(float(rate))
        sa = self._scale(sa, z0)
        if self.norm:
            sa = sa / (1.0 + (z0 * z0).sum(-1))
        step = sa.unsqueeze(1) * e                                           # (B, m, K)
        self.o.add_(step)
        for i in range(self.in_dim):
            self.W[:, :, i].addcmul_(step, z0[:, None, :, i])
        self.resp.add_(a0)
        self.steps += 1


ANNEALED = dict(beta="unit:50", rate="sched:0.1:20:1000", amax="amax:1000")


def make_learner(args, trials, n, m, home, x_home, dtype=torch.float32):
    if args.rule == "annealed":  # the winner, now in the library (LocallyLinearMap rule="annealed")
        return LocallyLinearMap(trials, n, m, home, x_home, radius=0.1, rule="annealed", dtype=dtype)
    if args.beta in ("local", "gradient"):
        return LocallyLinearMap(trials, n, m, home, x_home, radius=0.1, rule=args.beta, dtype=dtype)
    return RuleLLM(trials, n, m, home, x_home, radius=0.1, beta=args.beta, rate=args.rate, norm=args.norm,
                   amax=args.amax, dtype=dtype)


def planar_loop(args, m, trials, lr, seed=0):
    """benchmarks/common.planar_loop (ch. 6 setup) with the candidate learner."""
    plant = planar_plant(m, "planar")
    s = planar_sigma(m)
    llm = make_learner(args, trials, 2, m, plant.home, plant.home_outcome())
    return OnlineGoalBabbling(plant, llm, planar_grid_goals(), OnlineParams(sigma=s, sigma_delta=0.1 * s, lr=lr),
                              seed=seed)


def describe(args) -> str:
    if args.rule == "annealed":
        return "rule=annealed (" + " ".join(f"{k}={v}" for k, v in ANNEALED.items()) + ")"
    return f"beta={args.beta} rate={args.rate} norm={args.norm} amax={args.amax}"


def speed(args):
    print(f"# speed: {args.trials} trials, {describe(args)}; "
          f"planar arm, ch. 6 setup (benchmarks/bootstrap.py machinery); D^X medians in m")
    head = f"{'m':>3} {'eta':>5} {'D0':>6} {'S50':>5} {'S90':>5} {'D@100':>7} {'D@200':>7} {'last':>13} {'s':>5}"
    print(head)
    for m in args.dofs:
        for lr in args.rates:
            loop = planar_loop(args, m, args.trials, lr, args.seed)
            with Timer() as tm:
                marks, curve = run_curve(loop, args.movements[0])
            s50, s90 = speeds(marks, curve)
            print(f"{m:>3} {lr:>5} {float(curve[0].median()):6.3f} {str(s50):>5} {str(s90):>5} "
                  f"{at(marks, curve, 100):7.4f} {at(marks, curve, 200):7.4f} "
                  f"{float(curve[-1].median()):.4f}@{marks[-1]:<5} {tm.seconds:5.0f}", flush=True)


def precision(args):
    cfg = C.load_preset(ROOT / "robots" / f"{args.preset}.toml")
    plant = C.build_plant(cfg["plant"])
    goals = C.build_goals(cfg["goals"], plant.outcome_dim, C.coords_of(plant), plant=plant)
    params = C.build_params(cfg.get("babbling", {}))
    if args.lr is not None:
        params.lr = args.lr
    learner = make_learner(args, args.trials, plant.outcome_dim, plant.action_dim, plant.home, plant.home_outcome())
    loop = make_loop(plant, learner, goals, params, seed=args.seed)
    print(f"# precision: {args.preset}, {args.trials} trials, eta={params.lr}, {describe(args)}; D^X in mm")
    print(f"{'movements':>9} {'median':>8} {'q25':>8} {'q75':>8} {'max':>8} {'units':>5} {'s':>6}")
    t0 = time.perf_counter()
    for r in sorted(args.movements):
        loop.run_movements(r - loop.movements)
        dx = measures(plant, learner, goals)["dx"] * 1000
        print(f"{r:>9} {float(dx.median()):8.3f} {float(dx.quantile(0.25)):8.3f} {float(dx.quantile(0.75)):8.3f} "
              f"{float(dx.max()):8.3f} {int(learner.count.max()):>5} {time.perf_counter() - t0:6.0f}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["speed", "precision"])
    ap.add_argument("--rule", choices=["annealed"], help="the winning rule (overrides --beta/--rate/--amax)")
    ap.add_argument("--beta", default="0", help="'local', 'gradient' (the shipped rules) or a beta spec")
    ap.add_argument("--rate", default="const")
    ap.add_argument("--norm", action="store_true")
    ap.add_argument("--amax", nargs="?", const=True, default=False,
                    help="responsibility relative to the most responsible unit; 'amax:C' fades it with experience")
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--dofs", type=int, nargs="+", default=[5])
    ap.add_argument("--rates", type=float, nargs="+", default=[0.1, 0.5])
    ap.add_argument("--movements", type=int, nargs="+", default=[200])
    ap.add_argument("--preset", default="planar20")
    ap.add_argument("--lr", type=float, default=None, help="precision: override the preset's eta")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    (speed if args.what == "speed" else precision)(args)


if __name__ == "__main__":
    main()
