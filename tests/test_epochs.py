"""Epoch goal babbling (Alg. 1) and the motor babbling baseline on small planar tasks."""
import torch

from gbtorch.babbling.epochs import (draw_variations, epoch_goal_babbling, height_task, linear_path,
                                     make_polynomial, mean_deviation, planar_task)
from gbtorch.babbling.motor import motor_babbling
from gbtorch.learners.mlp import MLP
from gbtorch.rng import TrialRNG


def test_linear_path_eq_5_4():
    p = linear_path(torch.tensor([[[0.0], [1.0], [3.0]]]), 4)
    assert p[0, :, 0].tolist() == [0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0]


def test_variations_bounded_by_R():
    goals = planar_task(3).goals
    R = torch.tensor([0.05, 0.2, 1.0])
    A, b = draw_variations(TrialRNG(0, 3), 1, 20, 3, goals, R)
    e = torch.einsum("bvmn,kn->bvkm", A, goals) + b[:, :, None]
    peak = e.abs().amax(dim=(1, 2, 3))
    assert torch.allclose(peak, R, atol=1e-6)


def test_height_task_learns_quickly():
    task = height_task(2)
    assert torch.allclose(task.plant(torch.tensor([[torch.pi / 2, 0.0]])), torch.tensor([[1.0]]))
    g = make_polynomial(task, 4, degree=3, seed=0)
    out = epoch_goal_babbling(task.plant, g, task.goals, task.path, 600, eval_every=600)
    assert out["DX"][0].mean() > 0.4
    assert out["DX"][-1].max() < 0.03  # thesis: 1-2 cm after 10^4 epochs; here ≈1 cm after 600


def test_epoch_trials_independent_of_batch():
    task = height_task(2)
    runs = []
    for B in (2, 3):
        g = make_polynomial(task, B, seed=5)
        epoch_goal_babbling(task.plant, g, task.goals, task.path, 20, seed=7)
        runs.append(g.weight.detach())
    assert torch.allclose(runs[0], runs[1][:2], atol=1e-6)


def test_epochs_accept_generic_module():
    """A plain MLP (trained by autograd, weighted_sgd_step) bootstraps the 1D height task: D^X from 0.52 m to
    below 15% of it in every trial within 150 epochs (measured 0.042 and 0.045 m)."""
    task = height_task(2)
    g = MLP(2, 1, 2, hidden=(8,), home=task.plant.home)
    d0 = mean_deviation(task.plant, g, task.goals)
    assert torch.allclose(d0, torch.full((2,), 0.52), atol=0.01)   # g = q_home = 0: tip at height 0
    out = epoch_goal_babbling(task.plant, g, task.goals, task.path, 150, lr=1.0, eval_every=150)
    assert torch.equal(out["DX"][0], d0)
    assert (out["DX"][-1] < 0.15 * d0).all(), out["DX"][-1]


def test_motor_babbling_fails_where_goal_babbling_works():
    task = height_task(2)
    g = make_polynomial(task, 2, degree=3)
    out = motor_babbling(task.plant, g, task.goals, 20000)
    assert out["DX"].shape == (2,) and (out["DX"] > 0.1).all()


def test_damped_least_squares_step_moves_part_of_the_way():
    """solver='lstsq' with lstsq_rate r: W_new = W + r (W_exact - W), W_exact the epoch's weighted LS fit."""
    from gbtorch.babbling.epochs import _regression_step
    from gbtorch.learners.polynomial import Polynomial

    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 40, 2, generator=g, dtype=torch.float64)
    q = torch.randn(2, 40, 3, generator=g, dtype=torch.float64)
    w = torch.rand(2, 40, generator=g, dtype=torch.float64)
    exact = Polynomial(2, 2, 3, degree=2, home=[0.1, 0.2, 0.3], dtype=torch.float64)
    damped = Polynomial(2, 2, 3, degree=2, home=[0.1, 0.2, 0.3], dtype=torch.float64)
    start = damped.weight.detach().clone()
    _regression_step(exact, x, q, w, 0.2, 40, "lstsq", 1e-9, 1.0)
    _regression_step(damped, x, q, w, 0.2, 40, "lstsq", 1e-9, 0.25)
    assert torch.allclose(damped.weight, start + 0.25 * (exact.weight - start), atol=1e-12)
    assert not torch.allclose(damped.weight, exact.weight)
