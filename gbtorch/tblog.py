"""TensorBoard learning curves (torch.utils.tensorboard): one scalar per quantity and evaluation.

Tags, all at global step = movements r:
  dx/median, dx/q10, dx/q25, dx/q75, dx/q90, dx/mean   D^X (5.14) over trials [m]
  home/median                                          D^home over trials (joint space, rad)
  pos/median, pos/q10, pos/q90                         pose runs: position error over trials [m]
  angle_deg/median, angle_deg/q10, angle_deg/q90       pose runs: geodesic orientation error [deg]
  units/median                                         LLM units per trial (learners with a `count` buffer)
  speed/samples_per_s                                  trial-samples per second since the last evaluation

A resumed run opens the same directory with purge_step = the resumed movement + 1, so events an interrupted
run wrote past its last checkpoint are dropped and the curve stays one line.
"""
from __future__ import annotations

import time
from pathlib import Path

INSTALL_HINT = 'pip install tensorboard  (or pip install -e ".[sweep]")'


class CurveLogger:
    @staticmethod
    def check():
        """torch.utils.tensorboard's SummaryWriter, or ImportError saying in one line what to install."""
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise ImportError(f"TensorBoard logging needs the tensorboard package: {INSTALL_HINT}") from None
        return SummaryWriter

    def __init__(self, logdir, trials: int, purge_step: int | None = None):
        SummaryWriter = self.check()
        self.logdir = Path(logdir)
        self.writer = SummaryWriter(str(self.logdir), purge_step=purge_step)
        self.trials = trials
        self._last = None  # (time, samples) at the previous evaluation

    def log(self, movement: int, samples: int, row: list, learner=None) -> None:
        """row: train.py's metrics row [movement, mean, median, q10, q25, q75, q90, home_median]."""
        w, r = self.writer, int(movement)
        for tag, i in (("dx/mean", 1), ("dx/median", 2), ("dx/q10", 3), ("dx/q25", 4), ("dx/q75", 5),
                       ("dx/q90", 6), ("home/median", 7)):
            w.add_scalar(tag, float(row[i]), r)
        if len(row) > 8:               # pose runs (issue 25): position [m] and angle [deg], train.POSE_HEADER
            for tag, i in (("pos/median", 8), ("pos/q10", 9), ("pos/q90", 10), ("angle_deg/median", 11),
                           ("angle_deg/q10", 12), ("angle_deg/q90", 13)):
                w.add_scalar(tag, float(row[i]), r)
        count = dict(learner.named_buffers()).get("count") if learner is not None else None
        if count is not None:
            w.add_scalar("units/median", float(count.float().median()), r)
        now = time.perf_counter()
        if self._last is not None and samples > self._last[1] and now > self._last[0]:
            w.add_scalar("speed/samples_per_s", self.trials * (samples - self._last[1]) / (now - self._last[0]), r)
        self._last = (now, samples)

    def close(self) -> None:
        self.writer.flush()
        self.writer.close()
