"""Online goal babbling (thesis Algorithm 2, Sec. 6.2), and `make_loop`, which builds Algorithm 2 or 3 from the params.

Each sample: target x*_t on a linear path between goals (6.3) or a linear homeward path in action
space (6.7); action q_t = g(x*_t) + E_t(x*_t) (6.2); executed q_t and outcome x_t from the plant;
weight w_t (6.4-6.6); one online learner step on (x_t, q_t, w_t); random-walk step of E (6.11)
(the shared step: loop.py). Movements have L samples, so the B trials stay in lock-step. After a
goal-directed movement the next goes home with probability p_home; after home, the next movement
starts from x_home. The goal selector (`params.goal_selection`, selection.py; uniform as the thesis by
default) picks the end-points. Paths live in the observed coordinates; a learner in internal
coordinates maps them itself. Algorithm 3 (ModifiedParams, e.g. `OnlineParams.bha()`): modified.py.
With the LLM's fused kernel (the run default with numba) a sample runs as two numba passes around the
plant (fused.py), the same formulas.
"""
from __future__ import annotations

import torch

from . import fused
from .loop import GoalBabblingLoop, LearnerDiverged
from .modified import ModifiedGoalBabbling
from .params import ModifiedParams, OnlineParams, params_from_dict

__all__ = ["LearnerDiverged", "ModifiedGoalBabbling", "ModifiedParams", "OnlineGoalBabbling", "OnlineParams",
           "make_loop", "params_from_dict"]


class OnlineGoalBabbling(GoalBabblingLoop):
    """Algorithm 2 for B trials; `sample()` advances every trial by one sample."""

    _STATE = ("goal_directed", "x_start", "q_start", "x_end", "x_prev", "q_prev", "xs_prev")
    _GOAL_STREAM = "online/goal"

    def __init__(self, plant, learner, goals: torch.Tensor, params: OnlineParams | None = None,
                 seed: int = 0, trials: int | list[int] | None = None):
        params = OnlineParams() if params is None else params
        if params.homogeneous:
            raise TypeError("OnlineGoalBabbling is Algorithm 2; for Algorithm 3's ModifiedParams use "
                            "make_loop(...) or ModifiedGoalBabbling(...)")
        super().__init__(plant, learner, goals, params, seed, trials)
        B, n, m = self.trials, plant.outcome_dim, plant.action_dim
        x_home, q_home = plant.home_outcome(), plant.home
        self.x_start = x_home.expand(B, n).clone()                     # x*_(e), where the movement starts
        self.q_start = q_home.expand(B, m).clone()                     # q_(e)
        self.x_prev = x_home.expand(B, n).clone()                      # x_{t-1}
        self.q_prev = q_home.expand(B, m).clone()                      # q_{t-1}
        self.xs_prev = x_home.expand(B, n).clone()                     # x*_{t-1}
        self._start_selection(self.goals)
        self.x_end = self._draw_goals(self.goal_directed, self.x_start)

    def _sample(self) -> None:
        if type(self) is OnlineGoalBabbling and fused.usable(self):    # the LLM's fused kernel: the same sample in
            return fused.sample(self)                                  # two numba passes (a subclass runs its own)
        L = self.params.L
        frac = (self.t % L + 1) / L                       # lock-step: l / L is the same for every trial
        # (6.3) as torch.lerp, exact at both ends: a goal drawn twice gives a zero intended step (w_dir = 1),
        # not rounding noise whose direction would set w_dir at random
        xs = torch.lerp(self.x_start, self.x_end, frac)
        q_cmd = self._per_trial(lambda: self.learner(xs) + self._explore(xs),                # (6.2)
                                lambda: torch.lerp(self.q_start, self.plant.home, frac))      # (6.7)
        q = self._execute_and_learn(self.learner, q_cmd, xs)
        if frac >= 1:                                     # every trial ends its movement now
            self._end_movement(q)

    def _end_movement(self, q: torch.Tensor) -> None:
        self._observe_reach(self.goal_directed)
        gd = self.goal_directed.unsqueeze(-1)
        go_home = self.goal_directed & (self.rng.uniform("online/home", self.t) < self.params.p_home)
        # goal-directed just ended: start at its end-point; homeward just ended: start at x_home
        x_home, q_home = self.plant.home_outcome(), self.plant.home
        self.x_start = torch.where(gd, self.x_end, x_home.expand_as(self.x_end))
        self.q_start = torch.where(gd, q, q_home.expand_as(q))
        self._set_goal_directed(~go_home)
        self.x_end = self._draw_goals(self.goal_directed, self.x_end)


def make_loop(plant, learner, goals: torch.Tensor, params: OnlineParams | None = None, seed: int = 0,
              trials: int | list[int] | None = None) -> GoalBabblingLoop:
    """The online loop the params ask for: Algorithm 3 (ModifiedGoalBabbling) for ModifiedParams, else
    Algorithm 2 (OnlineGoalBabbling); params None: Algorithm 2 with the ch. 6 defaults."""
    cls = ModifiedGoalBabbling if params is not None and params.homogeneous else OnlineGoalBabbling
    return cls(plant, learner, goals, params, seed=seed, trials=trials)
