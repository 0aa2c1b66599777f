"""The compiled loop (gbtorch.babbling.compiled) against the eager loop, in float64 so that the two agree to
rounding (in float32 the closed loop amplifies 1e-7 differences into visibly different runs within hundreds
of samples; both are valid runs, but only float64 shows that the formulas are the same).

Each case compiles for 0.5-1.5 minutes on a CPU, so the file runs only with GBTORCH_TEST_COMPILE=1
(inductor caches the graphs on disk: a second run is fast). The eager loop, the default, is held to the
NumPy reference by tests/test_reference.py.
"""
import os
from pathlib import Path

import pytest
import torch
from test_online import FlakySensor  # NaN on every 7th call: a plant with Python-side state (stays eager)

from gbtorch.babbling.compiled import compile_loop
from gbtorch.babbling.goals import planar_grid_goals
from gbtorch.babbling.online import LearnerDiverged, OnlineGoalBabbling, OnlineParams
from gbtorch.babbling.perturbation import planar_sigma
from gbtorch.learners.llm import LocallyLinearMap
from gbtorch.plants import PlanarArm

pytestmark = pytest.mark.skipif(os.environ.get("GBTORCH_TEST_COMPILE") != "1",
                                reason="compiles for minutes on CPU; run with GBTORCH_TEST_COMPILE=1")
D64 = torch.float64


def _loop(trials=2, m=3, seed=4, rule="local", plant=None, dtype=D64, capacity=64):
    plant = plant or PlanarArm(m, dtype=dtype)
    s = planar_sigma(m)
    llm = LocallyLinearMap(trials, 2, m, plant.home, plant.home_outcome(), rule=rule, capacity=capacity, dtype=dtype)
    return OnlineGoalBabbling(plant, llm, planar_grid_goals(dtype), OnlineParams(sigma=s, sigma_delta=0.1 * s), seed)


def _state(loop):
    g, K = loop.learner, int(loop.learner.count.max())
    return {"W": g.W[..., :K], "o": g.o[..., :K], "P": g.prototypes[:, :K], "count": g.count, "ab": loop.perturbation.ab,
            "x_prev": loop.x_prev, "q_prev": loop.q_prev, "x_end": loop.x_end, "gd": loop.goal_directed,
            **({"resp": g.resp[:, :K]} if g.rule in ("annealed", "blend") else {})}


def _assert_close(a, b, rtol=1e-9, atol=1e-11):
    for k, v in _state(a).items():
        w = _state(b)[k]
        assert v.shape == w.shape, k
        if v.is_floating_point():
            torch.testing.assert_close(v.detach(), w.detach(), rtol=rtol, atol=atol, msg=lambda s: f"{k}: {s}")
        else:
            assert torch.equal(v, w), k


@pytest.mark.parametrize("rule", ["local", "gradient", "annealed", "blend"])
def test_compiled_follows_the_eager_loop_movement_by_movement(rule):
    eager, comp = _loop(rule=rule), compile_loop(_loop(rule=rule))
    assert comp.compiled.fused and comp.compiled.block == 5         # the plant inside, 5 samples per call
    homeward = 0
    for _ in range(14):
        homeward += int((~eager.goal_directed).sum())
        eager.run_movements(1)
        comp.run_movements(1)
        _assert_close(comp, eager)
    assert homeward >= 1 and int(eager.learner.count.min()) >= 3    # homeward movements and unit insertions ran


def test_compiled_grows_capacity_outside_the_graph_and_mixes_with_eager_samples():
    """Capacity 4 grows while compiled blocks of 5 and eager single samples (run_samples(3)) alternate; the
    compiled loop grows earlier (it keeps room for a block's insertions), which changes no number."""
    eager, comp = _loop(capacity=4), compile_loop(_loop(capacity=4))
    for n in (3, 25 * 3 + 1, 3, 25 * 4 - 7):
        eager.run_samples(n)
        comp.run_samples(n)
        _assert_close(comp, eager)
    assert comp.learner.capacity >= eager.learner.capacity > 4 and int(comp.learner.count.max()) > 4


