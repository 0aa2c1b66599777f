"""Algorithm 2 with the LLM under torch.compile (issue 13): opt-in speed, the same formulas as the eager loop.

`compile_loop(loop)` makes the loop run its samples through compiled graphs with static shapes:
- a plant without Python-side state (PlanarArm, the fused UrdfPlant) goes inside the graph, and one call
  runs BLOCK consecutive samples of a movement (BLOCK the largest divisor of L up to 5), which spreads the
  fixed cost of a compiled call (~60-100 us on CPU) over several samples;
- any other plant (wrappers, noise, the BHA) stays eager between two graphs per sample: `_command`
  (path point 6.3 / 6.7, action g(x*) + A x* + b 6.2) and `_learn` (non-finite check, weight 6.4-6.6, LLM
  step with branchless unit insertion, walk step 6.11).
Goals are drawn at movement ends by the eager loop (`_end_movement`). LLM capacity grows outside the graph
(one recompile per doubling). Non-finite samples are skipped in the graph as in the eager loop (weight 0,
never shown to the learner, counted in `skipped`); a non-finite command raises LearnerDiverged at the end of
the movement or of `run_samples` (one sync there, none per sample). Numbers agree with the eager loop to float
rounding, not bit for bit (tests/test_compiled.py); the eager loop stays the default and the reference.
"""
from __future__ import annotations

import copy
import warnings

import torch

from ..learners import llm_step
from ..learners.llm import LocallyLinearMap
from ..plants.planar import PlanarArm
from ..plants.urdf import UrdfPlant
from ..rng import CHUNK
from .online import OnlineGoalBabbling
from .weights import goal_babbling_weight

BLOCK = 5            # samples per compiled call at most (compile time grows with it: ~1 min for 5 on a loaded core)
OPTIONS = {"cpp_wrapper": True}      # inductor's C++ wrapper: measured 25-40% less fixed cost per call than Python's
RECOMPILES = 64      # graphs per compiled function in one process: each (B, m, capacity, dtype, rule) is one, and
                     # dynamo's default limit of 8 is reached by a process that runs several loops (tests, sweeps)


def _command(x_start, x_end, q_start, home, frac, gd, ab, gain, PT, W, o, d: float):
    """x*_t on the movement's path and the command q_t: g(x*) + gain (A x* + b) (6.2) goal-directed, (6.7)
    homeward; gain (0-dim) is the re-exploration factor (OnlineParams.exploration_at)."""
    xs = torch.lerp(x_start, x_end, frac)
    n = xs.shape[1]
    e = ab[..., n] + ab[..., 0] * xs[:, 0:1]
    for i in range(1, n):
        e = e + ab[..., i] * xs[:, i:i + 1]
    q_cmd = torch.where(gd.unsqueeze(-1), llm_step.forward(xs, PT, W, o, d) + e * gain, torch.lerp(q_start, home, frac))
    return xs, q_cmd


def _learn(q_cmd, q, x, xs, gd, x_prev, q_prev, xs_prev, noise, sigma_delta, norm, ab, P, PT, W, o, count, resp,
           skipped, diverged, lr, d: float, rule: str):
    """Everything after the plant for one sample, writing the LLM, the walk and the counters in place;
    returns the sample's (x, q, x*) as the loop keeps them (x* = x on homeward movements)."""
    ok = torch.isfinite(x).all(-1) & torch.isfinite(q).all(-1)
    diverged.logical_or_(~torch.isfinite(q_cmd).all(-1))
    skipped.add_((~ok).sum())
    x = torch.where(ok.unsqueeze(-1), x, x_prev)
    q = torch.where(ok.unsqueeze(-1), q, q_prev)
    xs_eff = torch.where(gd.unsqueeze(-1), xs, x)
    w = goal_babbling_weight(xs_eff - xs_prev, x - x_prev, q - q_prev, gd) * ok
    PT2, W2, o2, count2, resp2 = llm_step.learn(x, q, w, lr, PT, W, o, count, resp, d, rule)
    PT.copy_(PT2)
    P.copy_(PT2.transpose(1, 2))
    W.copy_(W2)
    o.copy_(o2)
    count.copy_(count2)
    if resp is not None:
        resp.copy_(resp2)
    ab.copy_((ab + noise * sigma_delta) * norm)                       # (6.10), (6.11)
    return x, q, xs_eff


