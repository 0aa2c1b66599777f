"""Shared helpers for the benchmarks: build a planar-arm experiment and run it with evaluation."""
from __future__ import annotations

import json
import time
from pathlib import Path

import torch

from gbtorch.babbling.goals import planar_grid_goals
from gbtorch.babbling.online import OnlineGoalBabbling, OnlineParams
from gbtorch.babbling.perturbation import planar_sigma
from gbtorch.evaluate import bootstrap_speed, measures
from gbtorch.learners import llm_fused
from gbtorch.learners.llm import LocallyLinearMap
from gbtorch.plants import PlanarArm, UrdfPlant

URDF = Path(__file__).resolve().parents[1] / "urdf"


def parse_set(items) -> dict:
    """--set values: ['replay=10000', 'hidden=[128,128]', 'activation=relu'] -> {key: JSON value, else the string}."""
    out = {}
    for item in items or []:
        key, sep, val = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE")
        try:
            out[key] = json.loads(val)
        except json.JSONDecodeError:
            out[key] = val
    return out


def pk_ik_solver(plant, **options):
    """pytorch-kinematics' PseudoInverseIK on a UrdfPlant's chain, started at home (limits clamped to +-10 rad, 200
    iterations, `options` passed on): returns (ik, to_q), to_q mapping ik's solutions (K, n) to (K, m) float64
    postures in the plant's joint order (the model-based reference of sim.py and pose.py)."""
    import pytorch_kinematics as pk

    chain = pk.build_serial_chain_from_urdf(plant._kin_text, plant.ee_link).to(dtype=torch.float64)
    names = chain.get_joint_parameter_names()
    idx = [plant.joints.index(n) for n in names]
    home = torch.tensor([plant.joint_home[i] for i in idx], dtype=torch.float64)
    lim = torch.tensor([[plant.joint_lower[i], plant.joint_upper[i]] for i in idx], dtype=torch.float64).clamp(-10, 10)
    ik = pk.PseudoInverseIK(chain, retry_configs=home[None], joint_limits=lim, max_iterations=200,
                            early_stopping_any_converged=True, **options)

    def to_q(sol: torch.Tensor) -> torch.Tensor:
        q = plant.home.double().repeat(sol.shape[0], 1)
        q[:, idx] = sol.double()
        return q
    return ik, to_q


def planar_plant(m: int, kind: str = "planar", dtype=torch.float32):
    """The closed-form arm or the committed URDF through the fused FK."""
    if kind == "planar":
        return PlanarArm(m, dtype=dtype)
    plant = UrdfPlant(URDF / f"planar_{m}.urdf", "tip", coords="xy", dtype=dtype)
    plant.home.copy_(PlanarArm(m, dtype=dtype).home)
    return plant


def planar_loop(m: int, trials: int, lr: float = 0.1, seed: int = 0, kind: str = "planar", rule: str = "blend",
                dtype=torch.float32, kernel: str | None = None, explore_gain: float | None = None) -> OnlineGoalBabbling:
    """Ch. 6 setup: sigma by (6.14), sigma_delta = 0.1 sigma, d = 0.1, L = 25, p_home = 0.1, 5x5 goals; the LLM
    with the run defaults (rule blend; kernel None: fused with numba, else eager, as gbtorch.spec.learners);
    explore_gain None: the run default's re-exploration (1: the thesis's loop)."""
    plant = planar_plant(m, kind, dtype)
    s = planar_sigma(m)
    kernel = kernel or llm_fused.run_default()
    llm = LocallyLinearMap(trials, 2, m, plant.home, plant.home_outcome(), radius=0.1, rule=rule, kernel=kernel,
                           dtype=dtype)
    extra = {} if explore_gain is None else {"explore_gain": explore_gain}
    return OnlineGoalBabbling(plant, llm, planar_grid_goals(dtype),
                              OnlineParams(sigma=s, sigma_delta=0.1 * s, lr=lr, **extra), seed=seed)


def run_curve(loop: OnlineGoalBabbling, movements: int, fine_until: int = 1000, coarse: int = 10):
    """Evaluate D^X after every movement up to `fine_until`, then every `coarse`; returns (marks, (R, B) curve)."""
    marks, curve = [0], [measures(loop.plant, loop.learner, loop.goals)["dx"]]
    while loop.movements < movements:
        loop.run_movements(1 if loop.movements < fine_until else coarse)
        marks.append(loop.movements)
        curve.append(measures(loop.plant, loop.learner, loop.goals)["dx"])
    return marks, torch.stack(curve)


def at(marks, curve, r):
    """Median D^X at movement r (the last evaluation at or before r)."""
    i = max(j for j, mk in enumerate(marks) if mk <= r)
    return float(curve[i].median())


def speeds(marks, curve):
    return bootstrap_speed(marks, curve, 0.5), bootstrap_speed(marks, curve, 0.9)


class Timer:
    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.t0