def test_compiled_with_an_eager_plant_skips_non_finite_samples_as_the_eager_loop():
    eager, comp = _loop(plant=FlakySensor(3, dtype=D64)), compile_loop(_loop(plant=FlakySensor(3, dtype=D64)))
    assert not comp.compiled.fused and comp.compiled.block == 1
    eager.run_movements(6)
    comp.run_movements(6)
    assert comp.skipped == eager.skipped == 2 * (6 * 25 // 7)
    assert all(torch.isfinite(p).all() for p in comp.learner.parameters())
    _assert_close(comp, eager)


def test_compiled_diverged_learner_raises_at_the_movement_end_and_other_trials_learn_on():
    loop = compile_loop(_loop())
    loop.run_movements(1)
    with torch.no_grad():
        loop.learner.o[1] = float("nan")
    W0 = loop.learner.W[0].clone()
    with pytest.raises(LearnerDiverged, match=r"trial\(s\) \[1\].*lower the learning rate"):
        loop.run_movements(1)
    assert loop.t == 50 and loop.skipped == 25                       # at the movement end, trial 1 skipped
    assert torch.isfinite(loop.learner.W[0]).all() and not torch.equal(loop.learner.W[0], W0)   # trial 0 learned on


def test_compiled_resume_is_bit_identical():
    whole = compile_loop(_loop())
    whole.run_movements(12)
    first = compile_loop(_loop())
    first.run_movements(7)
    again = _loop()
    again.learner.load_state_dict(first.learner.state_dict())
    again.load_state_dict(first.state_dict())
    compile_loop(again).run_movements(5)
    for k, v in _state(whole).items():
        assert torch.equal(v, _state(again)[k]), k


def test_compiled_trials_depend_on_the_batch_only_at_rounding():
    """[limitation] inductor's kernels depend on B (vectorised over trials or units by size), so trial b of a
    compiled run agrees across B to rounding, not bit for bit as in the eager loop."""
    small, big = compile_loop(_loop(trials=2)), compile_loop(_loop(trials=3))
    small.run_movements(6)
    big.run_movements(6)
    for k, v in _state(small).items():
        w = _state(big)[k][:2]
        if k in ("W", "o", "P"):
            w = w[..., : v.shape[-1]] if k != "P" else w[:, : v.shape[1]]
        torch.testing.assert_close(v.detach(), w.detach(), rtol=1e-9, atol=1e-11)


def _train_rows(tmp_path, name, compile, stop=None):
    from gbtorch import config as C
    from gbtorch.train import train

    cfg = C.load_preset(Path(__file__).resolve().parents[1] / "robots" / "planar5.toml")
    cfg["run"].update(trials=2, movements=12, eval_every=4, dtype="float64")
    summary = train(cfg, tmp_path / name, quiet=True, plots=False, compile=compile, stop=stop)
    rows = (tmp_path / name / "metrics.csv").read_text().splitlines()[1:]
    return summary, torch.tensor([[float(v) for v in r.split(",")] for r in rows], dtype=D64)


def test_train_compile_gives_the_eager_metrics_and_stops_at_movement_ends(tmp_path):
    """`train --compile`: the same learning curve as eager to rounding (float64), and a stop request during a
    movement takes effect at that movement's end."""
    eager, e_rows = _train_rows(tmp_path, "eager", False)
    loops = []
    comp, c_rows = _train_rows(tmp_path, "comp", True, stop=lambda loop: loops.append(loop) and False)
    assert getattr(loops[0], "compiled", None) is not None and len(loops) == 12     # compiled, checked per movement
    assert e_rows.shape == c_rows.shape == (4, 8) and eager["samples"] == comp["samples"]
    torch.testing.assert_close(c_rows, e_rows, rtol=1e-9, atol=1e-12)
    assert e_rows[-1, 2] < 0.8 * e_rows[0, 2]                               # it learned: the curve is not flat
    stopped, _ = _train_rows(tmp_path, "stop", True, stop=lambda loop: loop.t >= 137)
    L = 25
    assert stopped["interrupted"] and stopped["samples"] == (137 // L + 1) * L


def test_a_graph_dynamo_refuses_mid_run_leaves_the_loop_eager_with_the_same_numbers():
    """Past dynamo's recompile limit (a new capacity after growth, in a process that compiled many loops) the loop
    warns once and goes on eager, with the numbers of the eager loop; compile_loop raises the limit to RECOMPILES."""
    from gbtorch.babbling import compiled

    eager, comp = _loop(capacity=4), compile_loop(_loop(capacity=4))
    assert torch._dynamo.config.recompile_limit >= compiled.RECOMPILES
    eager.run_movements(1)
    comp.run_movements(1)
    limit = torch._dynamo.config.recompile_limit
    torch._dynamo.config.recompile_limit = 1                 # every graph _samples already has counts
    try:
        for lp in (eager, comp):
            lp.learner._grow_capacity(37)                    # a capacity no other test compiled: a new shape
        with pytest.warns(UserWarning, match="goes on eager"):
            for _ in range(6):
                eager.run_movements(1)
                comp.run_movements(1)
    finally:
        torch._dynamo.config.recompile_limit = limit
    assert comp.compiled.eager and comp.learner.capacity == 37
    _assert_close(comp, eager)
