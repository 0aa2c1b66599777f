#!/usr/bin/env python
"""Thesis ch. 7 on the BHA torus model: modified online goal babbling (Alg. 3), feedback, non-stationary change.

    python benchmarks/bha.py                       # 3 trials x 90000 samples, all scenarios (9-18 min, 1 thread)
    python benchmarks/bha.py --samples 18000       # quicker (change from samples/2)
    python benchmarks/bha.py --check-goals         # only: is every goal reachable inside the hulls?
    python benchmarks/bha.py --scenarios stationary --trials 10 --radius 0.05 --save-model m.pt   # no non-stationary
    python benchmarks/bha.py --load-model m.pt     # the final stationary tables of a saved model, no training

Scenarios share work by trial batching (one loop, one learner with all trials stacked on B):
- phase 1 (samples 0 .. switch): the stationary BHA (3 trials) and the growing BHA (3 trials, size 0.5).
- phase 2 (switch .. end): the stationary trials are copied twice more; the copies continue on a BHA with
  shrinking ranges and on one with drifting sensors (both wrappers are the identity before `switch`, so the
  copies are exactly the trials one would get by running those plants from sample 0); growth goes on.
  "Learning off" = the learner frozen at `switch`, evaluated on the same changing plant.
Trial b of every scenario uses random stream id b (seed, id), so the scenarios share their exploration noise.
Reports D^X in cm every `every` samples (mean and median over goals, averaged over trials), the angular /
radial split (Sec. 7.3.1), feedforward vs feedback (Sec. 7.3.2) with the failure correlation (7.4), and the
three non-stationary experiments (Sec. 7.4.2-7.4.3; growth errors as D^X / gamma). The noise-floor table runs
the thesis's and the anti-windup feedback controller (gbtorch.feedback) for 1, 2 and 4 times the thesis's 75
steps, without and with settling noise calibrated to D^rep = 4.7 mm, and reports the noiseless error growth.
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gbtorch.babbling.goals import bha_goal_grid  # noqa: E402
from gbtorch.babbling.online import OnlineParams, make_loop  # noqa: E402
from gbtorch.evaluate import angular_radial_errors  # noqa: E402
from gbtorch.feedback import CONTROLLERS, calibrate_noise, error_growth, failure_correlation, feedback_reach, feedforward_reach  # noqa: E402
from gbtorch.learners.internal import InternalCoordinates, psi  # noqa: E402
from gbtorch.learners.llm import LocallyLinearMap  # noqa: E402
from gbtorch.plants.bha import BionicHandlingAssistant  # noqa: E402
from gbtorch.plants.wrappers import Growth, SensorDrift, ShrinkingRanges  # noqa: E402


class TrialGroups(nn.Module):
    """A plant made of sub-plants, each owning a consecutive slice of the trial batch (benchmark batching).

    Every call splits the leading trial dimension; `home` and `home_outcome()` are per trial (B, m), (B, n).
    """

    def __init__(self, plants, sizes):
        super().__init__()
        self.plants = nn.ModuleList(plants)
        self.sizes = [int(s) for s in sizes]
        self.action_dim, self.outcome_dim = plants[0].action_dim, plants[0].outcome_dim

    def _split(self, t):
        return torch.split(t, self.sizes, dim=0)

    @property
    def home(self):
        return torch.cat([p.home.expand(s, self.action_dim) for p, s in zip(self.plants, self.sizes)])

    def home_outcome(self):
        with torch.no_grad():
            return torch.cat([p(p.home.expand(s, self.action_dim)) for p, s in zip(self.plants, self.sizes)])

    def forward(self, q):
        return torch.cat([p(x) for p, x in zip(self.plants, self._split(q))])

    def execute(self, q):
        return torch.cat([p.execute(x) for p, x in zip(self.plants, self._split(q))])

    def step(self, q):
        out = [p.step(x) for p, x in zip(self.plants, self._split(q))]
        return torch.cat([o[0] for o in out]), torch.cat([o[1] for o in out])


def _per_trial(key, value, trials):
    """Whether an LLM state entry holds one slice per trial (home and x_home are shared)."""
    return value.dim() > 0 and value.shape[0] == trials and key not in ("home", "x_home")


def _cat_trials(learners):
    """One LLM holding the trials of several (same capacity): state tensors concatenated along the trial dim."""
    first = learners[0]
    total = sum(l.trials for l in learners)
    out = LocallyLinearMap(total, first.in_dim, first.out_dim, first.home, first.x_home, radius=first.radius,
                           capacity=first.capacity, rule=first.rule, dtype=first.home.dtype)
    states = [l.state_dict() for l in learners]
    merged = {}
    for k, v in states[0].items():
        merged[k] = torch.cat([st[k] for st in states]) if _per_trial(k, v, first.trials) else v
    out.load_state_dict(merged)
    return out


def psi_llm(groups, dtype, rule="local", radius=0.1):
    """LLM in internal coordinates for trial groups [(trials, home (m,), x_home (n,))]: the groups may start
    from different homes (the growing BHA starts at half size)."""
    parts = [LocallyLinearMap(n, 3, 9, h, psi(xh), radius=radius, rule=rule, dtype=dtype) for n, h, xh in groups]
    return InternalCoordinates(_cat_trials(parts))


def select_trials(model, idx, dtype):
    """A new psi-LLM holding copies of trials `idx` of `model`."""
    inner = model.inner
    out = LocallyLinearMap(len(idx), 3, 9, inner.home, inner.x_home, radius=inner.radius, capacity=inner.capacity,
                           rule=inner.rule, dtype=dtype)
    state = {k: (v[idx].clone() if _per_trial(k, v, inner.trials) else v) for k, v in inner.state_dict().items()}
    out.load_state_dict(state)
    return InternalCoordinates(out)


def save_model(path, model, args):
    """The stationary trials' psi-LLM and the run's arguments, to evaluate feedback again without retraining."""
    inner = model.inner
    torch.save({"state": inner.state_dict(), "radius": inner.radius, "rule": inner.rule, "trials": inner.trials,
                "args": vars(args)}, path)


def load_model(path, dtype):
    """The psi-LLM written by save_model, and the arguments of the run that trained it."""
    d = torch.load(path, map_location="cpu", weights_only=False)
    st = d["state"]
    out = LocallyLinearMap(d["trials"], 3, 9, st["home"], st["x_home"], radius=d["radius"],
                           capacity=st["prototypes"].shape[1], rule=d["rule"], dtype=dtype)
    out.load_state_dict({k: v.to(dtype) if v.is_floating_point() else v for k, v in st.items()})
    return InternalCoordinates(out), d["args"]


def select_state(state, idx):
    out = {}
    for k, v in state.items():
        if k == "perturbation":
            out[k] = {"ab": v["ab"][idx].clone()}
        elif torch.is_tensor(v):
            out[k] = v[idx].clone()
        else:
            out[k] = v
    return out


def set_clock(plant, t):
    """Every clock of a wrapper chain at t: the wrappers' (PlantWrapper.set_clock) and the BHA's own."""
    plant.set_clock(t)
    plant.unwrapped.samples.fill_(int(t))


@torch.no_grad()
def errors_g(plant, model, G):
    """Feedforward on per-trial goals G (B, K, 3): commands, executed, outcomes, errors (B, K)."""
    qc, q, x = feedforward_reach(plant, model, G)
    return qc, q, x, (x - G).norm(dim=-1)


def cm(v):
    return 100.0 * float(v)


def check_goals(goals, dtype=torch.float64, iters=600):
    """Projected gradient descent in the hulls from several postures: the best residual per goal."""
    plant = BionicHandlingAssistant(dtype=dtype)
    gen = torch.Generator().manual_seed(0)
    starts = torch.cat([plant.home[None], plant.sample_actions(7, gen)])            # (S, 9)
    K, S = goals.shape[0], starts.shape[0]
    q = starts[:, None].expand(S, K, 9).clone().requires_grad_(True)
    opt = torch.optim.Adam([q], lr=2e-3)
    for _ in range(iters):
        opt.zero_grad()
        loss = ((plant(q) - goals) ** 2).sum()
        loss.backward()
        opt.step()
        with torch.no_grad():
            q.copy_(plant.execute(q))
    with torch.no_grad():
        res = (plant(plant.execute(q)) - goals).norm(dim=-1).min(0).values
    return res


def feedback_sweep(plant, model, G, a):
    """Feedforward and feedback for 1, 2 and 4 times the thesis' duration with each controller, on the noiseless
    plant and under the noise-floor protocol: settling noise calibrated so that D^rep (Sec. 7.1.2, 20 random
    postures x 20 repeats) equals a.noise_floor (the real robot's 4.7 mm). Per row: D^X, the failure correlation
    (7.4) per trial, and the noiseless error growth over feedback (final and peak minus feedforward, per goal)."""
    sigma, d_rep = calibrate_noise(plant, a.noise_floor, seed=a.seed)
    out = {"sigma": sigma, "d_rep": d_rep, "rows": []}
    for noise in (0.0, sigma):
        for ctl in ["feedforward"] + a.controllers:
            for k in ((0,) if ctl == "feedforward" else (1, 2, 4)):
                steps = k * a.feedback_steps
                qc, q, x, clean = feedback_reach(plant, model, G, alpha=a.alpha, steps=steps, noise=noise, seed=a.seed,
                                                 controller="thesis" if ctl == "feedforward" else ctl, trace=True)
                e = (x - G).norm(dim=-1)
                grow = error_growth(plant, G, q, clean)
                out["rows"].append({"noise": noise, "controller": ctl, "steps": steps, "mean": cm(e.mean()),
                                    "median": cm(e.median(-1).values.mean()), "max": cm(e.max()),
                                    "trial_mean": [cm(v) for v in e.mean(-1)],
                                    "C": failure_correlation(G, x, qc, q).tolist(),
                                    "growth_max": cm(grow["final"].max()), "peak_max": cm(grow["peak"].max()),
                                    "trial_growth_max": [cm(v) for v in grow["final"].amax(-1)],
                                    "grown_1mm": int((grow["final"] > 1e-3).sum()),
                                    "exec_fail_mm": 1000 * float((qc - q).norm(dim=-1).mean())})
    return out


def print_sweep(fs):
    print(f"\nStationary: feedforward and feedback under settling noise (sigma {1000 * fs['sigma']:.3f} mm per actuator "
          f"gives D^rep {1000 * fs['d_rep']:.2f} mm; thesis' robot 4.7 mm). D^X [cm] over trials x goals, failure "
          "correlation C (7.4) per trial, noiseless error growth over feedback [cm] (max over goals of final - "
          "feedforward error, and of the peak over the steps), goals grown by > 1 mm at the end:")
    print("| settling noise | control | steps | mean | median | max | C mean | C per trial | max growth | max peak growth "
          "| grown > 1 mm | mean ||q*-q|| [mm] |\n|---|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|")
    for r in fs["rows"]:
        C = torch.tensor(r["C"])
        print(f"| {1000 * r['noise']:.2f} mm | {r['controller']} | {r['steps']} | {r['mean']:.2f} | {r['median']:.2f} | "
              f"{r['max']:.2f} | {float(C.mean()):.3f} | " + " ".join(f"{c:.2f}" for c in r["C"])
              + f" | {r['growth_max']:.3f} | {r['peak_max']:.3f} | {r['grown_1mm']} | {r['exec_fail_mm']:.2f} |")


def print_curve(results):
    print("\nStationary, feedforward D^X [cm] (mean over trials of per-trial mean / median), angular (central layer) / radial:")
    print("| samples | mean | median | angular | radial |\n|---:|---:|---:|---:|---:|")
    for row in results["curve"]:
        r = row["stationary/on"]
        print(f"| {row['t']} | {r['mean']:.2f} | {r['median']:.2f} | {r['angular']:.2f} | {r['radial']:.2f} |")


def evaluate_saved(a, dtype):
    """--load-model: the final stationary tables of a saved model (no training)."""
    model, trained = load_model(a.load_model, dtype)
    a.seed, a.samples = trained["seed"], trained["samples"]
    plant = BionicHandlingAssistant(dtype=dtype)
    goals = bha_goal_grid(dtype=dtype)
    G = goals.expand(model.trials, *goals.shape)
    _, _, _, e = errors_g(plant, model, G)
    print(f"BHA torus model, saved model {a.load_model}: {model.trials} trials x {a.samples} samples, radius "
          f"{model.inner.radius}, rule {model.inner.rule}, seed {a.seed}, {a.dtype}")
    print("per trial: feedforward mean [cm] " + " ".join(f"{cm(v):.2f}" for v in e.mean(-1)) + f" (mean {cm(e.mean()):.2f}); "
          f"units " + " ".join(str(int(c)) for c in model.inner.count))
    results = {"args": vars(a), "trained": trained, "ff_mean": [cm(v) for v in e.mean(-1)],
               "units_per_trial": model.inner.count.tolist(),
               "feedback_sweep": feedback_sweep(plant, model, G, a)}
    print_sweep(results["feedback_sweep"])
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--samples", type=int, default=90000)
    ap.add_argument("--every", type=int, default=None, help="evaluate every N samples (default samples/10)")
    ap.add_argument("--switch", type=int, default=None, help="non-stationary change begins (default samples/2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    ap.add_argument("--alpha", type=float, default=0.02, help="feedback gain (Sec. 7.3.2)")
    ap.add_argument("--feedback-steps", type=int, default=75, help="15 s at 5 Hz")
    ap.add_argument("--noise-floor", type=float, default=0.0047,
                    help="D^rep [m] the settling noise is calibrated to (real BHA, Sec. 7.1.2: 0.0047)")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS),
                    help=f"feedback controllers in the noise-floor table, comma-separated (default {','.join(CONTROLLERS)})")
    ap.add_argument("--radius", type=float, default=0.1, help="LLM radius d in psi coordinates (Table 7.2: 0.1)")
    ap.add_argument("--scenarios", default="all", choices=["all", "stationary"],
                    help="stationary: only the stationary BHA (no growth, shrinking ranges, drift); same stationary numbers")
    ap.add_argument("--save-model", metavar="FILE", help="write the stationary trials' final model here")
    ap.add_argument("--load-model", metavar="FILE", help="no training: the final stationary tables of a saved model")
    ap.add_argument("--check-goals", action="store_true")
    ap.add_argument("--json", help="write all numbers here")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rule", default="local", choices=["local", "gradient", "annealed", "blend"], help="LLM rule")
    a = ap.parse_args(argv)
    a.controllers = [c.strip() for c in a.controllers.split(",") if c.strip()]
    bad = [c for c in a.controllers if c not in CONTROLLERS]
    if bad or not a.controllers:
        ap.error(f"--controllers {','.join(bad) or '(none)'}: use some of {','.join(CONTROLLERS)}")
    if a.radius <= 0:
        ap.error(f"--radius {a.radius}: the LLM radius must be > 0")
    torch.set_num_threads(a.threads)
    dtype = getattr(torch, a.dtype)
    if a.load_model:
        return evaluate_saved(a, dtype)
    goals = bha_goal_grid(dtype=dtype)
    if a.check_goals:
        res = check_goals(goals.double())
        print(f"goal reachability (projected gradient descent in the hulls, 8 starts): max residual "
              f"{1000 * float(res.max()):.3f} mm, mean {1000 * float(res.mean()):.4f} mm over {goals.shape[0]} goals")
        return 0
    T, B = a.samples, a.trials
    every = a.every or T // 10
    switch = a.switch if a.switch is not None else T // 2
    nonstationary = a.scenarios == "all"
    central = (goals.norm(dim=-1) - 0.61).abs() < 1e-6
    params = OnlineParams.bha()
    ids = list(range(B))
    results = {"args": vars(a), "curve": [], "timing": {}}

    # ---- phase 1: stationary + growth -------------------------------------------------------------
    stat = BionicHandlingAssistant(dtype=dtype)
    grow = Growth(BionicHandlingAssistant(dtype=dtype), start=switch, end=T)
    phase1 = [stat, grow] if nonstationary else [stat]
    plant1 = TrialGroups(phase1, [B] * len(phase1))
    model = psi_llm([(B, p.home, p.home_outcome()) for p in phase1], dtype, a.rule, a.radius)
    loop = make_loop(plant1, model, goals, params, seed=a.seed, trials=ids * len(phase1))
    groups1 = {"stationary": slice(0, B), "growth": slice(B, 2 * B)} if nonstationary else {"stationary": slice(0, B)}
    frozen, plant, groups = None, plant1, groups1
    sizes = {"growth": lambda: grow.size}

    def goals_now(groups_):
        """Per-trial goals (B, K, 3): the growing BHA's workspace scales with it, X*(t) = gamma(t) X*."""
        G = goals.expand(sum(s.stop - s.start for s in groups_.values()), *goals.shape).clone()
        if "growth" in groups_:
            G[groups_["growth"]] *= grow.size
        return G

    def run(n, chunk=500):
        """n samples, the growth trials' goals refreshed every `chunk` samples (gamma moves < 0.6 % per chunk)."""
        end = loop.t + n
        while loop.t < end:
            if nonstationary:
                loop.set_goals(goals_now(groups))
            loop.run_samples(min(chunk, end - loop.t))

    def evaluate():
        row = {"t": loop.t}
        for name, sl in groups.items():
            for tag, mdl in (("on", model), ("off", frozen)):
                if mdl is None or (tag == "off" and name == "stationary"):
                    continue
                G = goals_now(groups)
                _, _, x, e = errors_g(plant, mdl, G)
                e, x = e[sl], x[sl]
                if name == "growth":
                    e = e / sizes["growth"]()
                r = {"mean": cm(e.mean()), "median": cm(e.median(-1).values.mean()),
                     "over10": float((e > 0.10).to(torch.float64).mean()), "max": cm(e.max())}
                if name == "stationary":
                    ang, rad = angular_radial_errors(goals, x, central)
                    r["angular"], r["radial"] = cm(ang.mean()), cm(rad.mean())
                row[f"{name}/{tag}"] = r
        results["curve"].append(row)
        msg = f"t={loop.t:6d}"
        for k, r in row.items():
            if k != "t":
                msg += f"  {k} {r['mean']:.2f}/{r['median']:.2f}"
        print(msg + " cm (mean/median)", flush=True)

    evaluate()
    t0 = time.time()
    end1 = switch if nonstationary else T
    while loop.t < end1:
        run(min(every - loop.t % every, end1 - loop.t))
        if loop.t % every == 0 or loop.t == T:
            evaluate()
    t1 = time.time()
    results["timing"]["phase1_us_per_sample"] = 1e6 * (t1 - t0) / max(end1, 1)
    t3 = t1

    # ---- phase 2: + shrinking ranges, + sensor drift (copies of the stationary trials) -----------------
    if nonstationary:
        shrink = ShrinkingRanges(BionicHandlingAssistant(dtype=dtype), start=switch, end=T)
        drift = SensorDrift(BionicHandlingAssistant(dtype=dtype), start=switch, end=T, seed=a.seed, trials=B)
        for p in (shrink, drift):
            set_clock(p, loop.t)
        idx = list(range(B)) * 3 + list(range(B, 2 * B))
        plant = TrialGroups([stat, shrink, drift, grow], [B] * 4)
        state = select_state(loop.state_dict(), idx)
        model = select_trials(model, idx, dtype)
        loop = make_loop(plant, model, goals, params, seed=a.seed, trials=ids * 4)
        loop.load_state_dict(state)
        frozen = copy.deepcopy(model)
        groups = {"stationary": slice(0, B), "shrink": slice(B, 2 * B), "drift": slice(2 * B, 3 * B),
                  "growth": slice(3 * B, 4 * B)}
        t2 = time.time()
        while loop.t < T:
            run(min(every - loop.t % every, T - loop.t))
            if loop.t % every == 0 or loop.t == T:
                evaluate()
        t3 = time.time()
        results["timing"]["phase2_us_per_sample"] = 1e6 * (t3 - t2) / max(T - switch, 1)
    results["timing"]["total_s"] = t3 - t0

    # ---- final: feedforward vs feedback, failure correlation ---------------------------------------------
    final = {}
    G = goals_now(groups)
    for tag, mdl in (("on", model), ("off", frozen)):
        if mdl is None:
            continue
        qc, q, x, e = errors_g(plant, mdl, G)
        fc = failure_correlation(G, x, qc, q)
        qb, qbe, xb = feedback_reach(plant, mdl, G, alpha=a.alpha, steps=a.feedback_steps)
        eb = (xb - G).norm(dim=-1)
        fcb = failure_correlation(G, xb, qb, qbe)
        for name, sl in groups.items():
            if tag == "off" and name == "stationary":
                continue
            g = sizes["growth"]() if name == "growth" else 1.0
            final[f"{name}/{tag}"] = {
                "ff_mean": [cm(v) for v in (e[sl].mean(-1) / g)], "ff_median": [cm(v) for v in (e[sl].median(-1).values / g)],
                "ff_fcorr": fc[sl].tolist(),
                "fb_mean": [cm(v) for v in (eb[sl].mean(-1) / g)], "fb_median": [cm(v) for v in (eb[sl].median(-1).values / g)],
                "fb_fcorr": fcb[sl].tolist(),
                "exec_fail_mm": [1000 * float(v) for v in (qc - q).norm(dim=-1)[sl].mean(-1)],
            }
    results["final"] = final
    stationary_model = select_trials(model, list(range(B)), dtype)
    if a.save_model:
        save_model(a.save_model, stationary_model, a)
    results["feedback_sweep"] = feedback_sweep(stat, stationary_model, G[groups["stationary"]], a)
    results["movements_per_trial"] = loop.movement_count.tolist()
    results["units_per_trial"] = model.inner.count.tolist()

    # ---- tables ------------------------------------------------------------------------------------------
    print(f"\nBHA torus model, {B} trials x {T} samples, " + (f"change from {switch}, " if nonstationary else "stationary only, ")
          + f"radius {a.radius}, rule {a.rule}, seed {a.seed}, {a.dtype}")
    ms1 = results['timing']['phase1_us_per_sample'] / 1000
    cost = f"per-sample cost: phase 1 ({len(phase1) * B} trials, {len(phase1)} plant(s)) {ms1:.2f} ms"
    if nonstationary:
        cost += f", phase 2 ({4 * B} trials, 4 plants) {results['timing']['phase2_us_per_sample'] / 1000:.2f} ms"
    print(cost + f"; loop time {results['timing']['total_s'] / 60:.1f} min; units per stationary trial "
          + " ".join(str(int(c)) for c in stationary_model.inner.count))
    print_curve(results)
    print(f"\nFinal, per trial: feedforward vs feedback (thesis controller, alpha {a.alpha:.3g}, {a.feedback_steps} steps, "
          "no settling noise) [cm], failure correlation (7.4):")
    print("| scenario | trial | ff mean | ff median | ff C | fb mean | fb median | fb C | mean ||q*-q|| [mm] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for k, r in final.items():
        for b in range(B):
            print(f"| {k} | {b + 1} | {r['ff_mean'][b]:.2f} | {r['ff_median'][b]:.2f} | {r['ff_fcorr'][b]:.3f} | "
                  f"{r['fb_mean'][b]:.2f} | {r['fb_median'][b]:.2f} | {r['fb_fcorr'][b]:.3f} | {r['exec_fail_mm'][b]:.2f} |")
    print_sweep(results["feedback_sweep"])
    if nonstationary:
        print_nonstationary(results, switch)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


def print_nonstationary(results, switch):
    print(f"\nNon-stationary from sample {switch}, learning on vs off: mean D^X [cm] (median) / fraction of goals > 10 cm / max [cm]:")
    print("| samples | " + " | ".join(f"{s} on | {s} off" for s in ("shrink", "drift", "growth (D/γ)")) + " |")
    print("|---:|" + "---:|" * 6)
    for row in results["curve"]:
        if row["t"] < switch:
            continue
        cells = []
        for s in ("shrink", "drift", "growth"):
            for tag in ("on", "off"):
                r = row.get(f"{s}/{tag}")
                if r is None and s != "growth":
                    r = row.get(f"stationary/{tag}") or row.get("stationary/on")
                cells.append("-" if r is None else f"{r['mean']:.2f} ({r['median']:.2f}) / {r['over10']:.2f} / {r['max']:.1f}")
        print(f"| {row['t']} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    sys.exit(main())
