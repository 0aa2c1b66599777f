"""The fused LLM kernel (gbtorch/learners/llm_fused.py, issue 28) against the eager path, and its promises.

tests/test_reference.py holds both kernels to the NumPy reference sample by sample in float64. Here: float32
agrees with the eager path to a measured tolerance (open loop, the same samples fed to both; after 1000 samples
the largest relative difference measured 3.6e-6 over the rules and rates below, so 1e-5 is the bound); the
N-point forward; B-independence and resume bit for bit; the fallback without numba; `[learner] kernel`, with
"fused" the run default where numba is installed and "eager" the constructor's (old checkpoints); and the
eager forward's chunking.
"""
import warnings

import pytest
import torch

from gbtorch.babbling.goals import planar_grid_goals
from gbtorch.babbling.online import OnlineGoalBabbling, OnlineParams
from gbtorch.babbling.perturbation import planar_sigma
from gbtorch.learners import llm_fused
from gbtorch.learners.llm import LocallyLinearMap
from gbtorch.plants import PlanarArm
from gbtorch.spec.learners import LEARNERS, from_record, record, task_for

needs_numba = pytest.mark.skipif(not llm_fused.AVAILABLE, reason="the fused kernel needs numba")
RULES = ["local", "gradient", "annealed", "blend"]
F32_RTOL = 1e-5         # measured 3.6e-6 (max |fused - eager| / max |eager| over W, o and g after 1000 samples)


def _pair(rule, B=8, n=2, m=20, capacity=4, dtype=torch.float32, seed=0):
    g = torch.Generator().manual_seed(seed)
    home = torch.randn(m, generator=g, dtype=dtype)
    return [LocallyLinearMap(B, n, m, home=home, x_home=torch.zeros(n, dtype=dtype), radius=0.1, capacity=capacity,
                             rule=rule, kernel=k, dtype=dtype) for k in ("eager", "fused")], g


def _feed(llms, g, samples, lr, dtype=torch.float32):
    B, n, m = llms[0].trials, llms[0].in_dim, llms[0].out_dim
    with torch.no_grad():
        for _ in range(samples):
            x = torch.rand(B, n, generator=g, dtype=dtype)
            q = llms[0].home + 0.3 * torch.randn(B, m, generator=g, dtype=dtype)
            w = torch.rand(B, generator=g, dtype=dtype)
            for llm in llms:
                llm.learn(x, q, w, lr)


def _rel(got, want):
    return float((got - want).abs().max() / want.abs().max())


@needs_numba
@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("lr", [0.1, 0.3])
def test_float32_agrees_with_the_eager_path(rule, lr):
    (eager, fused), g = _pair(rule)
    _feed((eager, fused), g, 1000, lr)
    K = int(eager.count.max())
    assert K > 4 and fused.capacity >= K and torch.equal(eager.count, fused.count)   # grew, same insertions
    xe = torch.rand(8, 25, 2, generator=g)
    with torch.no_grad():
        for name, got, want in [("W", fused.W[..., :K], eager.W[..., :K]), ("o", fused.o[..., :K], eager.o[..., :K]),
                                ("g", fused(xe), eager(xe)), ("g1", fused(xe[:, 0]), eager(xe[:, 0]))]:
            assert _rel(got, want) < F32_RTOL, f"{name}: {_rel(got, want):.2e}"
        if rule in ("annealed", "blend"):
            assert _rel(fused.resp[:, :K], eager.resp[:, :K]) < F32_RTOL


@needs_numba
@pytest.mark.parametrize("rule", RULES)
def test_float64_forward_and_step_equal_the_eager_path_at_rounding(rule):
    (eager, fused), g = _pair(rule, capacity=1, dtype=torch.float64)
    _feed((eager, fused), g, 300, 0.2, torch.float64)
    K = int(eager.count.max())
    assert torch.equal(eager.count, fused.count) and torch.equal(eager.prototypes[:, :K], fused.prototypes[:, :K])
    torch.testing.assert_close(fused.W[..., :K], eager.W[..., :K], rtol=1e-11, atol=1e-12)
    xe = torch.rand(8, 3, 7, 2, generator=g, dtype=torch.float64)          # (B, ..., n): any number of points
    with torch.no_grad():
        torch.testing.assert_close(fused(xe), eager(xe), rtol=1e-12, atol=1e-13)


def _loop(trials, kernel="fused", rule="blend", dtype=torch.float32):
    plant = PlanarArm(5, dtype=dtype)
    s = planar_sigma(5)
    llm = LocallyLinearMap(len(trials), 2, 5, plant.home, plant.home_outcome(), radius=0.1, capacity=4, rule=rule,
                           kernel=kernel, dtype=dtype)
    return OnlineGoalBabbling(plant, llm, planar_grid_goals(dtype), OnlineParams(sigma=s, sigma_delta=0.1 * s), seed=3,
                              trials=trials)


def _units(llm, b):
    K = int(llm.count[b])
    return llm.prototypes[b, :K], llm.W[b, ..., :K], llm.o[b, :, :K]


