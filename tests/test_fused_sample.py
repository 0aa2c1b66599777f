"""Algorithm 2's sample in two numba passes (gbtorch/babbling/fused.py, issue 28) against the eager loop.

tests/test_reference.py holds it to the NumPy reference sample by sample in float64 (every rule, growth,
homeward movements); tests/test_llm_fused.py holds B-independence and resume bit for bit. Here: float32
against the eager loop with re-exploration on, non-finite readings skipped as the eager loop skips them, a
diverged learner stopped before the plant executes its command, and when the fused sample runs at all.
"""
import copy
import gc
import weakref

import pytest
import torch

from gbtorch.babbling import fused
from gbtorch.babbling.goals import planar_grid_goals
from gbtorch.babbling.loop import LearnerDiverged
from gbtorch.babbling.online import OnlineGoalBabbling, OnlineParams
from gbtorch.babbling.perturbation import planar_sigma
from gbtorch.learners import llm_fused
from gbtorch.learners.llm import LocallyLinearMap
from gbtorch.plants import PlanarArm

pytestmark = pytest.mark.skipif(not llm_fused.AVAILABLE, reason="the fused kernel needs numba")
F32_ATOL = 1e-4        # metres / radians / W entries; measured 1.2e-6 (x_prev), 4.4e-6 (q_prev), 2.5e-6 (W) after 5 movements


def _loop(kernel, plant=None, dtype=torch.float32, trials=(0, 1, 2, 3), **params):
    plant = PlanarArm(5, dtype=dtype) if plant is None else plant
    s = planar_sigma(5)
    llm = LocallyLinearMap(len(trials), 2, 5, plant.home, plant.home_outcome(), radius=0.1, capacity=4, rule="blend",
                           kernel=kernel, dtype=dtype)
    p = OnlineParams(sigma=s, sigma_delta=0.1 * s, p_home=0.3, **params)
    return OnlineGoalBabbling(plant, llm, planar_grid_goals(dtype), p, seed=5, trials=list(trials))


def _counting(monkeypatch):
    calls = []
    real = fused.sample
    monkeypatch.setattr(fused, "sample", lambda loop: calls.append(1) or real(loop))
    return calls


def test_float32_follows_the_eager_loop_with_re_exploration(monkeypatch):
    calls = _counting(monkeypatch)
    params = {"explore_gain": 5.0, "explore_from": 1, "explore_until": 4}      # gain 5 -> 1 inside the run
    a, b = _loop("fused", **params), _loop("eager", **params)
    a.run_movements(5)
    b.run_movements(5)
    assert len(calls) == 5 * a.params.L                  # every sample of the fused learner ran fused, none eager
    assert torch.equal(a.learner.count, b.learner.count) and int(a.learner.count.max()) > 4     # grew
    assert torch.equal(a.goal_directed, b.goal_directed) and not bool(a.goal_directed.all())
    for name in ("x_prev", "q_prev", "xs_prev", "x_end"):
        got, want = getattr(a, name), getattr(b, name)
        assert float((got - want).abs().max()) < F32_ATOL, name
    K = int(a.learner.count.max())
    assert float((a.learner.W[..., :K] - b.learner.W[..., :K]).detach().abs().max()) < F32_ATOL
    assert float((a.perturbation.ab - b.perturbation.ab).abs().max()) < 1e-6


def test_the_eager_kernel_and_autograd_do_not_take_the_fused_sample(monkeypatch):
    calls = _counting(monkeypatch)
    _loop("eager").run_samples(3)
    assert calls == []
    with torch.no_grad():
        assert fused.usable(_loop("fused")) and not fused.usable(_loop("fused", dtype=torch.float64, plant=PlanarArm(5)))

    class Mine(OnlineGoalBabbling):                       # a subclass may override any step: it runs its own
        pass

    plant = PlanarArm(5)
    llm = LocallyLinearMap(1, 2, 5, plant.home, plant.home_outcome(), kernel="fused")
    Mine(plant, llm, planar_grid_goals(), OnlineParams(sigma=0.05, sigma_delta=0.005)).run_samples(3)
    assert calls == []


class Flaky(PlanarArm):
    """Reads NaN for trial 1 at samples 7-9 and +inf in q for trial 2 at sample 8."""

    def __init__(self):
        super().__init__(5)
        self.calls = 0

    def step(self, q_cmd):
        q, x = super().step(q_cmd)
        self.calls += 1
        if 7 <= self.calls <= 9:
            x = x.clone()
            x[1] = float("nan")
        if self.calls == 8:
            q = q.clone()
            q[2, 0] = float("inf")
        return q, x


def test_non_finite_readings_are_skipped_as_in_the_eager_loop():
    a, b = _loop("fused", plant=Flaky()), _loop("eager", plant=Flaky())
    a.run_samples(12)
    b.run_samples(12)
    assert a.skipped == b.skipped == 4
    assert bool(torch.isfinite(a.x_prev).all()) and bool(torch.isfinite(a.learner.W).all())
    assert float((a.x_prev - b.x_prev).abs().max()) < F32_ATOL
    assert torch.equal(a.learner.count, b.learner.count)


def test_a_diverged_learner_is_stopped_before_the_plant_moves():
    loop = _loop("fused", plant=Flaky())
    loop.run_samples(3)
    with torch.no_grad():
        loop.learner.o[2] = float("nan")
    with pytest.raises(LearnerDiverged, match=r"trial\(s\) \[2\]"):
        loop.run_samples(1)
    assert loop.plant.calls == 3 and loop.t == 3


def test_a_deep_copy_mid_run_goes_on_alone_bit_for_bit():
    """compile_loop and sweeps copy loops: the copy's kernels must write the copy's tensors, not the original's."""
    a = _loop("fused")
    a.run_samples(30)
    b = copy.deepcopy(a)
    a.run_samples(40)
    b.run_samples(40)
    assert torch.equal(a.x_prev, b.x_prev) and torch.equal(a.perturbation.ab, b.perturbation.ab)
    assert torch.equal(a.learner.W, b.learner.W) and a.t == b.t == 70


@pytest.mark.parametrize("kernel", ["fused", "eager"])
def test_a_chunk_of_the_walk_is_freed_before_the_next_is_drawn(kernel):
    """At B = 1000, m = 50 a chunk of the walk's normals is 74 MiB: two alive at once were the run's peak."""
    loop = _loop(kernel)
    loop.run_samples(127)
    old = weakref.ref(loop.rng.chunk("perturbation/walk", "normal", 0, (5, 3))[0])
    draw, alive = loop.rng._block, []

    def block(stream, kind, chunk, shape, length):
        if stream == "perturbation/walk":
            gc.collect()
            alive.append(old() is not None)
        return draw(stream, kind, chunk, shape, length)

    loop.rng._block = block
    loop.run_samples(2)                                   # sample 128 draws the next chunk
    assert alive == [False]
