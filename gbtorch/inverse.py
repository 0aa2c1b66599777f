"""One trial of a checkpoint as a plain inverse model: `inverse_model(path, trial="best")` -> an nn.Module mapping
goals (N, n) to actions (N, m) in the robot's units, with `.metadata` saying what it is.

A learner holds B trials at once (leading dim B) and grows, caches and learns; what a user wants from a run is
one trial's map, frozen. Each learner type is sliced into a small module that computes the same function from
trial b's tensors alone, in plain tensor ops, so that it traces to TorchScript and ONNX (gbtorch.export):
- LocallyLinearMap: the trial's current units only (count[b] prototypes; the unused FAR slots add exactly 0);
- Polynomial: the trial's weight matrix on the same features;
- Ensemble (MLP, a user's network): trial b's copy of the network, q_home + s net((x - x_home) / scale);
- InternalCoordinates (Algorithm 3, Sec. 7.2): the inner trial after psi, so the model takes cartesian goals;
- any other Learner: rebuilt from its record with trials = 1 and trial b's slice of every trial-shaped tensor.
The trial is chosen by D^X over the training goals (gbtorch.evaluate.measures, the one D^X). Reads checkpoints
through gbtorch.checkpoint and gbtorch.spec; nothing below imports this module.
"""
from __future__ import annotations

import copy
import sys

import torch
from torch import nn

from . import __version__
from .checkpoint import restore
from .errors import ConfigError
from .evaluate import measures
from .learners.ensemble import Ensemble
from .learners.internal import TRANSFORMS, InternalCoordinates
from .learners.llm import LocallyLinearMap
from .learners.polynomial import Polynomial, polynomial_features
from .spec.learners import from_record, record
from .spec.plants import coords_of, portable, section_of

FORMAT = "gbtorch-inverse-model"


class LLMTrial(nn.Module):
    """g(x) = sum_k a_k(x) (W_k (x - p_k)/d + o_k), a = softmax(-||(x - p_k)/d||^2): one trial's units."""

    def __init__(self, prototypes: torch.Tensor, W: torch.Tensor, o: torch.Tensor, radius: float):
        super().__init__()
        self.register_buffer("P", prototypes.t().contiguous())      # (n, K)
        self.register_buffer("W", W.contiguous())                   # (m, n, K)
        self.register_buffer("o", o.contiguous())                   # (m, K)
        self.radius = float(radius)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = (x.unsqueeze(-1) - self.P) / self.radius                # (N, n, K)
        a = torch.softmax(-(z * z).sum(1), dim=-1)                  # (N, K)
        h = self.o + self.W[:, 0] * z[:, None, 0]                   # (N, m, K), coordinate by coordinate as llm.py
        for i in range(1, self.W.shape[1]):
            h = h + self.W[:, i] * z[:, None, i]
        return (h * a.unsqueeze(1)).sum(-1)


class PolynomialTrial(nn.Module):
    """g(x) = W^T Phi_P(x) (5.12) with one trial's W (p, m)."""

    def __init__(self, weight: torch.Tensor, degree: int):
        super().__init__()
        self.register_buffer("weight", weight.contiguous())
        self.degree = int(degree)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return polynomial_features(x, self.degree) @ self.weight


