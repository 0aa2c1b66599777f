"""Online goal babbling (thesis Algorithm 2, Sec. 6.2): B independent trials advance in lock-step.

Each sample: target x*_t on a linear path between goals (6.3) or a linear homeward path in action
space (6.7); action q_t = g(x*_t) + E_t(x*_t) (6.2); executed q_t and outcome x_t from the plant;
weight w_t (6.4-6.6); one online learner step on (x_t, q_t, w_t); random-walk step of E (6.11).
After a goal-directed movement the next goes home with probability p_home; after home, the next
movement starts from x_home. Samples with non-finite q or x from the plant get weight 0, are never
shown to the learner, and are counted in `skipped`.

Modified online goal babbling (Algorithm 3, Sec. 7.2), selected by `OnlineParams.delta_psi`: goal
paths with homogeneous step length delta_psi toward the end-point (7.1), homeward paths with step
delta_q in action space from the last command (7.3); a movement ends (per trial) with the step that
lands on its end-point. Learning always uses the executed q. If the learner has internal coordinates
(`learner.internal` and `learner.inner`, see babbling/internal.py), goals, paths, observations,
weights and learning are all in those coordinates; evaluation stays cartesian through the wrapper.
`OnlineParams.bha()` gives Table 7.2's values.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch

from ..learners.base import Learner
from ..rng import TrialRNG
from .perturbation import LinearPerturbation
from .weights import goal_babbling_weight


class LearnerDiverged(ValueError):
    """The inverse model itself produced NaN/inf actions (not the plant's sensors): learning has diverged."""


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
    delta_psi: float | None = None  # Alg. 3 goal step length (7.1); None: Alg. 2's L-step paths
    delta_q: float | None = None    # Alg. 3 home step length in action space (7.3); needs delta_psi

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def homogeneous(self) -> bool:
        """True for Algorithm 3's homogeneous-velocity paths."""
        return self.delta_psi is not None

    @classmethod
    def bha(cls, **overrides) -> "OnlineParams":
        """Table 7.2 (Sec. 7.3): delta_psi 0.01, delta_q 0.002 m, p_home 0.1, sigma^A 0.0025, sigma^b 0.005,
        sigma_Delta = 0.1 sigma each, eta 0.05 (LLM radius d = 0.1 is the learner's)."""
        kw = dict(p_home=0.1, sigma=0.0025, sigma_delta=0.00025, sigma_b=0.005, sigma_delta_b=0.0005, lr=0.05,
                  delta_psi=0.01, delta_q=0.002)
        kw.update(overrides)
        return cls(**kw)


class OnlineGoalBabbling:
    """The loop's explicit state for B trials; `sample()` advances every trial by one sample."""

    def __init__(self, plant, learner, goals: torch.Tensor, params: OnlineParams | None = None,
                 seed: int = 0, trials: int | list[int] | None = None):
        if not isinstance(learner, Learner):
            raise TypeError(f"the learner must be a gbtorch Learner, got {type(learner).__name__}; wrap a single-trial "
                            "network as gbtorch.learners.Ensemble(net, trials, ...)")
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
        self.goal_directed = torch.ones(B, dtype=torch.bool, device=device)
        self.x_start = self.x_home.expand(B, n).clone()                 # x*_(e)
        self.q_start = home.expand(B, m).clone()                        # q_(e)
        self.x_prev = self.x_home.expand(B, n).clone()
        self.q_prev = home.expand(B, m).clone()
        self.xs_prev = self.x_home.expand(B, n).clone()
        self.x_end = self._draw_goals(torch.ones(B, dtype=torch.bool, device=device))
        if p.homogeneous:
            self._init_alg3(learner)

    @property
    def trials(self) -> int:
        return self.rng.trials

    @property
    def movements(self) -> int:
        """Completed movements r (goal-directed and homeward; lock-step, so the same for all trials).
        Algorithm 3: nominal movements t // L (its paths have their own lengths; the actual per-trial
        counts are `movement_count`), so schedules in movements mean samples everywhere."""
        return self.t // self.params.L

    def _draw_goals(self, where: torch.Tensor, current=None, goals=None, stream: str = "online/goal") -> torch.Tensor:
        """A uniformly drawn goal per trial where `where` (else `current`); goals (K, n) or (B, K, n), default
        the loop's. Alg. 3 draws from its internal-coordinate goals on its own stream."""
        goals = self.goals if goals is None else goals
        u = self.rng.uniform(stream, self.t)
        K = goals.shape[-2]
        k = (u * K).long().clamp_max(K - 1)
        new = goals[k] if goals.dim() == 2 else goals[torch.arange(goals.shape[0], device=k.device), k]
        return new if current is None else torch.where(where.unsqueeze(-1), new, current)

    def sample(self) -> None:
        """One sample of Algorithm 2 (or 3, see OnlineParams.delta_psi) for every trial (without autograd)."""
        if torch.is_grad_enabled():                       # cheaper than a no_grad decorator on every call
            with torch.no_grad():
                return self._sample()
        return self._sample()

    def _sample(self) -> None:
        if self._alg3:
            return self._sample_alg3()
        L = self.params.L
        frac = (self.t % L + 1) / L                       # lock-step: l / L is the same for every trial
        home = self._homeward                             # None: no trial homeward; True: all; else a mask
        # (6.3) as torch.lerp, exact at both ends: a goal drawn twice gives a zero intended step (w_dir = 1),
        # not rounding noise whose direction would set w_dir at random
        xs = torch.lerp(self.x_start, self.x_end, frac)
        if home is not True:
            q_cmd = self.learner(xs) + self.perturbation(xs)                          # (6.2)
        if home is not None:
            q_back = torch.lerp(self.q_start, self.q_home, frac)                      # (6.7)
            q_cmd = q_back if home is True else torch.where(home.unsqueeze(-1), q_back, q_cmd)
        q = self._execute_and_learn(self.learner, q_cmd, xs)
        if frac >= 1:                                     # every trial ends its movement now
            self._end_movement(q)

    def _execute_and_learn(self, g, q_cmd: torch.Tensor, target: torch.Tensor, observe=None) -> torch.Tensor:
        """Shared by Alg. 2 and 3: execute q_cmd, observe x (optionally mapped by `observe`), weight the
        sample (6.4-6.6; virtual goal x* = x on homeward movements), one learner step on the executed q,
        one step of the perturbation walk (6.11). Returns the executed q."""
        q, x = self.plant.step(q_cmd)
        if observe is not None:
            x = observe(x)
        ok = None
        if not math.isfinite((x.sum() + q.sum()).item()):       # rare: find and skip the bad trials
            bad_cmd = ~torch.isfinite(q_cmd).all(-1)
            if bool(bad_cmd.any()):
                trials = [self.rng.trial_ids[i] for i in bad_cmd.nonzero().squeeze(1).tolist()]
                raise LearnerDiverged(f"the learner produced non-finite actions for trial(s) {trials[:10]} at sample "
                                      f"{self.t}: it diverged; lower the learning rate (now {self.params.lr})")
            ok = torch.isfinite(x).all(-1) & torch.isfinite(q).all(-1)
            self.skipped += int((~ok).sum())
            x = torch.where(ok.unsqueeze(-1), x, self.x_prev)
            q = torch.where(ok.unsqueeze(-1), q, self.q_prev)
        gd = None if self._homeward is None else self.goal_directed
        xs_eff = target if gd is None else torch.where(gd.unsqueeze(-1), target, x)
        w = goal_babbling_weight(xs_eff - self.xs_prev, x - self.x_prev, q - self.q_prev, gd)
        if ok is not None:
            w = w * ok
        g.learn(x, q, w, self.params.lr)
        self.perturbation.step(self.t)
        self.x_prev, self.q_prev, self.xs_prev = x, q, xs_eff
        self.t += 1
        return q

    @property
    def _homeward(self):
        """None if every trial is goal-directed, True if every trial goes home, else the (B,) homeward mask."""
        if self._home_cache is None or self._home_cache[0] is not self.goal_directed:
            gd = self.goal_directed
            self._home_cache = (gd, None if bool(gd.all()) else True if not bool(gd.any()) else ~gd)
        return self._home_cache[1]

    _home_cache = None

    def _end_movement(self, q: torch.Tensor) -> None:
        gd = self.goal_directed
        go_home = gd & (self.rng.uniform("online/home", self.t) < self.params.p_home)
        # goal-directed just ended: start at its end-point; homeward just ended: start at x_home
        self.x_start = torch.where(gd.unsqueeze(-1), self.x_end, self.x_home.expand_as(self.x_end))
        self.q_start = torch.where(gd.unsqueeze(-1), q, self.q_home.expand_as(q))
        self.goal_directed = ~go_home
        self.x_end = self._draw_goals(self.goal_directed, self.x_end)

    def run_movements(self, movements: int) -> None:
        """Advance every trial by `movements` movements (Algorithm 3: movements * L samples)."""
        self.run_samples(int(movements) * self.params.L)

    def run_samples(self, samples: int) -> None:
        """Advance every trial by `samples` samples."""
        with torch.no_grad():
            for _ in range(int(samples)):
                self._sample()

    # -- Algorithm 3 (Sec. 7.2) ------------------------------------------------------------------------
    _alg3 = False

    def _init_alg3(self, learner) -> None:
        p = self.params
        if p.delta_q is None or not p.delta_psi > 0 or not p.delta_q > 0:
            raise ValueError(f"Algorithm 3 needs positive delta_psi and delta_q, got {p.delta_psi}, {p.delta_q}")
        self._alg3 = True
        internal = getattr(learner, "internal", None)
        self.g = learner.inner if internal is not None else learner     # the model that is learned
        self.to_internal = internal if internal is not None else (lambda x: x)
        B, n, m = self.trials, self.plant.outcome_dim, self.plant.action_dim
        dev = self.q_home.device
        self.goals_internal = self.to_internal(self.goals)
        self.movement_count = torch.zeros(B, dtype=torch.long, device=dev)
        psi_home = self.to_internal(self.x_home).expand(B, n)
        self.target = psi_home.clone()                                  # psi*_t, the last goal
        self.q_cmd = self.q_home.expand(B, m).clone()                  # q*_t, the last command
        self.x_prev = psi_home.clone()                                  # psi_{t-1} observed (internal)
        self.q_prev = self.q_home.expand(B, m).clone()                 # q_{t-1} executed
        self.xs_prev = psi_home.clone()                                 # psi*_{t-1} (virtual at home)
        self.x_end = self._draw_end(torch.ones(B, dtype=torch.bool, device=dev), self.target)

    def set_goals(self, goals: torch.Tensor) -> None:
        """Algorithm 3: replace the goal set, (K, n) for all trials or (B, K, n) one per trial (e.g. goals that
        scale with a growing robot); the current movements keep their end-points."""
        if not self._alg3:
            raise ValueError("set_goals is for Algorithm 3 (OnlineParams.delta_psi); Alg. 2 keeps its goals")
        goals = torch.as_tensor(goals, dtype=self.goals.dtype, device=self.goals.device)
        n = self.plant.outcome_dim
        if goals.shape[-1] != n or goals.dim() not in (2, 3) or (goals.dim() == 3 and goals.shape[0] != self.trials):
            raise ValueError(f"goals must be (K, {n}) or ({self.trials}, K, {n}), got {tuple(goals.shape)}")
        self.goals = goals
        self.goals_internal = self.to_internal(goals)

    def _draw_end(self, where: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        return self._draw_goals(where, current, self.goals_internal, "online3/goal")

    @staticmethod
    def _toward(a: torch.Tensor, b: torch.Tensor, step: float):
        """(7.1)/(7.3): a + step (b − a)/||b − a||, or b itself (and arrived) where ||b − a|| <= step."""
        d = b - a
        dist = d.norm(dim=-1, keepdim=True)
        arrived = dist <= step
        nxt = a + (step / dist.clamp_min(torch.finfo(a.dtype).tiny)) * d
        return torch.where(arrived, b, nxt), arrived.squeeze(-1)

    def _sample_alg3(self) -> None:
        p = self.params
        gd = self.goal_directed
        q_home = self.plant.home.to(self.q_cmd)                          # follows the plant (Growth scales it)
        target, at_goal = self._toward(self.target, self.x_end, p.delta_psi)             # (7.1)
        q_goal = self.g(target) + self.perturbation(target)                              # (7.2)
        q_back, at_home = self._toward(self.q_cmd, q_home.expand_as(self.q_cmd), p.delta_q)  # (7.3)
        q_cmd = torch.where(gd.unsqueeze(-1), q_goal, q_back)
        self._execute_and_learn(self.g, q_cmd, target, self.to_internal)                 # executed q, never q*
        self.q_cmd = q_cmd
        self.target = torch.where(gd.unsqueeze(-1), target, self.target)
        ended = torch.where(gd, at_goal, at_home)
        if bool(ended.any()):
            self._end_movement_alg3(ended)

    def _end_movement_alg3(self, ended: torch.Tensor) -> None:
        gd = self.goal_directed
        go_home = ended & gd & (self.rng.uniform("online3/home", self.t) < self.params.p_home)
        back = ended & ~gd                                  # homeward movement done: psi* <- psi_home
        if bool(back.any()):
            psi_home = self.to_internal(self.plant.home_outcome()).to(self.target)
            self.target = torch.where(back.unsqueeze(-1), psi_home.expand_as(self.target), self.target)
        self.goal_directed = torch.where(ended, ~go_home, gd)
        self.x_end = self._draw_end(ended & self.goal_directed, self.x_end)
        self.movement_count += ended.long()

    # -- checkpoint state -------------------------------------------------------------------------
    _STATE = ("goal_directed", "x_start", "q_start", "x_end", "x_prev", "q_prev", "xs_prev")

    _STATE3 = ("movement_count", "goal_directed", "target", "q_cmd", "x_end", "x_prev", "q_prev", "xs_prev")

    def _state_keys(self):
        return self._STATE3 if self._alg3 else self._STATE

    def state_dict(self) -> dict:
        return {"t": self.t, "skipped": self.skipped, "seed": self.rng.seed, "trial_ids": list(self.rng.trial_ids),
                "perturbation": self.perturbation.state_dict(),
                **{k: getattr(self, k).clone() for k in self._state_keys()}}

    def load_state_dict(self, state: dict) -> None:
        self.t, self.skipped = int(state["t"]), int(state["skipped"])
        self.perturbation.load_state_dict(state["perturbation"])
        for k in self._state_keys():
            setattr(self, k, state[k].to(getattr(self, k).device))
