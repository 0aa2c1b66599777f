"""Modified online goal babbling (thesis Algorithm 3, Sec. 7.2) for B trials, each at its own pace.

Goal-directed: the target psi*_t steps by delta_psi toward the end-point (7.1), the command is
q*_t = g(psi*_t) + E_t(psi*_t) (7.2). Homeward: the command steps by delta_q in action space from the
last command toward q_home (7.3). A movement ends (per trial) with the step that lands on its
end-point; after a goal-directed one the next goes home with probability p_home, after a homeward one
the target restarts at psi_home; the goal selector (`params.goal_selection`) picks end-points.
Execution, weighting and learning are loop.py's shared step; learning always uses the executed q.
If the learner declares internal coordinates (`internal_coordinates()`, learners/internal.py), goals,
paths, observations, weights and learning are all in psi and the model stepped is the psi-space
learner; evaluation stays cartesian through the wrapper.
"""
from __future__ import annotations

import torch

from .loop import GoalBabblingLoop
from .params import ModifiedParams


def toward(a: torch.Tensor, b: torch.Tensor, step: float):
    """(7.1)/(7.3): a + step (b − a)/||b − a||, or b itself (and arrived) where ||b − a|| <= step."""
    d = b - a
    dist = d.norm(dim=-1, keepdim=True)
    arrived = dist <= step
    nxt = a + (step / dist.clamp_min(torch.finfo(a.dtype).tiny)) * d
    return torch.where(arrived, b, nxt), arrived.squeeze(-1)


class ModifiedGoalBabbling(GoalBabblingLoop):
    """Algorithm 3; `sample()` advances every trial by one sample, `movement_count` counts each trial's movements."""

    _STATE = ("movement_count", "goal_directed", "target", "q_cmd", "x_end", "x_prev", "q_prev", "xs_prev")
    _GOAL_STREAM = "online3/goal"

    def __init__(self, plant, learner, goals: torch.Tensor, params: ModifiedParams | None = None,
                 seed: int = 0, trials: int | list[int] | None = None):
        params = ModifiedParams.bha() if params is None else params
        if not params.homogeneous:
            raise TypeError("ModifiedGoalBabbling is Algorithm 3 and needs ModifiedParams (delta_psi, delta_q); "
                            "for Algorithm 2's OnlineParams use make_loop(...) or OnlineGoalBabbling(...)")
        super().__init__(plant, learner, goals, params, seed, trials)
        view = learner.internal_coordinates()
        self.g = learner if view is None else view.learner             # the model that acts and learns
        self.psi = None if view is None else view.map                  # observed x -> internal psi, or None
        B, n, m = self.trials, plant.outcome_dim, plant.action_dim
        psi_home = self._internal(plant.home_outcome()).expand(B, n)
        self.goals_internal = self._internal(self.goals)
        self.movement_count = torch.zeros(B, dtype=torch.long, device=self.goals.device)
        self.target = psi_home.clone()                                  # psi*_t, the last goal target
        self.q_cmd = plant.home.expand(B, m).clone()                   # q*_t, the last command
        self.x_prev = psi_home.clone()                                  # psi_{t-1} observed
        self.q_prev = plant.home.expand(B, m).clone()                  # q_{t-1} executed
        self.xs_prev = psi_home.clone()                                 # psi*_{t-1} (virtual when homeward)
        self._start_selection(self.goals_internal)
        self.x_end = self._draw_goals(self.goal_directed, self.target)

    def _internal(self, x: torch.Tensor) -> torch.Tensor:
        return x if self.psi is None else self.psi(x)

    def set_goals(self, goals: torch.Tensor) -> None:
        """Replace the goal set, (K, n) for all trials or (B, K, n) one per trial (e.g. goals that scale with a
        growing robot); the current movements keep their end-points."""
        goals = torch.as_tensor(goals, dtype=self.goals.dtype, device=self.goals.device)
        n = self.plant.outcome_dim
        if goals.shape[-1] != n or goals.dim() not in (2, 3) or (goals.dim() == 3 and goals.shape[0] != self.trials):
            raise ValueError(f"goals must be (K, {n}) or ({self.trials}, K, {n}), got {tuple(goals.shape)}")
        self.goals = goals
        self.goals_internal = self._internal(goals)
        self.selector.set_goals(self.goals_internal)

    def _sample(self) -> None:
        p, gd = self.params, self.goal_directed.unsqueeze(-1)
        q_home = self.plant.home.to(self.q_cmd).expand_as(self.q_cmd)
        target, at_goal = toward(self.target, self.x_end, p.delta_psi)                  # (7.1)
        q_goal = self.g(target) + self._explore(target)                                 # (7.2)
        q_back, at_home = toward(self.q_cmd, q_home, p.delta_q)                         # (7.3)
        q_cmd = torch.where(gd, q_goal, q_back)
        self._execute_and_learn(self.g, q_cmd, target, self.psi)                        # executed q, never q*
        self.q_cmd = q_cmd
        self.target = torch.where(gd, target, self.target)
        ended = torch.where(self.goal_directed, at_goal, at_home)
        if bool(ended.any()):
            self._end_movement(ended)

    def _end_movement(self, ended: torch.Tensor) -> None:
        gd = self.goal_directed
        self._observe_reach(ended & gd)
        go_home = ended & gd & (self.rng.uniform("online3/home", self.t) < self.params.p_home)
        back = ended & ~gd                                  # homeward movement done: psi* <- psi_home
        if bool(back.any()):
            psi_home = self._internal(self.plant.home_outcome()).to(self.target)
            self.target = torch.where(back.unsqueeze(-1), psi_home.expand_as(self.target), self.target)
        self._set_goal_directed(torch.where(ended, ~go_home, gd))
        self.x_end = self._draw_goals(ended & self.goal_directed, self.x_end)
        self.movement_count += ended.long()
