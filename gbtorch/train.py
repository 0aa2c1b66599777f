"""Training: build a run from a config (or restore one from a checkpoint), babble to the configured number of
movements with D^X evaluated every eval_every movements, and write metrics.csv, summary.json,
checkpoint.pt and the figures. The command line is gbtorch.train_cli (`gbtorch train`, `python train.py`).

Ctrl-C or SIGTERM stops after the current sample and writes every output, checkpoint included; a second
Ctrl-C aborts at once (the last periodic checkpoint stays valid). A resumed run gives bit-identical metrics
and parameters to an uninterrupted one (same device and dtype). With `compile=True` (`--compile`, issue 13)
the loop runs a movement per call (gbtorch.babbling.compiled), so stops and `stop` checks fall on movement ends.
"""
from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

import torch

from . import config as C
from .checkpoint import restore, save_checkpoint, set_global_rng_state
from .console import Progress, StopSignals
from .errors import ConfigError
from .evaluate import bootstrap_speed, measures, quantiles
from .outputs import check_writable, write_plots
from .plants.base import PlantStopped
from .spec.build import build

METRICS_HEADER = ["movement", "dx_mean", "dx_median", "dx_q10", "dx_q25", "dx_q75", "dx_q90", "home_median"]
# pose plants (issue 25) add, over trials of each trial's mean over goals: position error [m], angle [deg]
POSE_HEADER = ["pos_median", "pos_q10", "pos_q90", "angle_deg_median", "angle_deg_q10", "angle_deg_q90"]


class History:
    """A run's evaluations: one metrics.csv row and the per-trial D^X (B,) each; saved in the checkpoint so
    that a resumed run writes the whole file."""

    def __init__(self, saved: dict | None = None):
        saved = saved or {}
        self.rows = [list(r) for r in saved.get("rows", [])]
        self.curve = list(saved["curve"].unbind(0)) if "curve" in saved and self.rows else []
        self.seconds = float(saved.get("seconds", 0.0))     # training time before this session

    @property
    def marks(self) -> list:
        return [row[0] for row in self.rows]

    def add(self, run) -> list:
        """Measure the run now (no perturbation) and append its row: movement, D^X mean and quantiles over
        trials, median D^home."""
        m = measures(run.plant, run.learner, run.goals)
        q = quantiles(m["dx"])
        self.rows.append([run.loop.movements, float(m["dx"].mean()), q[2], q[0], q[1], q[3], q[4],
                          float(m["home"].median())])
        if "pos" in m:
            p, a = quantiles(m["pos"], (0.5, 0.1, 0.9)), quantiles(m["ang"], (0.5, 0.1, 0.9))
            self.rows[-1] += [*p, *a]
        self.curve.append(m["dx"].cpu())
        return self.rows[-1]

    def copy(self) -> History:
        h = History()
        h.rows, h.curve, h.seconds = list(self.rows), list(self.curve), self.seconds
        return h

    def saved(self, seconds: float) -> dict:
        return {"rows": self.rows, "marks": self.marks, "curve": torch.stack(self.curve) if self.curve else torch.zeros(0),
                "seconds": self.seconds + seconds}