@needs_numba
@pytest.mark.parametrize("rule", ["local", "blend"])
def test_trial_bits_do_not_depend_on_the_batch(rule):
    one, four = _loop([2], rule=rule), _loop([0, 1, 2, 3], rule=rule)
    one.run_samples(400)
    four.run_samples(400)
    assert int(one.learner.count[0]) > 4
    for got, want in zip(_units(four.learner, 2), _units(one.learner, 0)):
        assert torch.equal(got, want)


@needs_numba
def test_resume_is_bit_identical():
    straight, first = _loop([0, 1, 2]), _loop([0, 1, 2])
    straight.run_samples(500)
    first.run_samples(250)
    resumed = _loop([0, 1, 2])
    resumed.learner.load_state_dict(first.learner.state_dict())
    resumed.load_state_dict(first.state_dict())
    resumed.run_samples(250)
    for b in range(3):
        for got, want in zip(_units(resumed.learner, b), _units(straight.learner, b)):
            assert torch.equal(got, want)
    assert torch.equal(resumed.x_prev, straight.x_prev)


def test_without_numba_the_fused_kernel_is_the_eager_path(monkeypatch):
    monkeypatch.setattr(llm_fused, "AVAILABLE", False)
    with pytest.warns(UserWarning, match="numba"):
        fallback = _loop([0, 1], kernel="fused")
    eager = _loop([0, 1], kernel="eager")
    fallback.run_samples(200)
    eager.run_samples(200)
    for b in range(2):
        for got, want in zip(_units(fallback.learner, b), _units(eager.learner, b)):
            assert torch.equal(got, want)


def test_the_run_default_is_fused_with_numba_and_records_without_the_key_stay_eager(monkeypatch):
    task = task_for(PlanarArm(3), 2)
    assert LEARNERS["llm"].build({}, task, torch.float32).kernel == ("fused" if llm_fused.AVAILABLE else "eager")
    assert LEARNERS["llm"].build({"kernel": "eager"}, task, torch.float32).kernel == "eager"
    with monkeypatch.context() as mp:                                   # no numba: eager, and no warning
        mp.setattr(llm_fused, "AVAILABLE", False)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert LEARNERS["llm"].build({}, task, torch.float32).kernel == "eager"
    built = LEARNERS["llm"].build({"kernel": "fused"}, task, torch.float32)
    assert built.kernel == "fused" and record(built)["args"]["kernel"] == "fused"
    assert from_record(record(built)).kernel == "fused"                  # its checkpoint resumes fused
    old = record(built)
    del old["args"]["kernel"]                                           # a checkpoint made before issue 28
    assert from_record(old).kernel == "eager"
    with pytest.raises(ValueError, match="kernel"):
        LocallyLinearMap(1, 2, 3, [0.0] * 3, [0.0] * 2, kernel="numba")


def test_eager_forward_never_holds_all_points_at_once(monkeypatch):
    llm, g = _pair("local", B=3, m=4, dtype=torch.float64)
    _feed(llm, g, 100, 0.2, torch.float64)
    eager = llm[0]
    x = torch.rand(3, 40, 2, generator=g, dtype=torch.float64)
    whole = eager(x)
    sizes, outputs = [], eager._outputs
    monkeypatch.setattr(LocallyLinearMap, "CHUNK", 4 * eager.capacity * 3)          # 3 points per chunk
    monkeypatch.setattr(eager, "_outputs", lambda z, Ws, o: sizes.append(z.shape[1]) or outputs(z, Ws, o))
    assert torch.equal(eager(x), whole)
    assert max(sizes) == 3 and sum(sizes) == 40


@needs_numba
def test_the_eager_forward_of_a_fused_learner_sees_the_units_the_kernel_inserted():
    (eager, fused), g = _pair("blend", capacity=256, dtype=torch.float64)     # no growth: the same tensors
    x = torch.rand(8, 5, 2, generator=g, dtype=torch.float64)
    with torch.enable_grad():
        fused(x)                                        # fills the eager path's caches before the kernel learns
    _feed((eager, fused), g, 200, 0.1, torch.float64)
    assert int(fused.count.min()) > 5 and fused.capacity == 256
    with torch.enable_grad():                           # autograd: the eager path (caches), not the kernel
        got = fused(x)
    with torch.no_grad():
        torch.testing.assert_close(got.detach(), fused(x), rtol=1e-12, atol=1e-13)


@needs_numba
def test_a_graph_built_before_a_fused_step_is_refused_as_after_an_in_place_op():
    (_, fused), g = _pair("local", dtype=torch.float64)
    x = torch.rand(8, 2, generator=g, dtype=torch.float64).requires_grad_()
    with torch.enable_grad():
        loss = fused(x).square().sum()                  # dg/dx: autograd saves W
    _feed([fused], g, 1, 0.1, torch.float64)
    with pytest.raises(RuntimeError, match="modified"):           # "... has been modified inplace"
        loss.backward()
