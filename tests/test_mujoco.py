"""MujocoPlant (issue 22): the URDF chain executed by MuJoCo. Each test compares against an independent number:
the kinematic FK, the static torque balance of gravity, the same trial in another batch, an uninterrupted run."""
from __future__ import annotations

import copy
import math
import sys

import pytest
import torch

mujoco = pytest.importorskip("mujoco")

from gbtorch.babbling.online import OnlineParams, make_loop  # noqa: E402
from gbtorch.checkpoint import load_checkpoint, restore, save_checkpoint  # noqa: E402
from gbtorch.errors import guarded, message, user_errors  # noqa: E402
from gbtorch.learners.llm import LocallyLinearMap  # noqa: E402
from gbtorch.plants.mujoco import MujocoPlant, SimError  # noqa: E402
from gbtorch.plants.urdf import UrdfPlant  # noqa: E402
from gbtorch.spec.build import build, spec_of  # noqa: E402
from gbtorch.spec.plants import build_plant  # noqa: E402

M1, M2, L1, L2, G = 1.0, 0.5, 0.4, 0.3, 9.81


def link(name, mass, length):
    i = mass * length ** 2 / 12
    return (f'<link name="{name}"><inertial><origin xyz="{length / 2} 0 0"/><mass value="{mass}"/>'
            f'<inertia ixx="1e-4" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial>'
            f'<visual><geometry><mesh filename="package://nowhere/arm.stl"/></geometry></visual></link>')


def joint(name, parent, child, x):
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{x} 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1000" velocity="1"/></joint>')


# two links in the vertical x-z plane, both joints about +y; at q = 0 the arm is horizontal along +x
ARM = ('<robot name="arm2"><link name="base"/>' + link("l1", M1, L1) + link("l2", M2, L2) + '<link name="tip"/>'
       + joint("j1", "base", "l1", 0) + joint("j2", "l1", "l2", L1)
       + f'<joint name="tj" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="{L2} 0 0"/></joint>'
       + '<transmission name="t"><joint name="j1"/></transmission></robot>')
HOME = [0.3, -0.6]
GOALS = torch.tensor([[x, z] for x in (0.45, 0.52, 0.59) for z in (0.0, 0.06, 0.12)])


@pytest.fixture(scope="module")
def arm_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("mj") / "arm2.urdf"
    p.write_text(ARM)
    return str(p)


def plant(arm_file, **kw):
    return MujocoPlant(arm_file, "tip", coords=kw.pop("coords", "xz"), home=kw.pop("home", HOME), **kw)


def test_ideal_servo_executes_the_command_and_matches_the_kinematic_model(arm_file):
    """Gravity off, stiff servos, a long settle: the robot goes where it is told, and MuJoCo's effector is the FK's."""
    p = plant(arm_file, gravity=False, kp=2e3, kv=60.0, settle=3.0, action="measured")
    q_cmd = torch.tensor([[0.5, -0.9], [-0.2, 0.7], [1.1, 0.3]])
    q, x = p.step(q_cmd)
    assert (q - q_cmd).abs().max() < 1e-4
    model = UrdfPlant(arm_file, "tip", coords="xz", home=HOME, dtype=torch.float64)
    assert (x.double() - model.forward(q_cmd.double())).abs().max() < 1e-5
    assert (x.double() - model.forward(q.double())).abs().max() < 1e-6      # outcome = FK of the measured q
    q2, _ = plant(arm_file, gravity=False, kp=2e3, kv=60.0, settle=3.0, action="measured").step(
        torch.tensor([[3.0, -5.0]]))                                          # beyond the limits [-2, 2]
    assert (q2 - torch.tensor([[2.0, -2.0]])).abs().max() < 1e-3             # the set-point was clamped


def test_gravity_sags_by_the_static_torque_over_the_gain(arm_file):
    """At q = 0 the arm is horizontal: gravity turns both joints by +tau/kp (down, about +y) and lowers the tip."""
    kp = 400.0
    p = plant(arm_file, home=[0.0, 0.0], kp=kp, kv=20.0)
    sag, cm = p.static_sag()
    tau1 = G * (M1 * L1 / 2 + M2 * (L1 + L2 / 2))            # moments about j1 and j2 of the horizontal arm
    tau2 = G * M2 * L2 / 2
    assert sag[0] > 0 and sag[1] > 0
    assert sag[0] == pytest.approx(tau1 / kp, rel=0.03) and sag[1] == pytest.approx(tau2 / kp, rel=0.03)
    q, x = p.step(p.home[None])
    assert float(x[0, 1]) < -0.9 * (L1 + L2) * tau1 / kp       # the tip is below the model's z = 0
    assert cm == pytest.approx(float((x[0] - p.forward(p.home)).norm()), rel=0.01)   # info's cm at the effector
    assert torch.equal(q, p.home[None])                        # set-point mode returns the set-point


