"""`gbtorch eval` (also gbtorch-eval, python -m gbtorch.eval): evaluate a checkpoint alone, on its training
goals or on held-out ones.

    gbtorch eval runs/latest/checkpoint.pt                     # table: D^X, D^home, per-goal errors
    gbtorch eval runs/latest --goals 0.1:0.7:9,-0.3:0.3:9      # a held-out 9x9 grid (or a goals file)
    gbtorch eval runs/latest/checkpoint.pt --json              # the same as JSON
    gbtorch eval runs/latest/checkpoint.pt --feedback --plot figs/
    gbtorch eval runs/latest --feedback --noise drep:0.0047 --controller antiwindup   # BHA noise-floor protocol
    gbtorch eval --model model.onnx                            # an exported trial (gbtorch export), run as the file

Plant, goals and learner are rebuilt from the checkpoint (the URDF text is embedded in it). D^X statistics
are over trials (each trial's D^X is its mean error over goals; train's dx_final_median is the median
here); error statistics are over all trials x goals. All are gbtorch.evaluate.measures, as in training.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import torch

from . import feedback as F
from .checkpoint import restore
from .errors import ConfigError, guarded
from .evaluate import measures, quantiles
from .flags import join_negative_values, parse_auto_goals, parse_goal_spec
from .outputs import check_writable, write_plots
from .plants.pose import layout_of, pose_deficit
from .spec.goals import build_goals
from .spec.plants import coords_of

QS = (0.1, 0.25, 0.5, 0.75, 0.9)


def _stats(v: torch.Tensor) -> dict:
    v = v.detach().to(torch.float64).reshape(-1).cpu()
    fin = v[torch.isfinite(v)]
    q = quantiles(fin, QS) if fin.numel() else [math.nan] * len(QS)
    return {"mean": float(v.mean()), "median": q[2], "q10": q[0], "q25": q[1], "q75": q[3], "q90": q[4],
            "min": float(v.min()), "max": float(v.max())}


def _goals(given, run) -> tuple[torch.Tensor, str]:
    """The goals to evaluate on: the run's (None), a tensor, or a --goals value (grid, file, auto[:SIZE])."""
    plant, dtype = run.plant, run.plant.home.dtype
    coords = coords_of(run.config["plant"], plant)
    if given is None:
        return run.goals, "training goals"
    if isinstance(given, torch.Tensor):
        g, source = given.to(dtype=dtype, device=plant.home.device), "given goals"
    elif parse_auto_goals(given) is not None:   # the auto grid around the home effector (held out if SIZE differs)
        g = build_goals({"auto": parse_auto_goals(given)}, plant.outcome_dim, coords, dtype, plant=plant)
        return g.to(plant.home.device), given
    elif layout_of(plant) is not None and Path(given).is_file():   # pose goals: the file states its orientation
        g = build_goals({"file": given}, plant.outcome_dim, coords, dtype, layout=layout_of(plant))
        g, source = g.to(plant.home.device), given
    else:
        g, source = parse_goal_spec(given, dtype).to(plant.home.device), given
    if g.dim() != 2 or g.shape[1] != plant.outcome_dim:
        raise ConfigError(f"--goals {source!r} has {g.shape[-1] if g.dim() == 2 else '?'} coordinates per goal, "
                          f"but the checkpoint's plant observes {plant.outcome_dim} ({coords})")
    if g.shape[0] == 0:
        raise ConfigError(f"--goals {source!r} holds no goals")
    if not torch.isfinite(g).all():
        raise ConfigError(f"--goals {source!r} contains NaN or inf")
    return g, source


def evaluate_checkpoint(ckpt, goals: str | torch.Tensor | None = None, device: str | None = None,
                        feedback: bool = False, alpha: float = 0.02, steps: int = 75,
                        feedback_opts: dict | None = None) -> dict:
    """Rebuild everything from `ckpt` (path or loaded dict) and measure it; a JSON-able dict.
    With feedback, errors are also reported after `steps` steps of the cartesian feedback controller."""
    r = restore(ckpt, device)
    g, source = _goals(goals, r)
    head = {"checkpoint": r.checkpoint.get("path"), "name": r.config.get("name", ""),
            "plant": r.config["plant"]["type"], "learner": type(r.learner).__name__,
            "trials": r.learner.trials, "movements": int(r.loop.movements), "samples": int(r.loop.t),
            "skipped_samples": int(r.loop.skipped)}
    return _measured(head, r.plant, r.learner, g, source, feedback, alpha, steps, feedback_opts)


