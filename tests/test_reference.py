"""gbtorch's batched loops against the independent NumPy reference (benchmarks/reference.py), sample by sample.

Both sides get the same random draws (trial b's counter-based streams) and the same world; after every
sample the commanded and executed q, the observation, the weight, the perturbation [A | b] and every LLM
unit (prototype, W, o) must agree to float64 rounding (1e-7 relative), for B = 1 and B = 3, for every LLM rule and
both kernels (eager, and llm_fused.py's numba kernel where numba is installed), over runs
that contain homeward movements, path restarts and unit insertions (asserted, so a run cannot pass
vacuously). Algorithm 1 is checked epoch by epoch on the ch. 5 tasks.
"""
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import reference as ref  # noqa: E402

from gbtorch.babbling import fused  # noqa: E402
from gbtorch.babbling.epochs import epoch_goal_babbling, height_task, make_polynomial, planar_task  # noqa: E402
from gbtorch.babbling.goals import bha_goal_grid, planar_grid_goals  # noqa: E402
from gbtorch.babbling.online import ModifiedParams, OnlineGoalBabbling, OnlineParams, make_loop  # noqa: E402
from gbtorch.babbling.perturbation import planar_sigma  # noqa: E402
from gbtorch.learners import llm_fused  # noqa: E402
from gbtorch.learners.internal import InternalCoordinates, psi  # noqa: E402
from gbtorch.learners.llm import LocallyLinearMap  # noqa: E402
from gbtorch.plants import PlanarArm  # noqa: E402
from gbtorch.plants.bha import BionicHandlingAssistant  # noqa: E402
from gbtorch.rng import TrialRNG  # noqa: E402

D64 = torch.float64
RTOL, ATOL = 1e-7, 1e-10  # w divides by small action steps: the two sides' rounding reaches ~3e-9 there
KERNELS = ["eager", pytest.param("fused", marks=pytest.mark.skipif(not llm_fused.AVAILABLE, reason="needs numba"))]


class TrialDraws:
    """Trial `trial`'s draws from gbtorch's counter-based streams, handed to the reference one by one."""

    def __init__(self, seed, trial, goal_stream, home_stream):
        self.rng = TrialRNG(seed, [trial], dtype=D64)
        self.goal_stream, self.home_stream = goal_stream, home_stream

    def goal(self, t):
        return float(self.rng.uniform(self.goal_stream, t)[0])

    def home(self, t):
        return float(self.rng.uniform(self.home_stream, t)[0])

    def init(self, shape):
        return self.rng.once_normal("perturbation/init", shape)[0].numpy()

    def walk(self, t, shape):
        return self.rng.normal("perturbation/walk", t, shape)[0].numpy()


def numpy_step(plant):
    """The plant's own execution and FK for one trial (the reference may take the world from the plant)."""
    def step(q_cmd):
        q, x = plant.step(torch.as_tensor(q_cmd, dtype=D64)[None])
        return q[0].numpy(), x[0].numpy()
    return step


def trace_gbtorch(loop, learner, samples):
    """Run the batched loop; per sample: q_cmd, q, x (plant side), the learner's input, w, [A | b], LLM units."""
    out, cur = [], {}
    plant_step, learn = loop.plant.step, learner.learn

    def step(q_cmd):
        q, x = plant_step(q_cmd)
        cur.update(q_cmd=q_cmd.clone(), q=q.clone(), x=x.clone())
        return q, x

    def recording_learn(x, q, w, lr):
        cur.update(x_learn=x.clone(), w=w.clone(), path="learner.learn")
        learn(x, q, w, lr)

    def recording_fused(*args):                      # babbling/fused.py's sample: the LLM step inside its kernel
        res = fused_learn(*args)
        cur.update(x_learn=torch.from_numpy(args[19].copy()), w=torch.from_numpy(args[22].copy()), path="fused")
        return res

    loop.plant.step, learner.learn = step, recording_learn
    fused_learn, fused.learn = fused.learn, recording_fused
    try:
        return _trace(loop, learner, samples, cur, out)
    finally:
        fused.learn = fused_learn


def _trace(loop, learner, samples, cur, out):
    for _ in range(samples):
        loop.sample()
        ab = loop.perturbation.ab
        cur.update(A=ab[..., :-1].clone(), b=ab[..., -1].clone(), goal_directed=None)
        units = []
        for b in range(loop.trials):
            K = int(learner.count[b])
            units.append((learner.prototypes[b, :K].clone(), learner.W[b, ..., :K].permute(2, 0, 1).clone(),
                          learner.o[b, :, :K].T.clone()))
        cur["units"] = units
        out.append(dict(cur))
    return out


def trace_reference(run, g, samples):
    out = []

    def record(t, s):
        out.append(dict(s, units=(g.P.copy(), g.W.copy(), g.o.copy())))

    run(g, samples, record)
    return out