def small_loop(p, trials, seed=0):
    g = LocallyLinearMap(len(trials), 2, 2, p.home, p.home_outcome(), radius=0.05)
    return make_loop(p, g, GOALS, OnlineParams(lr=0.1), seed=seed, trials=trials)


def test_trial_numbers_do_not_depend_on_B_and_repeat(arm_file):
    a = small_loop(plant(arm_file, kp=30.0, kv=2.0), [0, 1, 2])
    b = small_loop(plant(arm_file, kp=30.0, kv=2.0), [1])
    for lp in (a, b):
        lp.run_movements(6)
    assert torch.equal(a.q_prev[1:2], b.q_prev) and torch.equal(a.x_prev[1:2], b.x_prev)
    sa, sb = a.plant.get_extra_state()["sim"], b.plant.get_extra_state()["sim"]
    assert torch.equal(sa[1:2], sb) and not torch.equal(sa[0], sa[1])
    c = small_loop(plant(arm_file, kp=30.0, kv=2.0), [0, 1, 2])
    c.run_movements(6)
    assert torch.equal(c.plant.get_extra_state()["sim"], sa)


def test_checkpoint_resume_is_bit_identical(arm_file, tmp_path):
    cfg = {"plant": {"type": "mujoco", "urdf": arm_file, "ee": "tip", "coords": "xz", "home": HOME, "kp": [30.0, 20.0],
                     "kv": 2.0, "settle": 0.2}, "goals": {"points": GOALS.tolist()}, "learner": {"radius": 0.05},
           "run": {"trials": 2}}
    full = build(cfg)
    full.loop.run_movements(5)
    part = build(cfg)
    part.loop.run_movements(2)
    save_checkpoint(tmp_path / "c.pt", part.loop, cfg)
    again = restore(load_checkpoint(tmp_path / "c.pt"))
    assert again.plant.describe()["type"] == "mujoco" and again.plant.kp == [30.0, 20.0]
    again.loop.run_movements(3)
    assert torch.equal(again.plant.get_extra_state()["sim"], full.plant.get_extra_state()["sim"])
    assert all(torch.equal(u, v) for u, v in zip(again.model.state_dict().values(), full.model.state_dict().values()))
    assert spec_of(again.loop)["plant"] == spec_of(full.loop)["plant"]


def executed_dx(sim, learner):
    return (sim.reach_from_home(learner(GOALS.expand(learner.trials, *GOALS.shape))) - GOALS).norm(dim=-1).mean(-1)


def test_setpoint_learning_beats_the_model_based_inverse(arm_file):
    """Soft servos (static sag at home about 2 cm): the set-point learner, executed in MuJoCo, reaches the goals
    better than the same learner trained on the ideal kinematic model and executed in MuJoCo."""
    sim = plant(arm_file, kp=30.0, kv=3.0, settle=0.3)
    assert sim.static_sag()[1] > 0.015
    on_sim = small_loop(plant(arm_file, kp=30.0, kv=3.0, settle=0.3), [0, 1, 2])
    on_model = small_loop(UrdfPlant(arm_file, "tip", coords="xz", home=HOME), [0, 1, 2])
    for lp in (on_sim, on_model):
        lp.run_movements(200)
    with torch.no_grad():
        learned, model_based = executed_dx(sim, on_sim.learner), executed_dx(sim, on_model.learner)
    assert float(model_based.median()) > 0.015                  # the model's inverse keeps the sag
    assert float(learned.median()) < float(model_based.median()) / 3


# -- bad input: one line each ------------------------------------------------------------------------------------
def one_line(exc):
    assert isinstance(exc, user_errors()) and "\n" not in message(exc)
    return message(exc)