def _measured(head: dict, plant, learner, g, source, feedback, alpha, steps, feedback_opts) -> dict:
    """`head` and the measures of `learner` on goals g (what evaluate_checkpoint and evaluate_model return)."""
    m = measures(plant, learner, g)
    err, dx, home = m["errors"], m["dx"], m["home"]
    res = {
        **head,
        "goals": {"source": source, "count": int(g.shape[0]), "dim": int(g.shape[1])},
        "dx": {**_stats(dx), "per_trial": dx.tolist()},
        "errors": _stats(err),
        "home": {**_stats(home), "per_trial": home.tolist()},
        **({"position": {**_stats(m["pos_errors"]), "dx": _stats(m["pos"])},        # pose plants: metres
            "angle_deg": {**_stats(m["ang_errors"]), "dx": _stats(m["ang"])},      # and degrees (issue 25),
            "pose_unreachable": pose_deficit(plant.unwrapped, plant.unwrapped.coords)}   # directions it cannot move in
           if "pos" in m else {}),
        "per_goal": [{"goal": gk, "median": float(e.median()), "mean": float(e.mean()), "max": float(e.max())}
                     for gk, e in zip(g.tolist(), err.T.cpu())],
    }
    if feedback:
        fb, ef = F.feedback_result(plant, learner, g, alpha, steps, **(feedback_opts or {}))  # noise, controller
        res["feedback"] = {**fb, "dx": {**_stats(ef.mean(-1)), "per_trial": ef.mean(-1).tolist()}, "errors": _stats(ef)}
        res["_feedback_errors"] = ef
    res["_tensors"] = (plant, learner, g, err)
    return res


def evaluate_model(path, goals: str | torch.Tensor | None = None, feedback: bool = False, alpha: float = 0.02,
                   steps: int = 75, feedback_opts: dict | None = None) -> dict:
    """evaluate_checkpoint for an exported model (gbtorch export): the file itself runs (torch.jit or onnxruntime)
    on the plant its metadata names, goals from the metadata (its training goals) or `goals`."""
    from types import SimpleNamespace

    from .export import ExportedLearner, plant_of, read_export

    run, meta = read_export(path)
    plant = plant_of(meta)
    train_goals = torch.tensor(meta["goals"], dtype=plant.home.dtype)
    g, source = _goals(goals, SimpleNamespace(plant=plant, goals=train_goals, config={"plant": meta["plant_section"]}))
    head = {"checkpoint": f"{path} ({meta.get('file_format', '?')} export of trial {meta['trial']} of "
                          f"{meta['checkpoint']})", "model": str(path), "name": meta.get("robot", ""),
            "plant": meta["plant"], "learner": meta["learner"].rsplit(".", 1)[-1], "trials": 1,
            "movements": meta["movements"], "samples": meta["samples"], "skipped_samples": 0}
    return _measured(head, plant, ExportedLearner(run, meta, plant), g, source, feedback, alpha, steps, feedback_opts)


def _mm(v: float) -> str:
    return f"{v * 1000:9.2f}" if math.isfinite(v) else f"{'inf':>9}"


def format_table(res: dict, max_goals: int = 25) -> str:
    """The human-readable report."""
    lines = [f"checkpoint  {res['checkpoint']}",
             (f"robot       {res['name'] or '?'} ({res['plant']}), learner {res['learner']}, {res['trials']} trial(s), "
              f"{res['movements']} movements ({res['samples']} samples, {res['skipped_samples']} skipped)"),
             f"goals       {res['goals']['count']} x {res['goals']['dim']}D, {res['goals']['source']}", "",
             f"{'[mm]':<28}{'mean':>9}{'median':>9}{'q10':>9}{'q25':>9}{'q75':>9}{'q90':>9}{'max':>9}"]

    def row(label, s):
        return f"{label:<28}" + "".join(_mm(s[k]) for k in ("mean", "median", "q10", "q25", "q75", "q90", "max"))

    lines.append(row("D^X over trials", res["dx"]))
    lines.append(row("error over trials x goals", res["errors"]))
    if "feedback" in res:
        fb = res["feedback"]
        lines.append(row(f"D^X, feedback ({fb['steps']} steps)", fb["dx"]))
        lines.append(row("error, feedback", fb["errors"]))
        lines.append(F.describe(fb))
    if "position" in res:            # pose plants: position [mm] and geodesic angle [deg]
        lines.append(row("position, per-trial mean", res["position"]["dx"]))
        lines.append(row("position, trials x goals", res["position"]))
        lines.append(f"{'[deg]':<28}" + "".join(f"{res['angle_deg']['dx'][k]:9.3f}" for k in
                                              ("mean", "median", "q10", "q25", "q75", "q90", "max")) + "  angle, per-trial mean")
        lines.append(f"{'':<28}" + "".join(f"{res['angle_deg'][k]:9.3f}" for k in
                                           ("mean", "median", "q10", "q25", "q75", "q90", "max")) + "  angle, trials x goals")
        if res["pose_unreachable"]:
            lines.append(f"the effector cannot move its pose in: {', '.join(res['pose_unreachable'])} (pose.pose_deficit)")
    h = res["home"]
    lines += [(f"{'D^home over trials [q unit]':<28}{h['mean']:9.4f}{h['median']:9.4f}{h['q10']:9.4f}{h['q25']:9.4f}"
               f"{h['q75']:9.4f}{h['q90']:9.4f}{h['max']:9.4f}"), ""]
    goals = res["per_goal"]
    shown = goals
    if len(goals) > max_goals:
        shown = sorted(goals, key=lambda d: -d["median"])[:max_goals]
        lines.append(f"per-goal errors over trials [mm], the {max_goals} worst of {len(goals)} (--all-goals for every one)")
    else:
        lines.append("per-goal errors over trials [mm]")
    lines.append(f"{'goal':<30}{'median':>9}{'mean':>9}{'max':>9}")
    for d in shown:
        lines.append(f"{'(' + ', '.join(f'{v:.3f}' for v in d['goal']) + ')':<30}{_mm(d['median'])}{_mm(d['mean'])}{_mm(d['max'])}")
    return "\n".join(lines)


