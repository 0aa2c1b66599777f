"""Locally linear map: insertion keeps g and its Jacobian, analytic update = autograd, capacity growth."""
import copy

import pytest
import torch

from gbtorch.learners.base import weighted_sgd_step
from gbtorch.learners.llm import LocallyLinearMap

D = torch.float64


def _trained(B=4, n=2, m=5, steps=60, capacity=2):
    g = torch.Generator().manual_seed(0)
    llm = LocallyLinearMap(B, n, m, home=torch.randn(m, dtype=D, generator=g), x_home=torch.zeros(n, dtype=D),
                           radius=0.1, capacity=capacity, dtype=D)
    for _ in range(steps):
        x = torch.randn(B, n, dtype=D, generator=g) * 0.3
        llm.grow(x)
        llm.update(x, torch.randn(B, m, dtype=D, generator=g), torch.rand(B, dtype=D, generator=g), 0.1)
    return llm, g


def test_starts_at_home():
    llm = LocallyLinearMap(3, 2, 4, home=[0.1, 0.2, 0.3, 0.4], x_home=[0.5, 0.0], dtype=D)
    out = llm(torch.randn(3, 7, 2, dtype=D))
    assert out.shape == (3, 7, 4) and torch.allclose(out, torch.tensor([0.1, 0.2, 0.3, 0.4], dtype=D).expand(3, 7, 4))


def test_jacobian_matches_autograd():
    llm, g = _trained()
    x = torch.randn(4, 2, dtype=D, generator=g) * 0.3
    auto = torch.autograd.functional.jacobian(lambda v: llm(v).sum(0), x).permute(1, 0, 2)
    assert torch.allclose(llm.jacobian(x), auto, atol=1e-10)


def test_insertion_keeps_value_and_jacobian():
    llm, g = _trained()
    x = 2.0 + torch.randn(4, 2, dtype=D, generator=g) * 0.3  # far out: every trial needs a unit
    assert llm.needs_unit(x).all()
    g0, j0, c0 = llm(x[:, None])[:, 0], llm.jacobian(x), llm.count.clone()
    llm.grow(x)
    assert (llm.count == c0 + 1).all()
    assert torch.allclose(llm(x[:, None])[:, 0], g0, atol=1e-12)
    assert torch.allclose(llm.jacobian(x), j0, atol=1e-10)
    # the new unit sits at x with o = g(x) and W = d J (transposed storage)
    b = torch.arange(4)
    assert torch.equal(llm.prototypes[b, c0], x)
    assert torch.allclose(llm.W[b, :, :, c0], 0.1 * j0) and torch.allclose(llm.o[b, :, c0], g0)


def test_no_insertion_within_radius():
    llm = LocallyLinearMap(2, 2, 3, home=[0.0] * 3, x_home=[0.0, 0.0], radius=0.1, dtype=D)
    llm.grow(torch.tensor([[0.05, 0.0], [0.1, 0.0]], dtype=D))
    assert llm.count.tolist() == [1, 2]  # distance exactly d inserts (">= d", Sec. 6.2.3)


def test_gradient_rule_equals_autograd_step():
    llm, g = _trained()
    llm.rule = "gradient"
    ref = copy.deepcopy(llm)
    x = torch.randn(4, 2, dtype=D, generator=g) * 0.3
    q, w = torch.randn(4, 5, dtype=D, generator=g), torch.rand(4, dtype=D, generator=g)
    llm.update(x, q, w, 0.3)
    weighted_sgd_step(ref, x, q, w, 0.3)
    assert torch.allclose(llm.W, ref.W, atol=1e-14) and torch.allclose(llm.o, ref.o, atol=1e-14)


def test_capacity_grows_and_cap_raises():
    llm, _ = _trained(capacity=2)
    assert llm.capacity >= int(llm.count.max()) > 2
    small = LocallyLinearMap(1, 1, 1, home=[0.0], x_home=[0.0], radius=0.1, capacity=1, max_units=2, dtype=D)
    small.grow(torch.tensor([[0.5]], dtype=D))
    with pytest.raises(RuntimeError, match="max_units"):
        small.grow(torch.tensor([[1.0]], dtype=D))


def test_trials_are_independent():
    llm, g = _trained(B=3)
    x = torch.randn(3, 6, 2, dtype=D, generator=g)
    before = llm(x)
    with torch.no_grad():
        llm.W[0] += 1.0
        llm.o[0] += 1.0
    after = llm(x)
    assert torch.equal(before[1:], after[1:]) and not torch.allclose(before[0], after[0])


