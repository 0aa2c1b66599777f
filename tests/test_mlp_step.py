"""Issue 29: the MLP's hand-written step (kernel = "manual"), the minibatch schedule (late_batch, late_after) and
Polyak averaging (average): each held to autograd or to a plain single-trial reference; B-independence and resume
bit for bit."""
import copy

import pytest
import torch

from gbtorch.learners import mlp_step
from gbtorch.learners.ensemble import Ensemble
from gbtorch.learners.mlp import MLP
from gbtorch.rng import TrialRNG

D64 = torch.float64


def data(B, T, n=2, m=3, seed=6, dtype=D64):
    gen = torch.Generator().manual_seed(seed)
    return [(torch.rand(B, n, generator=gen, dtype=dtype), torch.randn(B, m, generator=gen, dtype=dtype),
             torch.rand(B, generator=gen, dtype=dtype)) for _ in range(T)]


@pytest.mark.parametrize("activation", ["tanh", "relu", "sigmoid", "softplus"])
def test_manual_gradients_are_autograd(activation):
    gen = torch.Generator().manual_seed(1)
    sizes = [2, 7, 5, 3]
    ws = [torch.randn(4, b, a, generator=gen, dtype=D64, requires_grad=True) for a, b in zip(sizes[:-1], sizes[1:])]
    bs = [torch.randn(4, b, generator=gen, dtype=D64, requires_grad=True) for b in sizes[1:]]
    xs, dy = torch.randn(4, 6, 2, generator=gen, dtype=D64), torch.randn(4, 6, 3, generator=gen, dtype=D64)
    y, hs = mlp_step.forward(ws, bs, activation, xs)
    auto = torch.autograd.grad((y * dy).sum(), ws + bs)
    gw, gb = mlp_step.grads([w.detach() for w in ws], [h.detach() for h in hs], activation, dy)
    for got, want in zip(gw + gb, auto):
        assert torch.allclose(got, want, rtol=1e-10, atol=1e-12)


def test_manual_kernel_learns_as_autograd():
    """kernel = "manual" (own backward, foreach Adam) follows the autograd kernel's parameters to rounding."""
    kw = dict(hidden=(8, 6), batch=5, replay=7, lr=0.01, output_scale=0.5, late_batch=3, late_after=6, dtype=D64)
    a, b = MLP(2, 2, 3, **kw), MLP(2, 2, 3, kernel="manual", **kw)
    for x, q, w in data(2, 20):
        a.learn(x, q, w)
        b.learn(x, q, w)
    assert torch.allclose(a.p4, b.p4, rtol=1e-10, atol=1e-12) and a.p4.abs().max() > 0.01
    for pa, pb in zip(a.parameters(), b.parameters()):
        assert torch.allclose(pa, pb, rtol=1e-10, atol=1e-12)


def small_net(n, m):
    return torch.nn.Sequential(torch.nn.Linear(n, 4), torch.nn.Tanh(), torch.nn.Linear(4, m))


