"""Online goal babbling (thesis Algorithm 2, Sec. 6.2): B independent trials advance in lock-step.

Each sample: target x*_t on a linear path between goals (6.3) or a linear homeward path in action
space (6.7); action q_t = g(x*_t) + E_t(x*_t) (6.2); executed q_t and outcome x_t from the plant;
weight w_t (6.4-6.6); one online learner step on (x_t, q_t, w_t); random-walk step of E (6.11).
After a goal-directed movement the next goes home with probability p_home; after home, the next
movement starts from x_home. Samples with non-finite q or x from the plant get weight 0, are never
shown to the learner, and are counted in `skipped`.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from ..learners.base import learner_step
from ..rng import TrialRNG
from .goals import lerp
from .perturbation import LinearPerturbation
from .weights import goal_babbling_weight


@dataclass
class OnlineParams:
    """Loop parameters; defaults are the thesis's ch. 6 values (Sec. 6.2-6.3)."""

    L: int = 25                 # samples per movement (6.3)
    p_home: float = 0.1         # probability of a homeward movement (Sec. 6.2.1)
    sigma: float = 0.05         # perturbation amplitude of A (6.9)
    sigma_delta: float = 0.005  # random-walk step of A (6.10)
    sigma_b: float | None = None        # amplitude of b; None: = sigma (Table 7.2 separates them)
    sigma_delta_b: float | None = None  # walk step of b; None: = sigma_delta
    lr: float = 0.1             # learning rate eta (Sec. 6.2.3)

    def as_dict(self) -> dict:
        return asdict(self)


class OnlineGoalBabbling:
    """The loop's explicit state for B trials; `sample()` advances every trial by one sample."""

    def __init__(self, plant, learner, goals: torch.Tensor, params: OnlineParams | None = None,
                 seed: int = 0, trials: int | list[int] | None = None):
        self.plant, self.learner = plant, learner
        self.params = params or OnlineParams()
        home = plant.home
        dtype, device = home.dtype, home.device
        self.goals = torch.as_tensor(goals, dtype=dtype, device=device)
        n, m = plant.outcome_dim, plant.action_dim
        if self.goals.dim() != 2 or self.goals.shape[1] != n:
            raise ValueError(f"goals must be (K, {n}) for this plant's {n} observed coordinates, got {tuple(self.goals.shape)}")
        if self.goals.shape[0] == 0:
            raise ValueError("the goal set is empty")
        trials = learner.trials if trials is None else trials
        self.rng = TrialRNG(seed, trials, dtype=dtype, device=device)
        B = self.rng.trials
        if getattr(learner, "trials", B) != B:
            raise ValueError(f"learner has {learner.trials} trials, the loop {B}")
        p = self.params
        self.perturbation = LinearPerturbation(self.rng, m, n, p.sigma, p.sigma_delta, p.sigma_b, p.sigma_delta_b)
        self.x_home = plant.home_outcome()
        self.q_home = home
        self.t = 0                                                      # samples so far
        self.skipped = 0                                                # non-finite samples
        self.progress = torch.zeros(B, dtype=torch.long, device=device)   # l within the movement
        self.goal_directed = torch.ones(B, dtype=torch.bool, device=device)
        self.x_start = self.x_home.expand(B, n).clone()                 # x*_(e)
        self.q_start = home.expand(B, m).clone()                        # q_(e)
        self.x_prev = self.x_home.expand(B, n).clone()
        self.q_prev = home.expand(B, m).clone()
        self.xs_prev = self.x_home.expand(B, n).clone()
        self.x_end = self._draw_goals(torch.ones(B, dtype=torch.bool, device=device))

    @property
    def trials(self) -> int:
        return self.rng.trials

    @property
    def movements(self) -> int:
        """Completed movements r (goal-directed and homeward; lock-step, so the same for all trials)."""
        return self.t // self.params.L

    def _draw_goals(self, where: torch.Tensor, current=None) -> torch.Tensor:
        u = self.rng.uniform("online/goal", self.t)
        k = (u * self.goals.shape[0]).long().clamp_max(self.goals.shape[0] - 1)
        new = self.goals[k]
        return new if current is None else torch.where(where.unsqueeze(-1), new, current)

    @torch.no_grad()
    def sample(self) -> None:
        """One sample of Algorithm 2 for every trial."""
        p, L = self.params, self.params.L
        self.progress += 1
        frac = self.progress.to(self.q_home.dtype) / L
        gd = self.goal_directed
        xs = lerp(self.x_start, self.x_end, frac)                                     # (6.3)
        q_goal = self.learner(xs) + self.perturbation(xs)                             # (6.2)
        q_back = lerp(self.q_start, self.q_home.expand_as(self.q_start), frac)        # (6.7)
        q_cmd = torch.where(gd.unsqueeze(-1), q_goal, q_back)
        q, x = self.plant.step(q_cmd)
        ok = torch.isfinite(x).all(-1) & torch.isfinite(q).all(-1)
        if not bool(ok.all()):
            self.skipped += int((~ok).sum())
            x = torch.where(ok.unsqueeze(-1), x, self.x_prev)
            q = torch.where(ok.unsqueeze(-1), q, self.q_prev)
        xs_eff = torch.where(gd.unsqueeze(-1), xs, x)                                 # virtual goal at home
        w = goal_babbling_weight(xs_eff - self.xs_prev, x - self.x_prev, q - self.q_prev, gd) * ok
        learner_step(self.learner, x, q, w, p.lr)
        self.perturbation.step(self.t)                                                # (6.11)
        self.x_prev, self.q_prev, self.xs_prev = x, q, xs_eff
        self.t += 1
        if self.progress[0] >= L:   # lock-step: every trial ends its movement now
            self._end_movement(q)

    def _end_movement(self, q: torch.Tensor) -> None:
        gd = self.goal_directed
        go_home = gd & (self.rng.uniform("online/home", self.t) < self.params.p_home)
        # goal-directed just ended: start at its end-point; homeward just ended: start at x_home
        self.x_start = torch.where(gd.unsqueeze(-1), self.x_end, self.x_home.expand_as(self.x_end))
        self.q_start = torch.where(gd.unsqueeze(-1), q, self.q_home.expand_as(q))
        self.goal_directed = ~go_home
        self.x_end = self._draw_goals(self.goal_directed, self.x_end)
        self.progress.zero_()

    def run_movements(self, movements: int) -> None:
        """Advance every trial by `movements` movements."""
        for _ in range(int(movements) * self.params.L):
            self.sample()

    # -- checkpoint state -------------------------------------------------------------------------
    _STATE = ("progress", "goal_directed", "x_start", "q_start", "x_end", "x_prev", "q_prev", "xs_prev")

    def state_dict(self) -> dict:
        return {"t": self.t, "skipped": self.skipped, "seed": self.rng.seed, "trial_ids": list(self.rng.trial_ids),
                "perturbation": self.perturbation.state_dict(),
                **{k: getattr(self, k).clone() for k in self._STATE}}

    def load_state_dict(self, state: dict) -> None:
        self.t, self.skipped = int(state["t"]), int(state["skipped"])
        self.perturbation.load_state_dict(state["perturbation"])
        for k in self._STATE:
            setattr(self, k, state[k].to(getattr(self, k).device))