def assert_same(gb, rf, b, learn_key):
    """First sample and quantity where trial b of gbtorch and the reference disagree, as one assertion."""
    assert len(gb) == len(rf)
    for t, (s, r) in enumerate(zip(gb, rf)):
        pairs = [("q_cmd", s["q_cmd"][b], r["q_cmd"]), ("q", s["q"][b], r["q"]), ("x", s["x"][b], r["x"]),
                 ("x_learn", s["x_learn"][b], r[learn_key]), ("w", s["w"][b], r["w"]),
                 ("A", s["A"][b], r["A"]), ("b", s["b"][b], r["b"])]
        P, W, o = s["units"][b]
        assert P.shape[0] == len(r["units"][0]), f"sample {t}: {P.shape[0]} units, reference {len(r['units'][0])}"
        pairs += [("prototypes", P, r["units"][0]), ("W", W, r["units"][1]), ("o", o, r["units"][2])]
        for name, got, want in pairs:
            np.testing.assert_allclose(np.asarray(got.detach() if torch.is_tensor(got) else got), want, rtol=RTOL, atol=ATOL,
                                       err_msg=f"trial {b}, sample {t}: {name} differs from the reference")


def coverage(rf):
    """(homeward samples, goal-directed movements begun after a homeward one, units at the end)."""
    gd = [s["goal_directed"] for s in rf]
    restarts = sum(1 for a, c in zip(gd, gd[1:]) if not a and c)
    return gd.count(False), restarts, len(rf[-1]["units"][0])


# -- Algorithm 2 -----------------------------------------------------------------------------------------
ALG2_SAMPLES = 600


def alg2_case(trials, rule, sigma_b, lr=0.1, kernel="eager"):
    plant = PlanarArm(5, dtype=D64)
    s = planar_sigma(5)
    params = OnlineParams(sigma=s, sigma_delta=0.1 * s, sigma_b=sigma_b, sigma_delta_b=None if sigma_b is None else
                          0.1 * sigma_b, p_home=0.3, lr=lr)
    goals = planar_grid_goals(D64)
    llm = LocallyLinearMap(len(trials), 2, 5, plant.home, plant.home_outcome(), radius=0.1, capacity=4, rule=rule,
                           kernel=kernel, dtype=D64)                  # capacity 4: the runs grow it
    loop = OnlineGoalBabbling(plant, llm, goals, params, seed=4, trials=trials)
    return plant, params, goals, loop, llm


@pytest.mark.parametrize("rule, lr", [("local", 0.1), ("gradient", 0.1), ("annealed", 0.1), ("blend", 0.1),
                                      ("blend", 0.15), ("blend", 0.3)])    # blend: no, half and full boost
@pytest.mark.parametrize("trials", [[2], [0, 1, 2]])
@pytest.mark.parametrize("sigma_b", [None, 0.09])
@pytest.mark.parametrize("kernel", KERNELS)
def test_algorithm2_matches_reference_sample_by_sample(trials, rule, lr, sigma_b, kernel):
    plant, p, goals, loop, llm = alg2_case(trials, rule, sigma_b, lr, kernel)
    gb = trace_gbtorch(loop, llm, ALG2_SAMPLES)
    # the fused kernel runs the whole sample (babbling/fused.py) wherever numba is installed
    assert {s["path"] for s in gb} == {"fused" if kernel == "fused" else "learner.learn"}
    q_home, x_home = plant.home.numpy(), plant.home_outcome().numpy()
    for b, tid in enumerate(trials):
        def run(g, samples, record):
            ref.online_goal_babbling(lambda q: (q, ref.planar_fk(q)), g, goals.numpy(), q_home, x_home, samples,
                                     TrialDraws(4, tid, "online/goal", "online/home"), L=p.L, p_home=p.p_home,
                                     sigma=p.sigma, sigma_delta=p.sigma_delta, sigma_b=p.sigma_b,
                                     sigma_delta_b=p.sigma_delta_b, eta=p.lr, record=record)
        rf = trace_reference(run, ref.LLM(q_home, x_home, 0.1, rule), ALG2_SAMPLES)
        home, restarts, units = coverage(rf)
        assert home >= 25 and restarts >= 1 and units >= 5, f"trial {tid}: run does not cover the loop's branches"
        assert_same(gb, rf, b, "x")
    assert llm.capacity > 4, "the run never grew the LLM's capacity"


# -- Algorithm 3 -----------------------------------------------------------------------------------------
ALG3_SAMPLES = 500


def bha_case(trials, rule, kernel="eager"):
    """The BHA in psi coordinates with Table 7.2's parameters (p_home raised so homeward movements occur)."""
    plant = BionicHandlingAssistant(dtype=D64)
    params = OnlineParams.bha(p_home=0.5)
    goals = bha_goal_grid(dtype=D64)
    inner = LocallyLinearMap(len(trials), 3, 9, plant.home, psi(plant.home_outcome()), radius=0.1, rule=rule,
                             kernel=kernel, dtype=D64)
    loop = make_loop(plant, InternalCoordinates(inner), goals, params, seed=3, trials=trials)
    return plant, params, goals, loop, inner, ref.psi