def _samples(plant, x_start, x_end, q_start, fracs, gd, x_prev, q_prev, xs_prev, noise, gain, sigma_delta, norm, ab, P, PT,
             W, o, count, resp, skipped, diverged, lr, d: float, rule: str):
    """len(fracs) consecutive samples of one movement with the plant inside the graph; noise (B, S, m, n+1)."""
    for s in range(fracs.shape[0]):
        xs, q_cmd = _command(x_start, x_end, q_start, plant.home, fracs[s], gd, ab, gain, PT, W, o, d)
        q, x = plant.step(q_cmd)
        x_prev, q_prev, xs_prev = _learn(q_cmd, q, x, xs, gd, x_prev, q_prev, xs_prev, noise[:, s], sigma_delta, norm,
                                         ab, P, PT, W, o, count, resp, skipped, diverged, lr, d, rule)
    return x_prev, q_prev, xs_prev


def traceable(plant) -> bool:
    """Whether the plant can go inside the graph: a pure function of the command, no Python-side state."""
    return type(plant) is PlanarArm or (type(plant) is UrdfPlant and plant.backend == "fused")


def supported(loop) -> str:
    """Why the loop cannot be compiled ("" when it can): Algorithm 2 with the LocallyLinearMap learner only."""
    if type(loop) is not OnlineGoalBabbling:
        return f"compile supports Algorithm 2 (OnlineGoalBabbling), got {type(loop).__name__}"
    if type(loop.learner) is not LocallyLinearMap:
        return f"compile supports the LocallyLinearMap learner (llm), got {type(loop.learner).__name__}"
    return ""