@pytest.mark.parametrize("weighted", [False, True])
def test_schedule_average_and_weighted_replay_are_the_documented_steps(weighted):
    """Minibatch `batch` for samples t < late_after, then max(late_batch, batch * late_after // (t + 1)), step t
    drawing the first batch_t of the (batch,) uniforms of stream "ensemble/replay" at t; weighted_replay: draw
    k > 0 takes the first slot whose cumulative replay weight exceeds u_k * sum w and counts with sum w / filled.
    The acting model is a <- a + (1 - d_t)(p - a) after each learn, d_t = min(average, (1 + k) / (10 + k)) with
    k = t - average_after (d_t = 0, a = p, before), while Adam trains p. Held to one plain network +
    torch.optim.Adam + its average per trial."""
    B, T, replay, avg = 2, 12, 4, 0.7
    x_home = torch.tensor([0.4, 0.1], dtype=D64)
    g = Ensemble(small_net, B, 2, 3, x_home=x_home, batch=5, replay=replay, lr=0.01, late_batch=2, late_after=5,
                 average=avg, average_after=3, weighted_replay=weighted, dtype=D64)
    nets = [small_net(2, 3).double() for _ in range(B)]
    for b, net in enumerate(nets):
        with torch.no_grad():
            for p, stacked in zip(net.parameters(), g.parameters()):
                p.copy_(stacked[b])
    means = [[p.detach().clone() for p in net.parameters()] for net in nets]
    opts = [torch.optim.Adam(net.parameters(), lr=0.01) for net in nets]
    rng, samples = TrialRNG(0, B, dtype=D64), data(B, T)
    sizes = []
    for t, (x, q, w) in enumerate(samples):
        g.learn(x, q, w, None)
        batch, filled = (5 if t < 5 else max(2, 25 // (t + 1))), min(t + 1, replay)
        sizes.append(batch)
        u = rng.uniform("ensemble/replay", t, (5,))[:, :batch]
        d = 0.0 if t < 3 else min(avg, (1 + t - 3) / (10 + t - 3))
        for b, (net, opt) in enumerate(zip(nets, opts)):
            held = [samples[t - ((t % replay) - i) % replay] for i in range(filled)]     # replay slot i's sample
            slot_w = [float(h[2][b]) for h in held]
            cum = torch.tensor(slot_w, dtype=D64).cumsum(0)
            if weighted:
                draws = [min(int((cum <= v * cum[-1]).sum()), filled - 1) for v in u[b, 1:]]
            else:
                draws = [min(int(v * filled), filled - 1) for v in u[b, 1:]]
            mem = [held[i] for i in [t % replay, *draws]]
            X, Q = (torch.stack([s[k][b] for s in mem]) for k in range(2))
            Wt = torch.stack([s[2][b] for s in mem])
            if weighted:
                Wt[1:] = cum[-1] / filled
            for grp in opt.param_groups:
                grp["lr"] = 0.01 / (1 + t / 5000.0)
            opt.zero_grad()
            err = Q - net((X - x_home) / 0.25)
            ((Wt * (err * err).sum(-1)).sum() / batch).backward()
            opt.step()
            with torch.no_grad():
                for a, p in zip(means[b], net.parameters()):
                    a.add_((1 - d) * (p - a))
    assert sizes == [5] * 5 + [4, 3, 3, 2, 2, 2, 2] == [g.batch_at(t) for t in range(T)]
    xt = torch.rand(B, 5, 2, dtype=D64)
    for b, net in enumerate(nets):
        for p, stacked in zip(net.parameters(), g.parameters()):
            assert torch.allclose(stacked[b], p, rtol=1e-9, atol=1e-12)
        for a, i in zip(means[b], range(4)):
            assert torch.allclose(getattr(g, f"a{i}")[b], a, rtol=1e-9, atol=1e-12)
        with torch.no_grad():   # forward is the averaged network, not the trained one
            for p, a in zip(net.parameters(), means[b]):
                p.copy_(a)
            assert torch.allclose(g(xt)[b], net((xt[b] - x_home) / 0.25), rtol=1e-9, atol=1e-12)
    assert not torch.allclose(g.a2, g.p2)


NEW = dict(hidden=(8, 5), batch=6, late_batch=3, late_after=5, average=0.9, average_after=4, weighted_replay=True,
           kernel="manual")


def test_new_settings_do_not_depend_on_B():
    g2, g3 = MLP(2, 2, 3, **NEW), MLP(3, 2, 3, **NEW)
    for x, q, w in data(3, 15, dtype=torch.float32):
        g2.learn(x[:2], q[:2], w[:2])
        g3.learn(x, q, w)
    xt = torch.rand(3, 4, 2)
    assert torch.equal(g2(xt[:2]), g3(xt)[:2])
    for a, b in zip([*g2.parameters(), *g2.buffers()], [*g3.parameters(), *g3.buffers()]):
        if a.dim() and a.shape[0] == 2:
            assert torch.equal(a, b[:2])


def test_new_settings_resume_bit_for_bit():
    """The averages, the schedule's position (seen) and the Adam moments are state: a copy loaded from the
    state_dict continues exactly."""
    a = MLP(2, 2, 3, **NEW)
    stream = data(2, 20, dtype=torch.float32)
    for x, q, w in stream[:8]:
        a.learn(x, q, w)
    b = MLP(2, 2, 3, **NEW)
    b.load_state_dict(copy.deepcopy(a.state_dict()))   # as a checkpoint file would: no shared moments
    for x, q, w in stream[8:]:
        a.learn(x, q, w)
        b.learn(x, q, w)
    sa, sb = a.state_dict(), b.state_dict()
    assert [k for k in sa if k.startswith("a")] == ["a0", "a1", "a2", "a3", "a4", "a5"]
    for k in sa:
        if torch.is_tensor(sa[k]):
            assert torch.equal(sa[k], sb[k]), k
    moments = [(x, y) for i in sa["_extra_state"]["adam"]["state"]
               for x, y in zip(sa["_extra_state"]["adam"]["state"][i].values(), sb["_extra_state"]["adam"]["state"][i].values())]
    assert moments and all(torch.equal(x, y) for x, y in moments)


def test_late_every_steps_on_every_kth_sample_once_the_batch_is_down():
    g = MLP(2, 2, 3, hidden=(4,), batch=4, late_batch=2, late_after=3, late_every=3, average=0.5, kernel="manual")
    assert [g.batch_at(t) for t in range(6)] == [4, 4, 4, 3, 2, 2] and g.floor_at() == 4
    stepped = []
    for x, q, w in data(2, 13, dtype=torch.float32):
        before = g.p3.clone(), g.a3.clone()     # the output bias: a gradient from the first step on
        g.learn(x, q, w)
        stepped.append(not torch.equal(before[0], g.p3) and not torch.equal(before[1], g.a3))
    assert stepped == [True] * 4 + [True, False, False] * 3   # t = 0 .. 3, then t - 4 a multiple of 3


def test_bad_schedule_values():
    with pytest.raises(ValueError, match="late_batch"):
        MLP(1, 2, 2, late_batch=0)
    with pytest.raises(ValueError, match="average"):
        MLP(1, 2, 2, average=1.0)
    with pytest.raises(ValueError, match="late_every"):
        MLP(1, 2, 2, late_every=0)
    with pytest.raises(ValueError, match="kernel"):
        MLP(1, 2, 2, kernel="fast")
