"""Polynomial and MLP learners: shapes, features, trial independence, analytic update; own modules."""
import math

import pytest
import torch
from torch import nn

from gbtorch.learners.base import weighted_sgd_step
from gbtorch.learners.mlp import MLP
from gbtorch.learners.polynomial import Polynomial, feature_count, monomials, polynomial_features


def make(kind, trials, n=2, m=3, seed=0):
    if kind == "poly":
        g = Polynomial(trials, n, m, degree=3, home=torch.arange(m) * 0.1)
        g.randomize_near_home(torch.rand(7, n, generator=torch.Generator().manual_seed(1)), 0.1, seed)
        return g
    return MLP(trials, n, m, hidden=(8, 5), home=torch.arange(m) * 0.1, seed=seed)


@pytest.mark.parametrize("n,P", [(1, 1), (1, 10), (2, 2), (2, 3), (3, 4)])
def test_feature_count(n, P):
    assert feature_count(n, P) == math.comb(n + P, P) == len(monomials(n, P))
    assert polynomial_features(torch.zeros(4, n), P).shape == (4, math.comb(n + P, P))


def test_feature_values_hand_case():
    phi = polynomial_features(torch.tensor([2.0, 3.0]), 2)
    assert phi.tolist() == [1.0, 2.0, 3.0, 4.0, 6.0, 9.0]  # 1, x1, x2, x1², x1x2, x2² (Sec. 5.4)
    phi3 = polynomial_features(torch.tensor([2.0, 3.0]), 3)
    assert phi3[6:].tolist() == [8.0, 12.0, 18.0, 27.0]  # x1³, x1²x2, x1x2², x2³


@pytest.mark.parametrize("kind", ["poly", "mlp"])
def test_shapes_and_home(kind):
    g = make(kind, 4)
    assert g(torch.rand(4, 2)).shape == (4, 3)
    assert g(torch.rand(4, 6, 2)).shape == (4, 6, 3)
    if kind == "mlp":  # output starts exactly at home
        assert torch.allclose(g(torch.rand(4, 6, 2)), (torch.arange(3) * 0.1).expand(4, 6, 3))
    else:  # within 0.1 rad of home on the inputs it was randomised on
        x = torch.rand(7, 2, generator=torch.Generator().manual_seed(1)).expand(4, 7, 2)
        assert (g(x) - torch.arange(3) * 0.1).abs().max() <= 0.1 + 1e-6
    assert Polynomial(2, 2, 3, home=[1, 2, 3])(torch.rand(2, 5, 2)).sub(torch.tensor([1.0, 2, 3])).abs().max() == 0


@pytest.mark.parametrize("kind", ["poly", "mlp"])
def test_trials_independent(kind):
    g = make(kind, 3)
    x = torch.rand(3, 5, 2)
    y = g(x)
    with torch.no_grad():  # perturb trial 0's parameters and input: trial 1 must not change
        for p in g.parameters():
            p[0] += 1.0
    x2 = x.clone()
    x2[0] += 5.0
    assert torch.equal(g(x2)[1:], y[1:])
    g3, g5 = make(kind, 3), make(kind, 5)
    x5 = torch.rand(5, 4, 2)
    assert torch.allclose(g3(x5[:3]), g5(x5)[:3], atol=1e-6, rtol=0)


def test_mlp_learns_with_sgd():
    g = MLP(2, 1, 1, hidden=(16,), seed=3)
    x = torch.linspace(-1, 1, 20).reshape(1, 20, 1).expand(2, 20, 1)
    q = torch.sin(2 * x)
    w = torch.ones(2, 20) / 20
    err0 = (g(x) - q).pow(2).mean()
    for _ in range(2000):
        weighted_sgd_step(g, x, q, w, 0.1)
    assert (g(x) - q).pow(2).mean() < 0.05 * err0


def test_polynomial_update_equals_autograd():
    a, b = make("poly", 3), make("poly", 3)
    x, q, w = torch.rand(3, 6, 2), torch.rand(3, 6, 3), torch.rand(3, 6)
    lr = torch.tensor([0.1, 0.2, 0.3])
    a.gradient_step(x, q, w, lr)
    weighted_sgd_step(b, x, q, w, lr)
    assert torch.allclose(a.weight, b.weight, atol=1e-6)
    a.gradient_step(x[:, 0], q[:, 0], w[:, 0], 0.05)  # one sample per trial, float rate
    weighted_sgd_step(b, x[:, 0], q[:, 0], w[:, 0], 0.05)
    assert torch.allclose(a.weight, b.weight, atol=1e-6)


def test_weighted_least_squares_exact():
    g = Polynomial(2, 1, 2, degree=2, dtype=torch.float64)
    x = torch.linspace(-1, 1, 30, dtype=torch.float64).reshape(1, 30, 1).expand(2, 30, 1)
    q = torch.cat([1 + 2 * x - x**2, 3 * x**2], -1)
    g.fit_weighted_least_squares(x, q, torch.rand(2, 30, dtype=torch.float64) + 0.1, ridge=0.0)
    assert torch.allclose(g(x), q, atol=1e-10)


def test_bring_your_own_module():
    """A user-defined batched linear map trains through weighted_sgd_step like any learner."""

    class BatchedLinear(nn.Module):
        def __init__(self, trials, n, m):
            super().__init__()
            self.A = nn.Parameter(torch.zeros(trials, m, n))
            self.c = nn.Parameter(torch.zeros(trials, m))

        def forward(self, x):  # (B, ..., n) -> (B, ..., m)
            B = x.shape[0]
            y = torch.bmm(x.reshape(B, -1, x.shape[-1]), self.A.transpose(1, 2)) + self.c[:, None]
            return y.reshape(*x.shape[:-1], -1)

    g = BatchedLinear(2, 2, 3)
    gen = torch.Generator().manual_seed(0)
    A_true, c_true = torch.randn(3, 2, generator=gen), torch.randn(3, generator=gen)
    x = torch.rand(2, 40, 2, generator=gen) * 2 - 1
    q = x @ A_true.T + c_true
    w = torch.ones(2, 40) / 40
    for _ in range(500):
        weighted_sgd_step(g, x, q, w, 0.5)
    assert (g(x) - q).norm(dim=-1).mean() < 1e-3