def test_mujoco_missing_names_the_extra(arm_file, monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(SimError) as e:
        plant(arm_file)
    assert 'pip install -e ".[sim]"' in one_line(e.value)
    sec = {"type": "mujoco", "urdf": arm_file, "ee": "tip", "coords": "xz", "home": HOME}
    assert guarded(lambda a: build_plant(sec) and 0, []) == 2


def test_a_urdf_mujoco_cannot_compile_gives_its_reason_and_the_file(tmp_path):
    bad = tmp_path / "bad.urdf"        # a moving link with a negative mass: kinematics is fine, dynamics is not
    bad.write_text(ARM.replace('<mass value="0.5"/>', '<mass value="-0.5"/>'))
    UrdfPlant(str(bad), "tip", coords="xz")
    with pytest.raises(SimError) as e:
        MujocoPlant(str(bad), "tip", coords="xz")
    line = one_line(e.value)
    assert line.startswith("MuJoCo cannot compile") and str(bad) in line and "mass" in line


@pytest.mark.parametrize("kw, words", [({"kp": 0.0}, "plant.kp must be > 0"), ({"kp": [5.0, -1.0]}, "plant.kp must be > 0"),
                                       ({"settle": 0.0}, "plant.settle must be"), ({"settle": -1}, "plant.settle must be"),
                                       ({"kv": [1.0, math.nan]}, "plant.kv must be finite"),
                                       ({"kp": math.nan}, "plant.kp must be finite"), ({"kp": [1.0]}, "one per action joint"),
                                       ({"action": "commanded"}, "plant.action must be one of setpoint, measured")])
def test_bad_gains_and_settle_are_one_line(arm_file, kw, words):
    sec = {"type": "mujoco", "urdf": arm_file, "ee": "tip", "coords": "xz", "home": HOME, **kw}
    with pytest.raises(user_errors()) as e:
        build_plant(sec)
    assert words in one_line(e.value)


def test_a_blow_up_is_skipped_counted_and_that_trial_restarts_at_home(arm_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                                 # MuJoCo logs its warning to ./MUJOCO_LOG.TXT
    p, ref = plant(arm_file, kp=30.0, kv=2.0), plant(arm_file, kp=30.0, kv=2.0)
    lp, lr = small_loop(p, [0, 1, 2]), small_loop(ref, [0, 1, 2])
    lp.run_samples(10)
    lr.run_samples(10)
    p._datas[1].qvel[0] = 1e30                                  # trial 1's simulation diverges in the next step
    lp.run_samples(1)
    lr.run_samples(1)
    assert lp.skipped == 1 and p.blowups == 1 and lr.skipped == 0
    sim = p.get_extra_state()["sim"]
    assert torch.equal(sim[1], torch.from_numpy(p._home_state))                 # reset to the settled home
    assert torch.equal(sim[[0, 2]], ref.get_extra_state()["sim"][[0, 2]])       # the other trials never noticed
    lp.run_samples(5)                                           # the run goes on, all finite again
    assert lp.skipped == 1 and torch.isfinite(lp.x_prev).all()
    assert copy.deepcopy(p).get_extra_state()["blowups"] == 1
    assert "unstable" in (tmp_path / "MUJOCO_LOG.TXT").read_text()          # it was MuJoCo's own blow-up check


def test_info_sim_prints_the_static_sag(arm_file, capsys):
    from gbtorch import info

    assert info.command([arm_file, "--ee", "tip", "--coords", "xz", "--home", "0,0", "--sim"]) == 0
    line = next(s for s in capsys.readouterr().out.splitlines() if s.startswith("static sag at home"))
    sag = [float(v) for v in line.split("[")[-1].split("]")[0].split(",")]
    tau1 = G * (M1 * L1 / 2 + M2 * (L1 + L2 / 2))          # default kp = 500
    assert sag[0] == pytest.approx(tau1 / 500, rel=0.03) and sag[1] == pytest.approx(G * M2 * L2 / 2 / 500, rel=0.05)
    cm = float(line.split("rad; ")[1].split(" cm")[0])
    assert cm == pytest.approx(100 * plant(arm_file, home=[0.0, 0.0]).static_sag()[1], rel=0.01)


def test_floor_and_primitive_collisions_hold_the_arm_up(tmp_path):
    """Base 0.5 m above the floor, commanded 1.2 rad down (the tip would be at z = -0.15 m): with floor and the
    URDF's box collisions the arm rests on the floor; without (the default) it goes through; meshes stay unread."""
    box = '<collision><origin xyz="{c} 0 0"/><geometry><box size="{s} 0.04 0.04"/></geometry></collision>'
    text = (ARM.replace('<origin xyz="0 0 0"/><axis', '<origin xyz="0 0 0.5"/><axis')
            .replace('</inertial><visual>', '</inertial>' + box.format(c=L1 / 2, s=L1) + '<visual>', 1))
    text = text.replace(f'{link("l2", M2, L2)}', link("l2", M2, L2).replace('</inertial>', '</inertial>'
                        + box.format(c=L2 / 2, s=L2)))
    f = tmp_path / "arm_floor.urdf"
    f.write_text(text)
    cmd = torch.tensor([[1.2, 0.0]])
    free = MujocoPlant(str(f), "tip", coords="xz", home=[0.0, 0.0], kp=200.0, kv=20.0, settle=2.0, gravity=False)
    held = MujocoPlant(str(f), "tip", coords="xz", home=[0.0, 0.0], kp=200.0, kv=20.0, settle=2.0, gravity=False,
                       floor=True, collisions=True)
    z_free, z_held = float(free.step(cmd)[1][0, 1]), float(held.step(cmd)[1][0, 1])
    assert z_free == pytest.approx(0.5 - (L1 + L2) * math.sin(1.2), abs=1e-3)
    assert z_held > -0.005 and held.model.ngeom == 3 and free.model.ngeom == 0
