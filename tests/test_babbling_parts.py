"""Weights (6.4-6.6), the perturbation walk (6.8-6.11), and the per-trial RNG."""
import math

import torch

from gbtorch.babbling.perturbation import LinearPerturbation, planar_sigma
from gbtorch.babbling.weights import direction_weight, efficiency_weight, goal_babbling_weight
from gbtorch.rng import TrialRNG

T = torch.tensor


def test_direction_weight_hand_cases():
    a = T([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [2.0, 0.0]])
    b = T([[3.0, 0.0], [-1.0, 0.0], [0.0, 5.0], [1.0, 1.0], [1.0, 1.0]])
    w = direction_weight(a, b)
    assert torch.allclose(w, T([1.0, 0.0, 0.5, 1.0, 0.5 * (1 + 1 / math.sqrt(2))]))


def test_efficiency_weight_and_zero_motion():
    dx = T([[0.3, 0.4], [0.0, 0.0], [1.0, 0.0]])
    dq = T([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    w = efficiency_weight(dx, dq)
    assert w.tolist() == [0.5, 0.0, 0.0]
    full = goal_babbling_weight(T([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]]), dx, dq)
    assert torch.isfinite(full).all() and full[1] == 0 and full[2] == 0
    assert torch.allclose(full[0], T(0.5 * 0.5 * (1 + 0.6)))


def test_home_movement_uses_efficiency_only():
    dx_star, dx, dq = T([[1.0, 0.0]]), T([[-1.0, 0.0]]), T([[2.0]])
    assert goal_babbling_weight(dx_star, dx, dq, T([True])).item() == 0.0
    assert goal_babbling_weight(dx_star, dx, dq, T([False])).item() == 0.5


def test_nan_motion_gives_zero_weight():
    w = goal_babbling_weight(T([[1.0, 0.0]]), T([[float("nan"), 0.0]]), T([[1.0]]))
    assert w.item() == 0.0


def test_perturbation_stationary_variance():
    """(6.9-6.11): entries stay N(0, sigma^2), one step adds norm * N(0, sigma_d^2), and the correlation of an
    entry with itself 300 steps later is rho = norm^300, norm = sqrt(sigma^2 / (sigma^2 + sigma_d^2)); A and b
    with their own amplitudes (Table 7.2). A step that does nothing, forgets the normalisation or mixes up the
    amplitudes fails."""
    B, m, n, T = 2000, 3, 2, 300
    sa, sda, sb, sdb = 0.05, 0.005, 0.1, 0.007            # sigma_d / sigma = 0.1 for A, 0.07 for b
    p = LinearPerturbation(TrialRNG(0, B, dtype=torch.float64), m, n, sa, sda, sb, sdb)
    groups = {"A": (lambda ab: ab[..., :n], sa, sda), "b": (lambda ab: ab[..., n], sb, sdb)}
    e0 = p.ab.clone()
    p.step(0)
    e1 = p.ab.clone()
    for t in range(1, T):
        p.step(t)
    for name, (part, s, sd) in groups.items():
        norm = math.sqrt(s**2 / (s**2 + sd**2))
        rho = norm**T                                       # A: 0.226, b: 0.482
        a0, a1, aT = part(e0).flatten(), part(e1).flatten(), part(p.ab).flatten()
        N = a0.numel()                                      # A: 12000 entries, b: 6000
        # variance sigma^2 at the start and after T steps (sampling error ~ sqrt(2/N) ~ 1.3-1.8 %)
        assert abs(a0.var().item() / s**2 - 1) < 0.06, name
        assert abs(aT.var().item() / s**2 - 1) < 0.06, name
        # one step: e_1 - norm e_0 = norm * N(0, sd^2)
        inc = a1 - norm * a0
        assert abs(inc.var().item() / (norm * sd) ** 2 - 1) < 0.06, name
        assert abs(inc.mean().item()) < 4 * sd / math.sqrt(N), name
        # the walk moved with the right memory: corr(e_0, e_T) = norm^T (standard error (1 - rho^2)/sqrt(N) < 0.013)
        r = torch.corrcoef(torch.stack((a0, aT)))[0, 1].item()
        assert abs(r - rho) < 0.05, (name, r, rho)


def test_perturbation_walk_step_formula():
    rng = TrialRNG(1, 3, dtype=torch.float64)
    p = LinearPerturbation(rng, 2, 2, 0.1, 0.01)
    before = p.ab.clone()
    p.step(7)
    delta = rng.normal("perturbation/walk", 7, (2, 3)) * 0.01
    expect = math.sqrt(0.01 / (0.01 + 0.0001)) * (before + delta)
    assert torch.allclose(p.ab, expect)
    x = torch.randn(3, 2, dtype=torch.float64)
    assert torch.allclose(p(x), (p.A @ x[..., None])[..., 0] + p.b)


def test_planar_sigma_scaling():
    assert math.isclose(planar_sigma(5), 0.05)
    for m in (2, 20, 50):
        assert math.isclose(planar_sigma(m) * math.sqrt((m + 1) / 2), 0.05 * math.sqrt(3))


def test_rng_trial_streams_do_not_depend_on_batch():
    a = TrialRNG(5, 3)
    b = TrialRNG(5, 7)
    for t in (0, 1, 127, 128, 1000):
        assert torch.equal(a.normal("s", t, (4,)), b.normal("s", t, (4,))[:3])
    assert torch.equal(TrialRNG(5, [4]).uniform("u", 9), b.uniform("u", 9)[4:5])
    assert not torch.equal(a.normal("s", 0, (4,)), a.normal("other", 0, (4,)))
    assert not torch.equal(a.normal("s", 0, (4,)), TrialRNG(6, 3).normal("s", 0, (4,)))


def test_fused_weight_equals_product_of_the_two_weights():
    g = torch.Generator().manual_seed(0)
    dxs, dx, dq = (torch.randn(500, 3, generator=g, dtype=torch.float64) for _ in range(3))
    dxs[:20] = 0.0
    dx[20:30] = 0.0
    dq[30:40] = 0.0
    gd = torch.rand(500, generator=g) < 0.7
    ref = torch.where(gd, direction_weight(dxs, dx), torch.ones(500, dtype=torch.float64)) * efficiency_weight(dx, dq)
    assert torch.allclose(goal_babbling_weight(dxs, dx, dq, gd), ref, atol=1e-12)
