"""Parameters of the online loops: Algorithm 2's (ch. 6 defaults) and Algorithm 3's, which adds the step lengths."""
from __future__ import annotations

from dataclasses import asdict, dataclass

from .selection import SELECTORS


@dataclass
class OnlineParams:
    """Algorithm 2's parameters; defaults are the thesis's ch. 6 values (Sec. 6.2-6.3), and re-exploration."""

    L: int = 25                 # samples per movement (6.3)
    p_home: float = 0.1         # probability of a homeward movement (Sec. 6.2.1)
    sigma: float = 0.05         # perturbation amplitude of A (6.9)
    sigma_delta: float = 0.005  # random-walk step of A (6.10)
    sigma_b: float | None = None        # amplitude of b; None: = sigma (Table 7.2 separates them)
    sigma_delta_b: float | None = None  # walk step of b; None: = sigma_delta
    lr: float = 0.1             # learning rate eta (Sec. 6.2.3)
    goal_selection: str = "random"  # which goal next (selection.py); random: uniform, as the thesis
    # [choice] re-exploration (issue 24; not in the thesis): E's amplitude jumps to explore_gain x at movement
    # explore_from and falls back linearly to 1 x by explore_until (exploration_at). 5 x from 100 to 1500: planar 5
    # trials > 1 cm held-out 14 -> 0 of 100, S90 at m = 50 249 -> 203 (README, issue 24); explore_gain = 1 is the
    # thesis's loop
    explore_gain: float = 5.0
    explore_from: int = 100
    explore_until: int = 1500

    homogeneous = False         # not a field: Algorithm 2's L-step paths

    def __post_init__(self):
        if self.goal_selection not in SELECTORS:
            raise ValueError(f"unknown goal selection {self.goal_selection!r}; known: {', '.join(SELECTORS)}")
        if not self.explore_gain > 0 or not 0 <= self.explore_from < self.explore_until:
            raise ValueError(f"re-exploration needs explore_gain > 0 and 0 <= explore_from < explore_until, got "
                             f"{self.explore_gain}, {self.explore_from}, {self.explore_until}")

    def exploration_at(self, movements: int) -> float:
        """The factor on E_t (6.8) after `movements` movements: 1 before explore_from, explore_gain at it, then
        linearly back to 1 at explore_until (a trial that locked into a poor posture branch while bootstrapping
        gets a wide search for a better one, and the late samples are as precise as the thesis's)."""
        g, a, b = self.explore_gain, self.explore_from, self.explore_until
        if g == 1.0 or not a <= movements < b:
            return 1.0
        return 1.0 + (g - 1.0) * (b - movements) / (b - a)

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def bha(cls, **overrides) -> ModifiedParams:
        """Table 7.2 (Sec. 7.3), Algorithm 3's parameters: delta_psi 0.01, delta_q 0.002 m, p_home 0.1,
        sigma^A 0.0025, sigma^b 0.005, sigma_Delta = 0.1 sigma each, eta 0.05 (LLM radius d = 0.1 is the learner's)."""
        kw = dict(p_home=0.1, sigma=0.0025, sigma_delta=0.00025, sigma_b=0.005, sigma_delta_b=0.0005, lr=0.05,
                  delta_psi=0.01, delta_q=0.002)
        kw.update(overrides)
        return ModifiedParams(**kw)


@dataclass
class ModifiedParams(OnlineParams):
    """Algorithm 3's parameters (Sec. 7.2): Algorithm 2's plus the homogeneous step lengths. L only converts
    schedules in movements to samples (a movement counts as L samples)."""

    delta_psi: float | None = None  # goal step length (7.1)
    delta_q: float | None = None    # home step length in action space (7.3)
    explore_gain: float = 1.0       # no re-exploration: not measured on Algorithm 3 (issue 24 measured Algorithm 2)

    homogeneous = True

    def __post_init__(self):
        super().__post_init__()
        if self.delta_psi is None or self.delta_q is None or not (self.delta_psi > 0 and self.delta_q > 0):
            raise ValueError(f"Algorithm 3 needs positive delta_psi and delta_q, got {self.delta_psi}, {self.delta_q}")


def params_from_dict(d: dict) -> OnlineParams:
    """OnlineParams, or ModifiedParams where the dict has a step length (delta_psi or delta_q not None); reads
    `as_dict()` output and checkpoints written before the split (Alg. 2's with delta_psi = delta_q = None)."""
    steps = {k: d.get(k) for k in ("delta_psi", "delta_q")}
    rest = {k: v for k, v in d.items() if k not in steps}
    if all(v is None for v in steps.values()):
        return OnlineParams(**rest)
    return ModifiedParams(**rest, **steps)
