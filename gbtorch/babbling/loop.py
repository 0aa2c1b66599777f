"""What Algorithms 2 and 3 share (Sec. 6.2, 7.2): B trials in lock-step, the execute-weight-learn step, the state.

After an algorithm has chosen its command, one sample is: execute q_cmd, observe x, weight the sample
(6.4-6.6; virtual goal x* = x on homeward movements), one learner step on the executed q (never the
command), one step of the perturbation walk (6.11). Samples with non-finite q or x from the plant get
weight 0, are never shown to the learner, and are counted in `skipped`; a non-finite command means the
learner diverged (LearnerDiverged).
[choice] Home follows the plant in both algorithms: q_home = `plant.home` and x_home = f(q_home) are read
where they are used, so a plant whose home moves (Growth, Sec. 7.4.3) is followed; for every fixed plant
this is the thesis's constant q_home.
"""
from __future__ import annotations

import math

import torch

from ..learners.base import Learner
from ..rng import TrialRNG
from .params import OnlineParams
from .perturbation import LinearPerturbation
from .selection import make_selector
from .weights import goal_babbling_weight


class LearnerDiverged(ValueError):
    """The inverse model itself produced NaN/inf actions (not the plant's sensors): learning has diverged."""


class GoalBabblingLoop:
    """Explicit state of B trials; a subclass gives `_sample` (one sample of its algorithm) and `_STATE`
    (its tensors that a checkpoint holds). `goal_directed` (B,) says which trials move toward a goal;
    `all_goal_directed` / `all_homeward` are the same as two plain flags, kept by `_set_goal_directed`.
    `selector` (selection.py, `params.goal_selection`) picks the end-points on the stream `_GOAL_STREAM`."""

    _STATE: tuple[str, ...] = ()
    _GOAL_STREAM = ""

    def __init__(self, plant, learner, goals: torch.Tensor, params: OnlineParams, seed: int = 0,
                 trials: int | list[int] | None = None):
        if not isinstance(learner, Learner):
            raise TypeError(f"the learner must be a gbtorch Learner, got {type(learner).__name__}; wrap a single-trial "
                            "network as gbtorch.learners.Ensemble(net, trials, ...)")
        self.plant, self.learner, self.params = plant, learner, params
        home = plant.home
        dtype, device = home.dtype, home.device
        self.goals = torch.as_tensor(goals, dtype=dtype, device=device)
        n, m = plant.outcome_dim, plant.action_dim
        if self.goals.dim() != 2 or self.goals.shape[1] != n:
            raise ValueError(f"goals must be (K, {n}) for this plant's {n} observed coordinates, "
                             f"got {tuple(self.goals.shape)}")
        if self.goals.shape[0] == 0:
            raise ValueError("the goal set is empty")
        self.rng = TrialRNG(seed, learner.trials if trials is None else trials, dtype=dtype, device=device)
        if learner.trials != self.rng.trials:
            raise ValueError(f"learner has {learner.trials} trials, the loop {self.rng.trials}")
        p = params
        self.perturbation = LinearPerturbation(self.rng, m, n, p.sigma, p.sigma_delta, p.sigma_b, p.sigma_delta_b)
        self.t = 0                                                      # samples so far
        self.skipped = 0                                                # non-finite samples
        self._set_goal_directed(torch.ones(self.trials, dtype=torch.bool, device=device))

    @property
    def trials(self) -> int:
        return self.rng.trials

    @property
    def movements(self) -> int:
        """Completed movements t // L (lock-step in Alg. 2; Alg. 3's paths have their own lengths, its per-trial
        counts are `movement_count`), so schedules in movements mean samples everywhere."""
        return self.t // self.params.L

    def _set_goal_directed(self, gd: torch.Tensor) -> None:
        self.goal_directed = gd
        self.all_goal_directed = bool(gd.all())
        self.all_homeward = not bool(gd.any())

    def _per_trial(self, goal, home) -> torch.Tensor:
        """goal() for goal-directed trials, home() for homeward ones (B, ...); computes only what is used."""
        if self.all_goal_directed:
            return goal()
        if self.all_homeward:
            return home()
        return torch.where(self.goal_directed.unsqueeze(-1), goal(), home())

    def _start_selection(self, goals: torch.Tensor) -> None:
        """The goal selector over `goals`, the goal set in the coordinates the paths live in."""
        self.selector = make_selector(self.params.goal_selection, goals, self.rng, self._GOAL_STREAM)

    def _draw_goals(self, where: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """The selector's next end-point for the trials in `where`, `current` for the others."""
        return torch.where(where.unsqueeze(-1), self.selector.draw(where, self.t), current)

    def _explore(self, x: torch.Tensor) -> torch.Tensor:
        """E_t(x*) (6.8) for the current movement, scaled by the re-exploration schedule (params.exploration_at)."""
        e = self.perturbation(x)
        s = self.params.exploration_at(self.movements)
        return e if s == 1.0 else e.mul_(s)

    def diverged(self, bad: torch.Tensor, when: str = "at") -> LearnerDiverged:
        """The error for the trials where `bad` (B,) is True: their commands were not finite `when` ("at",
        "before") sample t."""
        trials = [self.rng.trial_ids[i] for i in bad.nonzero().squeeze(1).tolist()]
        return LearnerDiverged(f"the learner produced non-finite actions for trial(s) {trials[:10]} {when} sample "
                               f"{self.t}: it diverged; lower the learning rate (now {self.params.lr})")

    def _observe_reach(self, ended: torch.Tensor) -> None:
        """Tell the selector the reaching error ||x - x*|| of the goal-directed movements that ended where `ended`:
        the last sample's outcome against the end-point, as the loop observed them."""
        self.selector.observe(ended, (self.x_prev - self.x_end).norm(dim=-1))

    def sample(self) -> None:
        """One sample for every trial (without autograd)."""
        if torch.is_grad_enabled():                       # cheaper than a no_grad decorator on every call
            with torch.no_grad():
                return self._sample()
        return self._sample()

    def _sample(self) -> None:
        raise NotImplementedError

    def run_movements(self, movements: int) -> None:
        """Advance every trial by `movements` * L samples."""
        self.run_samples(int(movements) * self.params.L)

    def run_samples(self, samples: int) -> None:
        """Advance every trial by `samples` samples."""
        with torch.no_grad():
            for _ in range(int(samples)):
                self._sample()

    def _execute_and_learn(self, g, q_cmd: torch.Tensor, target: torch.Tensor, observe=None) -> torch.Tensor:
        """Execute q_cmd, observe x (mapped by `observe` if given), weight (6.4-6.6) against the intended step
        of `target` (x* = x when homeward), one step of g on the executed q, one walk step (6.11); returns q."""
        q, x = self.plant.step(q_cmd)
        if observe is not None:
            x = observe(x)
        ok = None
        if not math.isfinite((x.sum() + q.sum()).item()):       # rare: find and skip the bad trials
            bad_cmd = ~torch.isfinite(q_cmd).all(-1)
            if bool(bad_cmd.any()):
                raise self.diverged(bad_cmd)
            ok = torch.isfinite(x).all(-1) & torch.isfinite(q).all(-1)
            self.skipped += int((~ok).sum())
            x = torch.where(ok.unsqueeze(-1), x, self.x_prev)
            q = torch.where(ok.unsqueeze(-1), q, self.q_prev)
        gd = None if self.all_goal_directed else self.goal_directed
        xs_eff = target if gd is None else torch.where(gd.unsqueeze(-1), target, x)
        w = goal_babbling_weight(xs_eff - self.xs_prev, x - self.x_prev, q - self.q_prev, gd)
        if ok is not None:
            w = w * ok
        g.learn(x, q, w, self.params.lr)
        self.perturbation.step(self.t)
        self.x_prev, self.q_prev, self.xs_prev = x, q, xs_eff
        self.t += 1
        return q

    def state_dict(self) -> dict:
        return {"t": self.t, "skipped": self.skipped, "seed": self.rng.seed, "trial_ids": list(self.rng.trial_ids),
                "perturbation": self.perturbation.state_dict(), "goal_selection": self.selector.state_dict(),
                **{k: getattr(self, k).clone() for k in self._STATE}}

    def load_state_dict(self, state: dict) -> None:
        self.t, self.skipped = int(state["t"]), int(state["skipped"])
        self.perturbation.load_state_dict(state["perturbation"])
        self.selector.load_state_dict(state.get("goal_selection", {}))         # main's checkpoints: random, no state
        for k in self._STATE:
            setattr(self, k, state[k].to(getattr(self, k).device))
        self._set_goal_directed(self.goal_directed)