def planar_alg3_case(trials, rule, kernel="eager"):
    """Alg. 3 on a planar arm with joint limits, cartesian coordinates: commanded and executed q differ."""
    plant = PlanarArm(3, dtype=D64, home=[0.3, 0.3, 0.3], lower=[-0.6] * 3, upper=[0.6] * 3)
    params = ModifiedParams(delta_psi=0.02, delta_q=0.03, p_home=0.5, sigma=0.05, sigma_delta=0.005, sigma_b=0.02,
                          sigma_delta_b=0.002, lr=0.1)
    goals = torch.tensor([[0.6, 0.2], [0.3, 0.5], [0.7, -0.1], [0.5, 0.0]], dtype=D64)
    llm = LocallyLinearMap(len(trials), 2, 3, plant.home, plant.home_outcome(), radius=0.1, rule=rule, kernel=kernel,
                           dtype=D64)
    loop = make_loop(plant, llm, goals, params, seed=5, trials=trials)
    return plant, params, goals, loop, llm, lambda x: x


@pytest.mark.parametrize("rule", ["local", "gradient", "annealed", "blend"])
@pytest.mark.parametrize("trials", [[1], [0, 1, 2]])
@pytest.mark.parametrize("case", [bha_case, planar_alg3_case], ids=["bha-psi", "planar-limits"])
@pytest.mark.parametrize("kernel", KERNELS)
def test_algorithm3_matches_reference_sample_by_sample(case, trials, rule, kernel):
    plant, p, goals, loop, learner, to_psi = case(trials, rule, kernel)
    gb = trace_gbtorch(loop, learner, ALG3_SAMPLES)
    q_home, x_home = plant.home.numpy(), plant.home_outcome().numpy()
    for b, tid in enumerate(trials):
        def run(g, samples, record):
            ref.modified_online_goal_babbling(numpy_step(plant), g, goals.numpy(), q_home, x_home, samples,
                                              TrialDraws(loop.rng.seed, tid, "online3/goal", "online3/home"),
                                              delta_psi=p.delta_psi, delta_q=p.delta_q, p_home=p.p_home,
                                              sigma=p.sigma, sigma_delta=p.sigma_delta, sigma_b=p.sigma_b,
                                              sigma_delta_b=p.sigma_delta_b, eta=p.lr, psi=to_psi, record=record)
        rf = trace_reference(run, ref.LLM(q_home, to_psi(x_home), 0.1, rule), ALG3_SAMPLES)
        home, restarts, units = coverage(rf)
        assert home >= 10 and restarts >= 1 and units >= 2, f"trial {tid}: run does not cover the loop's branches"
        clamped = sum(not np.allclose(s["q_cmd"], s["q"]) for s in rf)
        assert clamped >= 10, "commanded and executed q never differ: the test would not see q* used for learning"
        assert_same(gb, rf, b, "psi" if to_psi is ref.psi else "x")


# -- Algorithm 1 -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("task_name", ["height", "planar2d"])
def test_algorithm1_matches_reference_epoch_by_epoch(task_name):
    task = height_task(2) if task_name == "height" else planar_task(3, K=4, L=5)
    plant = PlanarArm(task.plant.m, coords=task.plant.coords, home=task.plant.home.tolist(), dtype=D64)  # links 1/m in float64
    goals = task.goals.double()
    trials, V, R, lr, epochs = [0, 1], 6, 0.2, 0.2, 4
    g0 = make_polynomial(task, len(trials), degree=3, seed=1).double()
    q_home, x_home = plant.home.numpy(), plant.home_outcome().numpy()
    m, n = plant.action_dim, plant.outcome_dim
    for E in range(1, epochs + 1):
        g = make_polynomial(task, len(trials), degree=3, seed=1).double()
        epoch_goal_babbling(plant, g, goals, task.path, E, variations=V, radius=R, lr=lr, seed=2)
        for b, tid in enumerate(trials):
            rng = TrialRNG(2, [tid], dtype=D64)
            if task_name == "height":
                path = lambda ep: ref.linear_path(np.array([[-1.0], [1.0]]), 25)  # noqa: E731
            else:
                path = lambda ep: ref.linear_path(  # noqa: E731
                    goals.numpy()[np.minimum((rng.uniform("epoch_path", ep, (4,))[0].numpy() * len(goals)).astype(int),
                                             len(goals) - 1)], 5)
            variation = lambda ep: (rng.normal("epoch_A", ep, (V, m, n))[0].numpy(),  # noqa: E731
                                    rng.normal("epoch_b", ep, (V, m))[0].numpy())
            fk = (lambda q: ref.planar_fk(q)[1:]) if task_name == "height" else ref.planar_fk
            r = ref.Polynomial(g0.weight[b].detach().numpy(), 3)
            ref.epoch_goal_babbling(lambda q: (q, fk(q)), r, goals.numpy(), q_home, x_home, E, path, variation,
                                    V=V, R=R, lr=lr)
            np.testing.assert_allclose(g.weight[b].detach().numpy(), r.W, rtol=RTOL, atol=ATOL,
                                       err_msg=f"{task_name}: trial {tid} after {E} epochs")
            assert not np.allclose(r.W, g0.weight[b].detach().numpy(), atol=1e-4), "the epochs did not learn"
