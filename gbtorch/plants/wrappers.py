"""Non-stationary plants (thesis Sec. 7.4.2-7.4.3): a Plant around a Plant, composed by nesting.

Each wrapper keeps its own sample counter `samples` (a buffer, so checkpoints resume exactly). Only
`step` advances it; `forward` and `execute` read the schedule at the current count, so evaluation
never moves time. The k-th step (k = 0, 1, ...) uses the schedule value at count k.
Thesis schedules: stationary for T_(s) = 45000 samples, linear change until T = 90000.
"""
from __future__ import annotations

import torch
from torch import nn

from ..rng import TrialRNG  # a leaf module: per-trial random streams
from .base import Plant

T_START, T_END = 45000, 90000  # Sec. 7.4.2: change begins at T_(s) = 45000 and ends at T = 90000


def ramp(t: int, start: int, end: int) -> float:
    """Linear schedule 0 -> 1 between sample counts start and end, constant outside (a step if end == start)."""
    if end <= start:
        return float(t >= start)
    return min(max((t - start) / (end - start), 0.0), 1.0)


def per_trial(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Reshape per-trial parameters (B, m) to broadcast against q (B, ..., m)."""
    if q.dim() < 2 or q.shape[0] != p.shape[0]:
        raise ValueError(f"expected actions (B={p.shape[0]}, ..., m), got shape {tuple(q.shape)}")
    return p.reshape(p.shape[0], *([1] * (q.dim() - 2)), p.shape[-1]).to(q)


class PlantWrapper(Plant):
    """Base wrapper: forwards everything to `plant`; subclasses change one thing and their own schedule."""

    def __init__(self, plant: Plant):
        nn.Module.__init__(self)  # home/lower/upper are the inner plant's, exposed as properties
        self.plant = plant
        self.action_dim, self.outcome_dim = plant.action_dim, plant.outcome_dim
        self.register_buffer("samples", torch.zeros((), dtype=torch.long))

    @property
    def home(self) -> torch.Tensor:
        return self.plant.home

    @property
    def lower(self) -> torch.Tensor:
        return self.plant.lower

    @property
    def upper(self) -> torch.Tensor:
        return self.plant.upper

    @property
    def homogeneous(self) -> bool:
        return bool(getattr(self.plant, "homogeneous", False))

    @property
    def t(self) -> int:
        return int(self.samples)

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        return self.plant(q)

    def execute(self, q_cmd: torch.Tensor) -> torch.Tensor:
        return self.plant.execute(q_cmd)

    def _step(self, q_cmd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.plant.step(q_cmd)

    def step(self, q_cmd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One sample at the current count, then count + 1."""
        out = self._step(q_cmd)
        self.samples += 1
        return out

    def params(self) -> dict:
        return {}

    def describe(self) -> dict:
        return {"type": type(self).__name__, **self.params(), "plant": self.plant.describe()}


class SensorNoise(PlantWrapper):
    """Additive Gaussian sensor noise (std) on the observed outcome, the measured action, or both; step only."""

    def __init__(self, plant: Plant, std: float, seed: int = 0, trials: int = 1, on: str = "outcome"):
        super().__init__(plant)
        if on not in ("outcome", "action", "both"):
            raise ValueError(f"SensorNoise on= must be 'outcome', 'action' or 'both', got {on!r}")
        self.std, self.seed, self.trials, self.on = float(std), int(seed), int(trials), on
        self._rng = TrialRNG(self.seed, self.trials, dtype=plant.home.dtype)

    def _noise(self, stream: str, v: torch.Tensor) -> torch.Tensor:
        if v.shape[0] != self.trials:
            raise ValueError(f"SensorNoise was built for {self.trials} trials, got a batch of {v.shape[0]}")
        return self.std * self._rng.normal(stream, self.t, v.shape[1:]).to(v)

    def _step(self, q_cmd):
        q, x = self.plant.step(q_cmd)
        if self.on in ("outcome", "both"):
            x = x + self._noise("sensor_noise_x", x)
        if self.on in ("action", "both"):
            q = q + self._noise("sensor_noise_q", q)
        return q, x

    def params(self) -> dict:
        return {"std": self.std, "seed": self.seed, "trials": self.trials, "on": self.on}


def _range_plant(plant: Plant):
    """The innermost plant in a wrapper chain that has a `range_scale` buffer (a hull plant, e.g. the BHA)."""
    while plant is not None:
        if isinstance(getattr(plant, "range_scale", None), torch.Tensor):
            return plant
        plant = getattr(plant, "plant", None)
    return None


class ShrinkingRanges(PlantWrapper):
    """Narrow the given actuators' ranges linearly in time (Sec. 7.4.2: actuator 1 of segment 2, 2 of segment 3).

    "Both the minimum and maximum values are narrowed by 30%" (Sec. 7.4.2): each end moves inward by
    `fraction` of the original width, so the width shrinks to 1 − 2·fraction (0.4 at the end for 0.3).
    Measured (benchmarks/bha.py, 3 trials): with this reading learning off ends at 2.37 cm mean (max
    18 cm in one trial) vs 0.99 cm with learning on; the weaker reading (width −30% in total) barely
    binds on the goal set (1.32 vs 1.15 cm). Box plants: the clamp box narrows. Hull plants (BHA): the
    segment hull is scaled toward its bounding-box centre along those actuator axes by 1 − 2·fraction·ramp,
    and commands are projected exactly onto the scaled hull.
    """

    def __init__(self, plant: Plant, actuators=(3, 7), fraction: float = 0.3, start: int = T_START, end: int = T_END):
        super().__init__(plant)
        self.actuators = tuple(int(i) for i in actuators)
        if any(not 0 <= i < self.action_dim for i in self.actuators):
            raise ValueError(f"actuators {self.actuators} out of range for {self.action_dim} actions")
        if not 0.0 <= fraction < 0.5:
            raise ValueError(f"fraction (inward move of each end, of the width) must be in [0, 0.5), got {fraction}")
        self.fraction, self.start, self.end = float(fraction), int(start), int(end)
        self.__dict__["_hull_plant"] = _range_plant(plant)  # a plain reference, not a second submodule
        lo, hi = plant.lower[list(self.actuators)], plant.upper[list(self.actuators)]
        if self._hull_plant is None and not bool(torch.isfinite(lo).all() and torch.isfinite(hi).all()):
            raise ValueError("ShrinkingRanges needs finite lower/upper limits (or a hull plant) for its actuators")
        self._sync()

    @property
    def scale(self) -> torch.Tensor:
        """Per-actuator width factor (m,) at the current count: 1 − 2·fraction·ramp on the chosen actuators."""
        s = torch.ones(self.action_dim, dtype=self.plant.home.dtype)
        s[list(self.actuators)] = 1.0 - 2.0 * self.fraction * ramp(self.t, self.start, self.end)
        return s

    def _bounds(self):
        lo, hi = self.plant.lower, self.plant.upper
        c, h = 0.5 * (lo + hi), 0.5 * (hi - lo) * self.scale
        keep = self.scale == 1  # untouched actuators keep their (possibly infinite) limits exactly
        return torch.where(keep, lo, c - h), torch.where(keep, hi, c + h)

    @property
    def lower(self) -> torch.Tensor:
        return self._bounds()[0]

    @property
    def upper(self) -> torch.Tensor:
        return self._bounds()[1]

    def _sync(self):
        """Push the current scale into the hull plant (its buffer, so it is checkpointed with it)."""
        if self._hull_plant is not None:
            self._hull_plant.range_scale.copy_(self.scale)

    def _clamp(self, q):
        if self._hull_plant is not None:
            return q
        lo, hi = self._bounds()
        return torch.maximum(torch.minimum(q, hi.to(q)), lo.to(q))

    def execute(self, q_cmd):
        self._sync()
        return self.plant.execute(self._clamp(q_cmd))

    def _step(self, q_cmd):
        self._sync()
        return self.plant.step(self._clamp(q_cmd))

    def step(self, q_cmd):
        out = super().step(q_cmd)
        self._sync()
        return out

    def params(self) -> dict:
        return {"actuators": list(self.actuators), "fraction": self.fraction, "start": self.start, "end": self.end}


class SensorDrift(PlantWrapper):
    """Drifting length sensors, d(q) = (1 + β diag(s)) q + β o (Sec. 7.4.2), s, o ~ N(0, std²) per trial.

    As in the thesis, the learner's q are the drifted *measurements*; the true lengths are d(q):
    f'(q) = f(d(q)) and c'(q*) = d⁻¹(c(d(q*))). β ramps 0 -> 1 between start and end.
    """

    def __init__(self, plant: Plant, start: int = T_START, end: int = T_END, seed: int = 0, trials: int = 1, std: float = 0.05):
        super().__init__(plant)
        self.start, self.end, self.seed, self.trials, self.std = int(start), int(end), int(seed), int(trials), float(std)
        rng = TrialRNG(self.seed, self.trials, dtype=plant.home.dtype)
        self.register_buffer("s", self.std * rng.once_normal("drift_s", (self.action_dim,)))
        self.register_buffer("o", self.std * rng.once_normal("drift_o", (self.action_dim,)))

    @property
    def beta(self) -> float:
        return ramp(self.t, self.start, self.end)

    def drift(self, q: torch.Tensor) -> torch.Tensor:
        """d(q): measured -> true lengths."""
        b = self.beta
        return (1.0 + b * per_trial(self.s, q)) * q + b * per_trial(self.o, q)

    def undrift(self, q: torch.Tensor) -> torch.Tensor:
        """d⁻¹(q): true -> measured lengths."""
        b = self.beta
        return (q - b * per_trial(self.o, q)) / (1.0 + b * per_trial(self.s, q))

    def forward(self, q):
        return self.plant(self.drift(q))

    def execute(self, q_cmd):
        return self.undrift(self.plant.execute(self.drift(q_cmd)))

    def _step(self, q_cmd):
        q, x = self.plant.step(self.drift(q_cmd))
        return self.undrift(q), x

    def params(self) -> dict:
        return {"start": self.start, "end": self.end, "seed": self.seed, "trials": self.trials, "std": self.std}


class Growth(PlantWrapper):
    """Morphological growth (Sec. 7.4.3): size γ ramps size0 -> size1; report errors as D^X / γ (`size`).

    Homogeneous plants (BHA: lengths, radii, ranges, workspace all scale): f_γ(q) = γ f(q/γ),
    c_γ(q) = γ c(q/γ), home and limits scaled by γ. Otherwise (angles) only the outcome: f_γ = γ f.
    """

    def __init__(self, plant: Plant, start: int = T_START, end: int = T_END, size0: float = 0.5, size1: float = 1.0,
                 scale_actions: bool | None = None):
        super().__init__(plant)
        if size0 <= 0 or size1 <= 0:
            raise ValueError("growth sizes must be positive")
        self.start, self.end, self.size0, self.size1 = int(start), int(end), float(size0), float(size1)
        self.scale_actions = bool(getattr(plant, "homogeneous", False)) if scale_actions is None else bool(scale_actions)

    @property
    def size(self) -> float:
        """γ at the current count."""
        return self.size0 + (self.size1 - self.size0) * ramp(self.t, self.start, self.end)

    def _a(self) -> float:
        return self.size if self.scale_actions else 1.0

    @property
    def home(self):
        return self._a() * self.plant.home

    @property
    def lower(self):
        return self._a() * self.plant.lower

    @property
    def upper(self):
        return self._a() * self.plant.upper

    def forward(self, q):
        return self.size * self.plant(q / self._a())

    def execute(self, q_cmd):
        a = self._a()
        return a * self.plant.execute(q_cmd / a)

    def _step(self, q_cmd):
        a, g = self._a(), self.size
        q, x = self.plant.step(q_cmd / a)
        return a * q, g * x

    def params(self) -> dict:
        return {"start": self.start, "end": self.end, "size0": self.size0, "size1": self.size1,
                "scale_actions": self.scale_actions}