def test_local_rule_is_gradient_of_responsibility_weighted_local_error():
    """local rule = one SGD step on w sum_k a_k ||q - g_k(x)||^2 with a_k held fixed."""
    llm, g = _trained()
    ref = copy.deepcopy(llm)
    x = torch.randn(4, 2, dtype=D, generator=g) * 0.3
    q, w = torch.randn(4, 5, dtype=D, generator=g), torch.rand(4, dtype=D, generator=g)
    llm.update(x, q, w, 0.3)
    z, a = ref._activations(x[:, None])
    z, a = z[:, 0].detach(), a[:, 0].detach()
    local = torch.einsum("bkn,bmnk->bmk", z, ref.W) + ref.o
    loss = (w[:, None] * a * ((q[:, :, None] - local) ** 2).sum(1)).sum()
    gw, go = torch.autograd.grad(loss, [ref.W, ref.o])
    assert torch.allclose(llm.W, ref.W - 0.3 * gw, atol=1e-14) and torch.allclose(llm.o, ref.o - 0.3 * go, atol=1e-14)


def test_bad_rule_is_rejected():
    with pytest.raises(ValueError, match="rule"):
        LocallyLinearMap(1, 1, 1, home=[0.0], x_home=[0.0], rule="hebb")


def test_cached_views_follow_moves_copies_and_growth():
    """The hot path caches derived tensors (prototypes transposed, W slices, a scratch tensor): a dtype move,
    a deep copy and a capacity growth must not leave it reading or writing stale tensors."""
    llm, g = _trained(capacity=2)
    x = torch.randn(4, 2, dtype=D, generator=g) * 0.3
    q, w = torch.randn(4, 5, dtype=D, generator=g), torch.rand(4, dtype=D, generator=g)
    with torch.no_grad():
        before = llm(x)
        twin = copy.deepcopy(llm)
        twin.update(x, q, w, 0.3)                       # writes the copy's W and o only
        assert torch.equal(llm(x), before) and not torch.equal(twin(x), before)
        llm.update(x, q, w, 0.3)
        assert torch.equal(llm(x), twin(x))
        f32 = llm.float()
        assert torch.allclose(f32(x.float()).double(), llm.double()(x), atol=1e-6)
        far = torch.full((4, 2), 5.0, dtype=D)
        K = llm.capacity
        for i in range(K):                              # far points: each needs a unit, capacity doubles
            llm.grow(far + 0.2 * i)
        assert llm.capacity > K
        llm.update(far, q, w, 0.3)
        fresh = copy.deepcopy(llm)
        fresh._cache = {}
        assert torch.equal(llm(x), fresh(x))


@pytest.mark.parametrize("rule", ["annealed", "blend"])
def test_experienced_rules_per_trial_rates_equal_the_float_rate_steps(rule):
    """A per-trial rate tensor (sweeps) takes, for trial b, the step a float rate lr_b takes: blend's float path
    (r = a, no transient for eta <= 0.1) and its general tensor form are the same formula."""
    g = torch.Generator().manual_seed(1)
    llm = LocallyLinearMap(3, 2, 4, home=torch.randn(4, dtype=D, generator=g), x_home=torch.zeros(2, dtype=D),
                           radius=0.1, capacity=2, rule=rule, dtype=D)
    for _ in range(40):                                   # units of mixed experience, some new
        x = torch.randn(3, 2, dtype=D, generator=g) * 0.3
        llm.learn(x, torch.randn(3, 4, dtype=D, generator=g), torch.rand(3, dtype=D, generator=g), 0.1)
    x, q, w = torch.randn(3, 2, dtype=D, generator=g) * 0.3, torch.randn(3, 4, dtype=D, generator=g), torch.rand(3, dtype=D)
    rates = [0.05, 0.15, 0.5]                             # no boost / partial boost and transient / full boost
    batched = copy.deepcopy(llm)
    batched.learn(x, q, w, torch.tensor(rates, dtype=D))
    for b, lr in enumerate(rates):
        one = copy.deepcopy(llm)
        one.learn(x, q, w, lr)
        for name in ("W", "o", "resp"):
            torch.testing.assert_close(getattr(batched, name)[b], getattr(one, name)[b], rtol=1e-12, atol=1e-14)
    assert not torch.allclose(batched.o[0] - llm.o[0], (batched.o[2] - llm.o[2]) * 0.1)   # the rates differ in effect