def parse_args(argv=None, prog: str = "gbtorch-eval"):
    ap = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", nargs="?", help="checkpoint.pt (or the run directory holding it)")
    ap.add_argument("--model", metavar="FILE", help="evaluate an exported model (gbtorch export) instead, on the plant "
                    "its metadata names")
    ap.add_argument("--goals", help="goals file, lo:hi:num per coordinate (negative values need no '='), or "
                    "auto[:SIZE] around the home effector (default: the training goals)")
    ap.add_argument("--feedback", action="store_true", help="also report errors with the feedback controller (Sec. 7.3.2)")
    ap.add_argument("--alpha", type=float, default=0.02, help="feedback gain (default 0.02)")
    ap.add_argument("--steps", type=int, default=75, help="feedback steps (default 75: 15 s at 5 Hz)")
    F.add_feedback_args(ap)
    ap.add_argument("--json", action="store_true", help="machine-readable output")
    ap.add_argument("--plot", metavar="DIR", help="write reach and error-histogram figures to DIR")
    ap.add_argument("--trial", type=int, default=0, help="trial drawn in the reach figure")
    ap.add_argument("--device", help="cpu or cuda (default: the checkpoint's)")
    ap.add_argument("--all-goals", action="store_true", help="list every goal in the table")
    return ap.parse_args(join_negative_values(sys.argv[1:] if argv is None else argv, ("--goals",)))


def command(argv=None, prog: str = "gbtorch-eval") -> int:
    """The eval command without the error guard."""
    from .config import device_of

    args = parse_args(argv, prog)
    if args.device:
        device_of(args.device)
    if args.steps < 0 or not math.isfinite(args.alpha):
        raise ConfigError("--steps must be >= 0 and --alpha a finite number")
    if (args.checkpoint is None) == (args.model is None):
        raise ConfigError("give a checkpoint (or run directory) or --model FILE, not both or neither")
    if args.model:
        res = evaluate_model(args.model, args.goals, args.feedback, args.alpha, args.steps, F.feedback_options(args))
    else:
        res = evaluate_checkpoint(args.checkpoint, args.goals, args.device, args.feedback, args.alpha, args.steps,
                                  F.feedback_options(args))
    if not 0 <= args.trial < res["trials"]:
        raise ConfigError(f"--trial {args.trial}: the checkpoint has trials 0..{res['trials'] - 1}")
    files = []
    if args.plot:
        out = check_writable(args.plot, "plot directory", "")
        plant, learner, goals, err = res["_tensors"]
        files = [str(f) for f in write_plots(out, plant, learner, goals, title=res["name"], errors=err,
                                             trial=args.trial, feedback_errors=res.get("_feedback_errors"))]
    public = {k: v for k, v in res.items() if not k.startswith("_")}
    if files:
        public["plots"] = files
    try:
        if args.json:
            print(json.dumps(public, indent=2))
        else:
            print(format_table(public, max_goals=10**9 if args.all_goals else 25))
            for f in files:
                print(f"wrote {f}")
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
    return 0


def main(argv=None, prog: str = "gbtorch-eval") -> int:
    """`gbtorch eval ...` / gbtorch-eval: exit 0, or 2 with one line `error: ...` for a user error."""
    return guarded(lambda a: command(a, prog), argv)


if __name__ == "__main__":
    sys.exit(main())
