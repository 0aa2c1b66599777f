"""Real robots from the `robots` extra (example-robot-data, pybullet_data): short names, presets,
FK against pytorch-kinematics and yourdfpy, irrelevant joints of the humanoid, a short training run."""
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from gbtorch import config as C
from gbtorch.plants.robots import ROBOTS, available, resolve_urdf

ROOT = Path(__file__).resolve().parents[1]
PRESETS = ["ur5", "panda", "iiwa", "humanoid"]
D = torch.float64


def _need(name):
    """Skip unless the robot's package is installed. example-robot-data ships no importable module (its
    wheel holds data under cmeel.prefix), so `available()` checks the installed distribution instead of
    pytest.importorskip; pybullet's robots need the `pybullet_data` module."""
    if ROBOTS[name][0] == "pybullet_data":
        pytest.importorskip("pybullet_data", reason="pip install -e .[robots]")
    if not available().get(name, False):
        pytest.skip(f"robot {name!r} not installed (pip install -e .[robots])")


def _preset(name):
    cfg = C.load_preset(ROOT / "robots" / f"{name}.toml")
    _need(cfg["plant"]["robot"])
    return cfg


def _random_q(plant, n, seed):
    lo = torch.where(torch.isfinite(plant.lower), plant.lower, torch.full_like(plant.lower, -math.pi))
    hi = torch.where(torch.isfinite(plant.upper), plant.upper, torch.full_like(plant.upper, math.pi))
    return lo + (hi - lo) * torch.rand(n, plant.action_dim, dtype=plant.home.dtype,
                                       generator=torch.Generator().manual_seed(seed))


def test_short_names_resolve_offline():
    ok = available()
    if not any(ok.values()):
        pytest.skip("no robot package installed (pip install -e .[robots])")
    for name, good in ok.items():
        if good:
            p = resolve_urdf(name)
            assert p.is_file() and p.suffix == ".urdf"
    assert resolve_urdf(ROOT / "urdf" / "planar_3.urdf").name == "planar_3.urdf"
    with pytest.raises(FileNotFoundError, match="unknown robot 'r2d3'"):
        resolve_urdf("r2d3")
    with pytest.raises(FileNotFoundError, match="URDF file not found"):
        resolve_urdf("nowhere/robot.urdf")
    assert {"ur5", "panda", "iiwa", "talos", "icub", "human"} <= set(ROBOTS)


@pytest.mark.parametrize("name", PRESETS)
def test_preset_loads_fk_matches_pk(name, capfd):
    cfg = _preset(name)
    plant = C.build_plant(cfg["plant"], D)
    ref = C.build_plant({**cfg["plant"], "backend": "pk"}, D)
    out, err = capfd.readouterr()
    assert "Unknown tag" not in out + err and out == ""
    q = _random_q(plant, 256, 0)
    assert (plant(q) - ref(q)).abs().max() < 1e-6
    goals = C.build_goals(cfg["goals"], plant.outcome_dim, plant=plant, dtype=D)   # validated: no error
    assert goals.shape[1] == 3
    assert float(torch.cdist(plant.home_outcome()[None], goals).min()) < 0.2


@pytest.mark.parametrize("name", ["ur5", "panda", "humanoid"])
def test_preset_fk_matches_yourdfpy(name):
    yourdfpy = pytest.importorskip("yourdfpy")
    cfg = _preset(name)
    plant = C.build_plant(cfg["plant"], D)
    robot = yourdfpy.URDF.load(str(resolve_urdf(cfg["plant"]["robot"])), build_scene_graph=True, load_meshes=False,
                               build_collision_scene_graph=False, load_collision_meshes=False)
    for qi in _random_q(plant, 5, 1):
        robot.update_cfg(dict(zip(plant.joints, qi.tolist())))
        ref = robot.get_transform(plant.ee_link, robot.base_link)[:3, 3]
        assert np.allclose(plant(qi[None])[0].numpy(), ref, atol=1e-6)


def test_humanoid_irrelevant_joints_have_zero_effect():
    cfg = _preset("humanoid")
    plant = C.build_plant(cfg["plant"], D)
    off = [i for i, j in enumerate(plant.joints) if j.startswith(("arm_left", "head"))]
    assert len(off) == 9 and plant.action_dim == 18 and plant.off_branch == off
    q = _random_q(plant, 64, 2)
    q2 = q.clone()
    q2[:, off] = _random_q(plant, 64, 3)[:, off]
    assert torch.equal(plant(q), plant(q2))
    on = [i for i in range(18) if i not in off]
    q3 = q.clone()
    q3[:, on[3]] += 0.3                                   # a right-arm joint does move the hand
    assert float((plant(q3) - plant(q)).norm(dim=-1).min()) > 1e-3


def test_other_shipped_robots_load_and_match_pk(capfd):
    cases = [("icub", "r_gripper"), ("human", "right_hand"), ("panda_pybullet", "panda_grasptarget"),
             ("xarm7", None), ("z1", None), ("so101", None), ("ur10", "tool0")]
    done = 0
    for name, ee in cases:
        if not available().get(name):
            continue
        if ee is None:                                    # the link farthest down the tree
            from gbtorch.plants.urdf import _read_text, kinematic_urdf, load_robot

            r = load_robot(kinematic_urdf(_read_text(resolve_urdf(name))))
            parent = {j.child: j.parent for j in r.robot.joints}

            def dep(l):
                return 0 if l not in parent else 1 + dep(parent[l])
            ee = max((l.name for l in r.robot.links), key=dep)
        a = C.build_plant({"robot": name, "ee": ee}, D)
        b = C.build_plant({"robot": name, "ee": ee, "backend": "pk"}, D)
        q = _random_q(a, 64, 4)
        assert (a(q) - b(q)).abs().max() < 1e-6, name
        done += 1
    out, err = capfd.readouterr()
    assert "Unknown tag" not in out + err
    if not done:
        pytest.skip("no robot package installed")


def test_train_runs_a_preset(tmp_path):
    """20 movements of the UR5 preset already cut D^X clearly, in every trial (measured: 0.192 -> 0.106 m, ratio 0.55)."""
    import csv
    import json

    _preset("ur5")
    import train

    rc = train.main([str(ROOT / "robots" / "ur5.toml"), "--trials", "2", "--movements", "20", "--eval-every", "4",
                     "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["movements"] == 20 and s["samples"] == 20 * 25
    assert s["dx_final_median"] < 0.7 * s["dx0_median"]
    rows = list(csv.DictReader((tmp_path / "metrics.csv").open()))
    assert [int(r["movement"]) for r in rows] == [0, 4, 8, 12, 16, 20]
    dx0 = float(rows[0]["dx_median"])
    assert float(rows[-1]["dx_q90"]) < 0.7 * dx0          # the worse trial too, not only the median
    assert float(rows[-1]["dx_median"]) < min(float(r["dx_median"]) for r in rows[:-1])  # still falling at the end