class NetTrial(nn.Module):
    """g(x) = q_home + s * net((x - x_home) / scale): one trial's copy of an Ensemble's network."""

    def __init__(self, net: nn.Module, home, x_home, input_scale: float, output_scale: float):
        super().__init__()
        self.net = net
        self.register_buffer("home", home.clone())
        self.register_buffer("x_home", x_home.clone())
        self.input_scale, self.output_scale = float(input_scale), float(output_scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.net((x - self.x_home) / self.input_scale)
        if self.output_scale != 1.0:
            y = self.output_scale * y
        return self.home + y


class InternalTrial(nn.Module):
    """g(psi(x)): a model that lives in internal coordinates, fed cartesian goals (Sec. 7.2)."""

    def __init__(self, inner: nn.Module, transform: str):
        super().__init__()
        self.inner, self.transform, self._map = inner, transform, TRANSFORMS[transform]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.inner(self._map(x))


class SingleTrial(nn.Module):
    """Any Learner rebuilt with trials = 1: g(x) = learner(x[None])[0]."""

    def __init__(self, learner: nn.Module):
        super().__init__()
        self.learner = learner

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.learner(x.unsqueeze(0)).squeeze(0)


def _net_copy(ens: Ensemble, b: int) -> nn.Module:
    net = copy.deepcopy(ens._skeleton).to_empty(device=ens.home.device)
    params, buffers = ens._stacked()
    with torch.no_grad():
        for name, p in params.items():
            net.get_parameter(name).copy_(p[b])
        for name, buf in buffers.items():
            net.get_buffer(name).copy_(buf[b])
    return net.requires_grad_(False).eval()


def _single(learner, b: int) -> nn.Module:
    """Rebuild a learner with trials = 1 and load trial b's slice of each tensor whose leading dim is the trials'."""
    rec = record(learner)
    if "trials" not in rec["args"]:
        raise ConfigError(f"the learner {rec['class']} records no 'trials' argument, so one trial cannot be taken out "
                          "of it; give it a trials constructor argument")
    one = from_record({**rec, "args": {**rec["args"], "trials": 1}}, learner_dtype(learner))
    mine, state = one.state_dict(), {}
    for k, v in learner.state_dict().items():
        want = mine.get(k)
        if torch.is_tensor(v) and want is not None and v.dim() and want.shape != v.shape \
                and v.shape[0] == learner.trials and want.shape == (1, *v.shape[1:]):
            v = v[b:b + 1]
        state[k] = v
    one.load_state_dict(state)
    return SingleTrial(one.to(learner_device(learner)))


def learner_dtype(learner) -> torch.dtype:
    return next((t.dtype for t in (*learner.parameters(), *learner.buffers()) if t.is_floating_point()), torch.float32)


def learner_device(learner) -> torch.device:
    return next((t.device for t in (*learner.parameters(), *learner.buffers())), torch.device("cpu"))


@torch.no_grad()
def trial_module(learner, b: int) -> nn.Module:
    """Trial b of a B-trial learner as a plain module (N, n) -> (N, m) computing the same function."""
    if isinstance(learner, InternalCoordinates):
        return InternalTrial(trial_module(learner.inner, b), learner.transform)
    if isinstance(learner, LocallyLinearMap):
        k = int(learner.count[b])
        return LLMTrial(learner.prototypes[b, :k], learner.W[b, ..., :k], learner.o[b, :, :k], learner.radius)
    if isinstance(learner, Polynomial):
        return PolynomialTrial(learner.weight[b].detach(), learner.degree)
    if isinstance(learner, Ensemble):
        return NetTrial(_net_copy(learner, b), learner.home, learner.x_home, learner.input_scale, learner.output_scale)
    return _single(learner, b)


class InverseModel(nn.Module):
    """goals (N, n) -> actions (N, m) in the robot's units (URDF joint units where the run learned normalised
    actions), clamped to the box of joint limits when `clamp`. `metadata`: what it is (see `metadata_of`)."""

    def __init__(self, core: nn.Module, lower, upper, clamp: bool = False, centre=None, half=None,
                 metadata: dict | None = None):
        super().__init__()
        self.core, self.clamp = core, bool(clamp)
        self.register_buffer("lower", torch.as_tensor(lower).clone())
        self.register_buffer("upper", torch.as_tensor(upper).clone())
        self.scaled = centre is not None
        if self.scaled:
            self.register_buffer("joint_centre", torch.as_tensor(centre).clone())
            self.register_buffer("joint_half", torch.as_tensor(half).clone())
        self.metadata = dict(metadata or {})

    def forward(self, goals: torch.Tensor) -> torch.Tensor:
        q = self.core(goals)
        if self.clamp:
            q = torch.minimum(torch.maximum(q, self.lower), self.upper)
        if self.scaled:
            q = self.joint_centre + self.joint_half * q
        return q


def choose_trial(dx: torch.Tensor, trial) -> tuple[int, str]:
    """(index, how it was chosen) for trial = "best" | "median" (by D^X, (B,)) | an index (int or digits)."""
    B = dx.numel()
    if isinstance(trial, str) and trial.strip().lstrip("-").isdigit():
        trial = int(trial)
    if isinstance(trial, bool) or not isinstance(trial, (int, str)):
        raise ConfigError(f"--trial must be best, median or a trial index, got {trial!r}")
    if isinstance(trial, int):
        if not 0 <= trial < B:
            raise ConfigError(f"--trial {trial}: the checkpoint has trials 0..{B - 1}")
        return trial, "given"
    order = sorted(range(B), key=lambda i: (float(dx[i]), i))
    if trial == "best":
        return order[0], "best"
    if trial == "median":
        return order[(B - 1) // 2], "median"
    raise ConfigError(f"--trial must be best, median or a trial index 0..{B - 1}, got {trial!r}")


def _finite(v: torch.Tensor) -> list:
    """A limit vector as JSON: an infinite limit (none) as null."""
    return [float(x) if torch.isfinite(x) else None for x in v.detach().cpu()]


def _names(plant) -> list[str]:
    return list(getattr(plant, "joints", None) or [f"q{i + 1}" for i in range(plant.action_dim)])


def metadata_of(r, b: int, how: str, dx: torch.Tensor, clamp: bool) -> dict:
    """What a user needs to know about the model: robot, effector, coordinates, the action joints (names, limits,
    home in URDF units), learner, training, this trial's D^X over the training goals, and the plant section and
    goals that `gbtorch eval --model` rebuilds."""
    plant, base = r.plant, r.plant.unwrapped
    sec = section_of(plant)
    spec = r.checkpoint.get("spec") or {}
    scaled = bool(getattr(base, "normalize", False))
    to_units = base.to_joint if scaled else (lambda q: q)
    return {
        "format": FORMAT, "version": 1, "gbtorch_version": __version__, "torch_version": str(torch.__version__),
        "checkpoint": r.checkpoint.get("path"), "robot": r.config.get("name", ""), "plant": sec.get("type"),
        "urdf": getattr(base, "source", None), "urdf_sha256": getattr(base, "text_hash", None),
        "effector": getattr(base, "ee_link", None), "coords": coords_of(sec, plant),
        "inputs": {"name": "goals", "shape": ["N", plant.outcome_dim], "dtype": str(plant.home.dtype)[6:]},
        "outputs": {"name": "actions", "shape": ["N", plant.action_dim], "units": "joint"},
        "joints": _names(base), "lower": _finite(to_units(plant.lower)), "upper": _finite(to_units(plant.upper)),
        "home": to_units(plant.home).tolist(), "actions": "normalized" if scaled else "joint", "clamp": bool(clamp),
        "learner": record(r.model)["class"], "learner_coords": spec.get("babbling", {}).get("coords", "cartesian"),
        "trial": b, "trial_choice": how, "trials": int(dx.numel()),
        "movements": int(r.loop.movements), "samples": int(r.loop.t),
        "dx": float(dx[b]), "dx_median_over_trials": float(dx.median()), "goal_count": int(r.goals.shape[0]),
        "goals": r.goals.detach().cpu().tolist(),
        "plant_section": spec.get("plant") or portable(sec),             # format 2 checkpoints hold no spec
    }


def from_restored(r, trial="best", clamp: bool = False, verbose: bool = True) -> InverseModel:
    """inverse_model for a restored run (gbtorch.checkpoint.restore)."""
    dx = measures(r.plant, r.learner, r.goals)["dx"].detach().cpu()
    b, how = choose_trial(dx, trial)
    base = r.plant.unwrapped
    scaled = bool(getattr(base, "normalize", False))
    model = InverseModel(trial_module(r.learner, b), r.plant.lower, r.plant.upper, clamp,
                         base._centre if scaled else None, base._half if scaled else None,
                         metadata_of(r, b, how, dx, clamp))
    if verbose:
        print(choice(model.metadata), file=sys.stderr)
    return model.eval()


def choice(meta: dict) -> str:
    """The chosen trial in words, from a model's metadata."""
    how = meta["trial_choice"]
    why = "as given" if how == "given" else f"the {how} by D^X over the training goals"
    return (f"trial {meta['trial']} of {meta['trials']} ({why}): D^X {1000 * meta['dx']:.2f} mm over "
            f"{meta['goal_count']} goals, median over trials {1000 * meta['dx_median_over_trials']:.2f} mm")


def inverse_model(path, trial="best", clamp: bool = False, verbose: bool = True) -> InverseModel:
    """A checkpoint (file or run directory) -> trial `trial` ("best", "median" by D^X over the training goals, or
    an index) as a plain nn.Module, goals (N, n) -> actions (N, m); the choice is printed (stderr) unless
    verbose=False. clamp=True clamps the actions to the joint limits' box."""
    return from_restored(restore(path, "cpu"), trial, clamp, verbose)