class Training:
    """One training session's state: the run, its history, sizes, progress bar, TensorBoard curve, outputs."""

    def __init__(self, run, cfg: dict, out: Path, history: History, quiet: bool, checkpoint_every, tensorboard):
        settings = C.run_settings(cfg)
        self.run, self.cfg, self.out, self.history, self.quiet = run, cfg, out, history, quiet
        self.total, self.every = int(settings["movements"]), max(1, int(settings["eval_every"]))
        self.checkpoint_every = int(checkpoint_every) if checkpoint_every else 0
        self.progress = Progress(self.total, quiet, run.loop.movements)
        self.tb = None
        if tensorboard is not None:
            from .tblog import CurveLogger

            purge = run.loop.movements + 1 if history.rows else None
            self.tb = CurveLogger(tensorboard, run.learner.trials, purge_step=purge)
        self.t_eval = -1        # the sample count at the last scheduled evaluation

    def evaluate(self) -> None:
        row = self.history.add(self.run)
        self.progress.show(row[0], row[2])
        if self.tb is not None:
            self.tb.log(row[0], self.run.loop.t, row, self.run.learner)

    def checkpoint(self) -> None:
        history = self.history.saved(time.time() - self.progress.t0)
        save_checkpoint(self.out / "checkpoint.pt", self.run.loop, self.cfg, history=history)

    def babble(self, stop=None) -> tuple[str | None, bool]:
        """Sample to the total; evaluate on schedule and at the end, checkpoint every checkpoint_every movements.
        Returns (what stopped it early, or None; whether that was a hard abort mid-sample)."""
        loop, L = self.run.loop, self.run.loop.params.L
        if not self.history.rows:
            self.evaluate()
        if self.history.marks[-1] == loop.movements and loop.t % L == 0:
            self.t_eval = loop.t
        with StopSignals() as signals:
            try:
                compiled = getattr(loop, "compiled", None) is not None
                while loop.t < self.total * L:
                    if compiled:                  # the rest of this movement in compiled blocks, then the checks
                        loop.run_samples(L - loop.t % L)
                    else:
                        loop.sample()
                    if loop.t % L == 0:
                        self.movement_done(loop.movements)
                    if signals.requested or (stop is not None and stop(loop)):
                        return signals.requested or "stop", False
            except KeyboardInterrupt:
                return "SIGINT", True
            except PlantStopped as e:              # a robot server lost or stopped: as SIGTERM, said why
                self.progress.close()
                print(f"stop: {e}", file=sys.stderr, flush=True)
                return "plant stop", False
            except BaseException:
                self.progress.close()             # the error line starts on a line of its own
                raise
        return None, False

    def movement_done(self, r: int) -> None:
        if r % self.every == 0 or r == self.total:
            self.evaluate()
            self.t_eval = self.run.loop.t
        if self.checkpoint_every and r % self.checkpoint_every == 0 and r < self.total:
            self.checkpoint()

    def finish(self, stopped: str | None, hard: bool, plots: bool) -> dict:
        """Write metrics.csv, summary.json, checkpoint.pt (not after a hard abort) and the figures; returns the
        summary. A run stopped off the schedule gets an extra row where it stopped (not kept in the history)."""
        if self.tb is not None:
            self.tb.close()
        loop, final = self.run.loop, self.history
        if stopped and not hard and loop.t != self.t_eval:
            final = self.history.copy()
            row = final.add(self.run)
            self.progress.show(row[0], row[2])
        self.progress.close()
        summary = self.summary(final, bool(stopped))
        with open(self.out / "metrics.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(METRICS_HEADER + (POSE_HEADER if len(final.rows[0]) > len(METRICS_HEADER) else []))
            w.writerows(final.rows)
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if hard:
            print(f"\naborted mid-sample: {self.out / 'checkpoint.pt'} is the last periodic checkpoint, if any",
                  file=sys.stderr)
        else:
            self.checkpoint()
        if stopped and not self.quiet:
            print(f"\n{stopped}: stopped at movement {loop.movements} (sample {loop.t}); resume with\n"
                  f"  python train.py --resume {self.out / 'checkpoint.pt'}", file=sys.stderr)
        if plots and not hard:
            self.plots(final)
        return summary

    def summary(self, final: History, interrupted: bool) -> dict:
        dx, rows, loop = torch.stack(final.curve), final.rows, self.run.loop
        return {
            "name": self.cfg.get("name", ""), "trials": self.run.learner.trials, "movements": loop.movements,
            "samples": loop.t, "dx0_median": rows[0][2], "dx_final_median": rows[-1][2], "dx_final_mean": rows[-1][1],
            "S50": bootstrap_speed(final.marks, dx, 0.5), "S90": bootstrap_speed(final.marks, dx, 0.9),
            "skipped_samples": loop.skipped, "interrupted": interrupted,
            "seconds": round(final.seconds + time.time() - self.progress.t0, 2),
            **self.pose_summary(rows[-1]),
        }

    def pose_summary(self, row: list) -> dict:
        """A pose run's final position [m] and angle [deg] medians over trials, and the outcome directions its
        effector cannot reach (pose.pose_deficit), if any; {} for position-only runs."""
        from .plants.pose import layout_of, pose_deficit

        plant = self.run.plant.unwrapped
        if layout_of(plant) is None:
            return {}
        return {"pos_final_median": row[8], "pos_final_q90": row[10], "angle_deg_final_median": row[11],
                "angle_deg_final_q90": row[13], "pose_unreachable": pose_deficit(plant, plant.coords)}

    def plots(self, final: History) -> None:
        """The end-of-run figures; a plotting failure is a warning, never a lost run."""
        r = self.run
        try:
            write_plots(self.out, r.plant, r.learner, r.goals, title=self.cfg.get("name", ""),
                        curve=(final.marks, torch.stack(final.curve)))
        except Exception as e:  # noqa: BLE001 - figures are optional
            if not self.quiet:
                print(f"warning: plots not written ({type(e).__name__}: {e})", file=sys.stderr)


def train(cfg: dict, out, quiet: bool = False, *, resume=None, checkpoint_every: int | None = None,
          plots: bool = True, stop=None, tensorboard=None, compile: bool = False) -> dict:
    """Build the run of `cfg` (or continue `resume`, a checkpoint dict or path; then cfg gives only the run
    settings, e.g. its checkpoint's config with more movements), babble, write the outputs; returns the
    summary. `stop(loop) -> bool` is checked after every sample (tests, sweeps; after every movement with
    `compile`). `tensorboard`: a directory that receives the learning curve as TensorBoard scalars
    (gbtorch.tblog). `compile`: run Algorithm 2 with the LLM under torch.compile (`compile_run`; numbers agree
    with eager to float rounding, not bit for bit)."""
    out = Path(out)
    if tensorboard is not None:
        from .tblog import CurveLogger

        try:
            CurveLogger.check()
        except ImportError as e:
            raise ConfigError(str(e)) from None
    check_writable(out)
    device = C.run_settings(cfg)["device"]
    if resume is not None:
        run = restore(resume, device)
        if "global" in run.checkpoint.get("rng", {}):
            set_global_rng_state(run.checkpoint["rng"]["global"])
        history = History(run.history)
    else:
        run, history = build(cfg, device), History()
    if compile:
        compile_run(run, quiet)
    training = Training(run, cfg, out, history, quiet, checkpoint_every, tensorboard)
    stopped, hard = training.babble(stop)
    return training.finish(stopped, hard, plots)


def compile_run(run, quiet: bool = False) -> None:
    """Put the run's loop under torch.compile (gbtorch.babbling.compiled); a loop it does not cover is a
    user error. A backend that cannot compile leaves the loop eager with a warning."""
    from .babbling.compiled import compile_loop, supported

    why = supported(run.loop)
    if why:
        raise ConfigError(f"--compile: {why}; run without --compile")
    if not quiet:
        print("compiling the loop (about a minute per graph the first time; cached on disk after)", file=sys.stderr)
    compile_loop(run.loop)
