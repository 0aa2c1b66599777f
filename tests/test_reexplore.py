"""Re-exploration (issue 24): E's amplitude follows OnlineParams.exploration_at, per movement, in both online
algorithms; resume across the window is bit-identical; a checkpoint from before the option resumes without it."""
import copy

import pytest
import torch

from gbtorch import config as C
from gbtorch.babbling.goals import planar_grid_goals
from gbtorch.babbling.online import ModifiedParams, OnlineGoalBabbling, OnlineParams, make_loop
from gbtorch.errors import ConfigError
from gbtorch.learners.llm import LocallyLinearMap
from gbtorch.plants import PlanarArm
from gbtorch.spec.build import build, spec_of, state_of


class Recording(PlanarArm):
    """A planar arm that keeps every command it is sent."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.commands = []

    def step(self, q_cmd):
        self.commands.append(q_cmd.clone())
        return super().step(q_cmd)


def _loop(params: OnlineParams, m=3, trials=2, seed=0):
    plant = Recording(m, dtype=torch.float64)
    llm = LocallyLinearMap(trials, 2, m, plant.home, plant.home_outcome(), dtype=torch.float64)
    return OnlineGoalBabbling(plant, llm, planar_grid_goals(torch.float64), params, seed)


def test_schedule_values_by_hand():
    p = OnlineParams(explore_gain=5.0, explore_from=100, explore_until=1000)
    assert [p.exploration_at(k) for k in (0, 99, 100, 550, 1000, 5000)] == [1.0, 1.0, 5.0, 3.0, 1.0, 1.0]
    assert p.exploration_at(999) == pytest.approx(1 + 4 / 900, rel=1e-15)
    assert OnlineParams(explore_gain=1.0).exploration_at(500) == 1.0     # the thesis's loop: no re-exploration
    d = OnlineParams()                                                    # the default: 5 x from 100 to 1500
    assert [d.exploration_at(k) for k in (99, 100, 800, 1500)] == [1.0, 5.0, 3.0, 1.0]
    assert ModifiedParams(delta_psi=0.01, delta_q=0.002).exploration_at(800) == 1.0   # Algorithm 3: off


def test_command_carries_gain_times_the_perturbation():
    """Same seed, gain 1 and gain 3 from movement 0: the first command's deviation from g(x*) triples."""
    plain = _loop(OnlineParams(sigma=0.05, sigma_delta=0.005))
    boosted = _loop(OnlineParams(sigma=0.05, sigma_delta=0.005, explore_gain=3.0, explore_from=0, explore_until=10))
    g0 = copy.deepcopy(plain.learner).requires_grad_(False)
    xs = torch.lerp(plain.x_start, plain.x_end, 1 / plain.params.L)       # the first sample's x*
    plain.sample()
    boosted.sample()
    e1 = plain.plant.commands[0] - g0(xs)
    e3 = boosted.plant.commands[0] - g0(xs)
    assert float(e1.abs().min()) > 1e-4                                  # a real perturbation to compare
    assert torch.allclose(e3, 3.0 * e1, rtol=1e-12, atol=1e-15)
    # after the window the two loops explore alike again: the factor is 1 at explore_until
    late = OnlineParams(explore_gain=3.0, explore_from=0, explore_until=10)
    assert late.exploration_at(10) == 1.0


def test_algorithm_3_command_carries_the_gain_too():
    def loop(**kw):
        plant = Recording(3, dtype=torch.float64)
        llm = LocallyLinearMap(2, 2, 3, plant.home, plant.home_outcome(), dtype=torch.float64)
        return make_loop(plant, llm, planar_grid_goals(torch.float64),
                         ModifiedParams(sigma=0.05, sigma_delta=0.005, delta_psi=0.01, delta_q=0.002, **kw), 0)
    plain, boosted = loop(), loop(explore_gain=3.0, explore_from=0, explore_until=10)
    g0 = copy.deepcopy(plain.learner).requires_grad_(False)
    plain.sample()
    boosted.sample()
    assert torch.equal(plain.target, boosted.target)                     # (7.1): the same first target
    e1, e3 = (lp.plant.commands[0] - g0(lp.target) for lp in (plain, boosted))
    assert float(e1.abs().min()) > 1e-4
    assert torch.allclose(e3, 3.0 * e1, rtol=1e-12, atol=1e-15)


def test_resume_inside_the_window_is_bit_identical():
    p = OnlineParams(sigma=0.05, sigma_delta=0.005, explore_gain=4.0, explore_from=2, explore_until=8)
    straight = _loop(p)
    straight.run_movements(10)
    first = _loop(p)
    first.run_movements(5)
    second = _loop(p)
    second.learner.load_state_dict(first.learner.state_dict())
    second.load_state_dict(first.state_dict())
    second.run_movements(5)
    assert torch.equal(second.learner.o, straight.learner.o)
    assert torch.equal(second.learner.W, straight.learner.W)
    assert torch.equal(second.perturbation.ab, straight.perturbation.ab)


def _cfg(**babbling):
    return {"plant": {"type": "planar", "dof": 3}, "goals": {"x": [0.3, 0.5], "y": [-0.1, 0.1]},
            "learner": {"type": "llm"}, "babbling": babbling, "run": {"trials": 2, "movements": 2}}


def test_checkpoint_without_the_keys_resumes_without_re_exploration():
    run = build(_cfg(explore_gain=5.0))
    assert run.loop.params.explore_gain == 5.0
    run.loop.run_movements(1)
    spec = spec_of(run.loop)
    assert spec["babbling"]["explore_gain"] == 5.0                     # new checkpoints carry it
    old = {**spec, "babbling": {k: v for k, v in spec["babbling"].items() if not k.startswith("explore_")}}
    assert build(old, state=state_of(run.loop)).loop.params.explore_gain == 1.0
    assert build(spec, state=state_of(run.loop)).loop.params.explore_gain == 5.0


@pytest.mark.parametrize("bad", [{"explore_gain": 0.0}, {"explore_from": 500, "explore_until": 500},
                                 {"explore_from": -1}])
def test_bad_schedule_is_a_config_error(bad):
    with pytest.raises(ConfigError, match="explore"):
        C.build_params(bad)