class CompiledSteps:
    """The compiled samples of one OnlineGoalBabbling loop (installed by `compile_loop`)."""

    def __init__(self, loop: OnlineGoalBabbling, options: dict | None = None):
        why = supported(loop)
        if why:
            raise TypeError(f"{why}; run it eager")
        self.loop = loop
        torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, RECOMPILES)
        kw = {"dynamic": False, "fullgraph": True, "options": {**OPTIONS, **(options or {})}}
        L, dt, dev = loop.params.L, loop.x_prev.dtype, loop.x_prev.device
        self.fused = traceable(loop.plant)
        self.block = max(s for s in range(1, BLOCK + 1) if L % s == 0) if self.fused else 1
        if self.fused:
            _ = loop.plant.has_limits                             # computed once, eagerly (a bool of a tensor)
            self._run = torch.compile(_samples, **kw)
        else:
            self._cmd, self._learn = torch.compile(_command, **kw), torch.compile(_learn, **kw)
        S = self.block
        self._fracs = [torch.arange(l + 1, l + S + 1, dtype=dt, device=dev) / L for l in range(0, L, S)]   # l / L
        self._skipped = torch.zeros((), dtype=torch.long, device=dev)
        self._diverged = torch.zeros(loop.trials, dtype=torch.bool, device=dev)
        self._pt = None
        self._count_bound = -1                                   # an upper bound of learner.count.max(); -1: unknown
        self.eager = False                                       # True once a (re)compile failed: eager from then on

    def _PT(self) -> torch.Tensor:
        """The prototypes as (B, n, K), units innermost, kept by the graph; rebuilt when the learner's prototype
        tensor was replaced or written outside it (growth, an eager sample, a checkpoint load)."""
        P = self.loop.learner.prototypes
        if self._pt is None or self._pt[0] is not P or self._pt[1] != P._version:
            self._pt = [P, P._version, P.transpose(1, 2).contiguous()]
        return self._pt[2]

    def _ensure_capacity(self, samples: int) -> None:
        """A free slot for every unit the next `samples` samples may insert (one per trial and sample)."""
        g = self.loop.learner
        if self._count_bound + samples > g.capacity:
            self._count_bound = int(g.count.max())
            if self._count_bound + samples > g.capacity:
                g._grow_capacity(self._count_bound + samples)

    def _noise(self, S: int) -> torch.Tensor:
        """The walk's normals of samples t .. t+S-1, (B, S, m, n+1) (two chunks where they straddle one's end)."""
        lp, pert = self.loop, self.loop.perturbation
        shape = (pert.m, pert.n + 1)
        block, off = lp.rng.chunk("perturbation/walk", "normal", lp.t, shape)
        if off + S <= CHUNK:
            return block[:, off:off + S].contiguous()             # one stride for every call (no recompile)
        head = block[:, off:]
        tail = lp.rng.chunk("perturbation/walk", "normal", lp.t + head.shape[1], shape)[0][:, :S - head.shape[1]]
        return torch.cat((head, tail), 1)

    def _flush(self) -> None:
        """The one sync per movement: count the skipped samples, raise if a command was non-finite."""
        lp = self.loop
        lp.skipped += int(self._skipped)
        self._skipped.zero_()
        if bool(self._diverged.any()):
            err = lp.diverged(self._diverged, "before")
            self._diverged.zero_()
            raise err

    def _step(self) -> None:
        """self.block samples (one compiled call, or the two graphs around an eager plant when block is 1)."""
        lp, g, pert = self.loop, self.loop.learner, self.loop.perturbation
        S, L = self.block, lp.params.L
        self._ensure_capacity(S)
        noise = self._noise(S)
        fracs = self._fracs[(lp.t % L) // S]
        state = (pert.sigma_delta, pert.norm, pert.ab, g.prototypes, self._PT(), g.W.detach(), g.o.detach(), g.count,
                 getattr(g, "resp", None), self._skipped, self._diverged, lp.params.lr, g.radius, g.rule)
        gain = torch.tensor(lp.params.exploration_at(lp.movements), dtype=pert.ab.dtype, device=pert.ab.device)
        if self.fused:
            x, q, xs = self._run(lp.plant, lp.x_start, lp.x_end, lp.q_start, fracs, lp.goal_directed, lp.x_prev,
                                 lp.q_prev, lp.xs_prev, noise, gain, *state)
        else:
            xs, q_cmd = self._cmd(lp.x_start, lp.x_end, lp.q_start, lp.plant.home, fracs[0], lp.goal_directed, pert.ab,
                                  gain, state[4], state[5], state[6], g.radius)
            q, x = lp.plant.step(q_cmd)
            x, q, xs = self._learn(q_cmd, q, x, xs, lp.goal_directed, lp.x_prev, lp.q_prev, lp.xs_prev, noise[:, 0],
                                   *state)
        self._pt[1] = g.prototypes._version                       # the graph wrote P and PT together
        self._count_bound += S
        lp.x_prev, lp.q_prev, lp.xs_prev = x, q, xs
        lp.t += S
        if lp.t % L == 0:                                         # every trial ends its movement now
            self._flush()
            lp._end_movement(q)

    def run_samples(self, samples: int) -> None:
        """The loop's run_samples: blocks of self.block samples where the movement allows, eager samples else."""
        lp, left = self.loop, int(samples)
        try:
            with torch.no_grad():
                while left > 0:
                    if not self.eager and lp.t % self.block == 0 and left >= self.block:
                        try:
                            self._step()
                        except torch._dynamo.exc.FailOnRecompileLimitHit as e:     # raised before the graph ran
                            warnings.warn(f"torch.compile cannot build another graph ({e}); the loop goes on eager",
                                          stacklevel=2)
                            self.eager = True
                            continue
                        left -= self.block
                    else:                                         # a partial block: the eager step (same formulas)
                        OnlineGoalBabbling._sample(lp)
                        self._count_bound += 1
                        left -= 1
        finally:
            self._flush()


def compile_loop(loop: OnlineGoalBabbling, options: dict | None = None) -> OnlineGoalBabbling:
    """Make `loop.run_samples` / `run_movements` use CompiledSteps (same loop object, state and checkpoints;
    `loop.sample()` stays the eager step). Compiles now, on a copy of the loop (about 0.5-1 min per graph on
    a loaded CPU; inductor caches it on disk for the next process with the same shapes). Falls back to the
    eager loop with a warning where torch.compile cannot build (e.g. no C++ compiler)."""
    steps = CompiledSteps(loop, options)
    try:
        trial = copy.deepcopy(loop)
        CompiledSteps(trial, options).run_samples(steps.block)
    except Exception as e:  # noqa: BLE001 - any backend failure means: stay eager
        warnings.warn(f"torch.compile failed ({type(e).__name__}: {str(e)[:300]}); the loop runs eager", stacklevel=2)
        return loop
    loop.run_samples = steps.run_samples
    loop.compiled = steps
    return loop
