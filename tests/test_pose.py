"""Issue 25: pose outcomes (coords "xyz+rot", "xy+theta"): the rotation-vector outcome against a hand-worked case
and scipy's Rotation, fused FK against pytorch-kinematics, the geodesic angle, the pose goal grid, goals files,
the checks (near pi, 90 deg, a 5-DOF arm's missing axis) and resume with pose goals."""
from __future__ import annotations

import json
import math
import warnings

import pytest
import torch
from scipy.spatial.transform import Rotation

from gbtorch import train as T
from gbtorch.babbling.goals import auto_goals, pose_goal_grid
from gbtorch.checkpoint import load_checkpoint
from gbtorch.config import load_preset
from gbtorch.errors import ConfigError
from gbtorch.plants import pose
from gbtorch.plants.urdf import UrdfPlant
from gbtorch.spec.goals import build_goals

D = torch.float64


def arm_urdf(axes, rpy=None) -> str:
    """A serial arm of revolute joints about `axes`, 0.2 m links along x (origins rotated by rpy where given)."""
    lines = ['<?xml version="1.0"?>', '<robot name="arm">', '  <link name="l0"/>']
    for i, a in enumerate(axes, 1):
        r = rpy[i - 1] if rpy else "0 0 0"
        lines += [f'  <link name="l{i}"/>', f'  <joint name="j{i}" type="revolute">', f'    <parent link="l{i - 1}"/>',
                  f'    <child link="l{i}"/>', f'    <origin xyz="{0.0 if i == 1 else 0.2} 0 0" rpy="{r}"/>',
                  f'    <axis xyz="{a}"/>', '    <limit lower="-3" upper="3" effort="1" velocity="1"/>', '  </joint>']
    lines += ['  <link name="tip"/>', '  <joint name="tj" type="fixed">', f'    <parent link="l{len(axes)}"/>',
              '    <child link="tip"/>', '    <origin xyz="0.2 0 0" rpy="0.1 0.2 0.3"/>', '  </joint>', '</robot>']
    return "\n".join(lines)


SIX = arm_urdf(["0 0 1", "0 1 0", "0 1 0", "1 0 0", "0 1 0", "1 0 0"],
               ["0 0 0", "0.3 0 0", "0 0 0.2", "0 -0.4 0", "0.5 0 0", "0 0 0"])


def test_log_map_hand_worked_and_scipy():
    # 90 deg about z: log = (0, 0, pi/2); the cyclic permutation is 120 deg about (1, 1, 1)/sqrt(3)
    Rz = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=D)
    assert torch.allclose(pose.log_so3(Rz), torch.tensor([0, 0, math.pi / 2], dtype=D), atol=1e-15)
    P = torch.tensor([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]], dtype=D)
    assert torch.allclose(pose.log_so3(P), torch.full((3,), 2 * math.pi / 3 / math.sqrt(3), dtype=D), atol=1e-15)
    assert torch.allclose(pose.log_so3(torch.eye(3, dtype=D)), torch.zeros(3, dtype=D))
    flip = torch.diag(torch.tensor([1.0, -1, -1], dtype=D))             # exactly pi about x
    assert torch.allclose(pose.log_so3(flip).abs(), torch.tensor([math.pi, 0, 0], dtype=D))
    rot = Rotation.random(200, random_state=1)
    rv = rot.as_rotvec()
    keep = torch.as_tensor(abs(rot.magnitude()) < math.radians(175))
    ours = pose.log_so3(torch.as_tensor(rot.as_matrix()))
    assert torch.allclose(ours[keep], torch.as_tensor(rv)[keep], atol=1e-10)
    assert torch.allclose(pose.exp_so3(torch.as_tensor(rv)), torch.as_tensor(rot.as_matrix()), atol=1e-12)
    assert torch.allclose(pose.rotvec_of_quat(torch.as_tensor(rot.as_quat())), torch.as_tensor(rv), atol=1e-10)
    # finite gradients at the identity (a trial starts there)
    r = torch.zeros(3, dtype=D, requires_grad=True)
    pose.log_so3(pose.exp_so3(r)).sum().backward()
    assert torch.isfinite(r.grad).all() and torch.allclose(r.grad, torch.ones(3, dtype=D))


def test_geodesic_angle_against_scipy_and_theta_wraps():
    a, b = Rotation.random(50, random_state=2), Rotation.random(50, random_state=3)
    want = (a.inv() * b).magnitude()
    got = pose.angle_between(torch.as_tensor(a.as_rotvec()), torch.as_tensor(b.as_rotvec()))
    assert torch.allclose(got, torch.as_tensor(want), atol=1e-9)
    # 10 deg about x against 10 deg about y: cos angle = (tr(Rx^T Ry) - 1) / 2, worked by hand
    c = math.cos(math.radians(10))
    hand = math.acos(((c + c + c * c) - 1) / 2)
    t = math.radians(10)
    got = pose.angle_between(torch.tensor([t, 0, 0], dtype=D), torch.tensor([0, t, 0], dtype=D))
    assert abs(float(got) - hand) < 1e-12
    lay = pose.PoseLayout(2, "theta", 0.1)
    x = torch.tensor([[0.3, 0.4, 0.1 * math.radians(175)]], dtype=D)
    g = torch.tensor([[0.0, 0.0, 0.1 * math.radians(-175)]], dtype=D)
    p, ang = pose.pose_errors(lay, x, g)
    assert abs(float(p) - 0.5) < 1e-12 and abs(float(ang) - 10) < 1e-9


def test_urdf_pose_outcome_scipy_pk_and_hand_worked():
    plant = UrdfPlant(SIX, "tip", coords="xyz+rot", dtype=D, rot_scale=0.1)
    pk = UrdfPlant(SIX, "tip", coords="xyz+rot", dtype=D, rot_scale=0.1, backend="pk")
    pos = UrdfPlant(SIX, "tip", coords="xyz", dtype=D)
    assert plant.outcome_dim == 6 and plant.reference == pk.reference
    q = torch.rand(64, 6, generator=torch.Generator().manual_seed(0), dtype=D) * 2 - 1
    x = plant(q)
    assert (x - pk(q)).abs().max() < 1e-6                               # fused FK and pytorch-kinematics agree
    assert torch.allclose(x[:, :3], pos(q), atol=1e-12)                  # the position part is the position plant's
    R, _ = plant.frame(q)
    ref = Rotation.from_rotvec(plant.reference)
    want = (ref.inv() * Rotation.from_matrix(R.numpy())).as_rotvec() * 0.1
    assert torch.allclose(x[:, 3:], torch.as_tensor(want), atol=1e-12)
    assert torch.allclose(plant(plant.home[None])[0, 3:], torch.zeros(3, dtype=D), atol=1e-12)   # home is the reference
    assert plant.describe()["rot_scale"] == 0.1 and len(plant.describe()["reference"]) == 3
    # hand-worked: the planar arm turned at its last joint by 0.3 rad turns the tip by 0.3 rad about z
    p5 = UrdfPlant("urdf/planar_5.urdf", "tip", coords="xy+theta", dtype=D)
    q = p5.home + torch.tensor([0, 0, 0, 0, 0.3], dtype=D)
    x = p5(q[None])[0]
    phi = torch.cumsum(q, 0)
    assert torch.allclose(x[:2], 0.2 * torch.stack((phi.cos().sum(), phi.sin().sum())), atol=1e-12)
    assert abs(float(x[2]) - 0.3 * p5.rot_scale) < 1e-12
    assert abs(p5.rot_scale - 0.1 * 0.936) < 1e-3                        # 0.1 x the sampled reach (~ 1 m arm)
    g = torch.rand(16, 5, generator=torch.Generator().manual_seed(1), dtype=D)
    assert (p5(g) - UrdfPlant("urdf/planar_5.urdf", "tip", coords="xy+theta", dtype=D, backend="pk")(g)).abs().max() < 1e-6


def test_pose_goal_grid_189_and_planar_auto():
    lay = pose.PoseLayout(3, "rot", 0.1)
    g = pose_goal_grid(lay, [0.4, 0.0, 0.5, 0, 0, 0], 0.2, math.radians(30))
    assert g.shape == (189, 6)
    assert len({tuple(r) for r in g[:, :3].tolist()}) == 27
    rots = {tuple(round(v, 9) for v in r) for r in (g[:, 3:] / 0.1).tolist()}
    a = math.radians(30)
    assert rots == {(0, 0, 0)} | {tuple(round(s * a * (i == k), 9) for k in range(3)) for i in range(3) for s in (1, -1)}
    p5 = UrdfPlant("urdf/planar_5.urdf", "tip", coords="xy+theta", dtype=D,
                   home=[-1.047197551197, 0.523598775598, 0.523598775598, 0.523598775598, 0.523598775598])
    goals = auto_goals(p5)
    assert goals.shape == (27, 3)
    th = sorted({round(v / p5.rot_scale, 9) for v in goals[:, 2].tolist()})
    assert len(th) == 3 and abs(th[1]) < 1e-9 and 0 < th[2] <= math.radians(30) + 1e-9 and abs(th[0] + th[2]) < 1e-9


def test_goals_files_rotvec_and_quat_and_checks(tmp_path):
    plant = UrdfPlant(SIX, "tip", coords="xyz+rot", dtype=D, rot_scale=0.1)
    rot = Rotation.from_euler("xyz", [[10, 0, 0], [0, -20, 5]], degrees=True)
    pos = [[0.5, 0.1, 0.2], [0.4, 0.0, 0.3]]
    rows_rv = [p + list(r) for p, r in zip(pos, rot.as_rotvec())]
    rows_q = [p + list(r) for p, r in zip(pos, rot.as_quat())]
    (tmp_path / "rv.txt").write_text("# orientation: rotvec\n" + "\n".join(" ".join(map(str, r)) for r in rows_rv))
    (tmp_path / "q.csv").write_text("# orientation: quat\n" + "\n".join(",".join(map(str, r)) for r in rows_q))
    (tmp_path / "bare.txt").write_text("\n".join(" ".join(map(str, r)) for r in rows_rv))
    a = build_goals({"file": str(tmp_path / "rv.txt"), "check": "off"}, 6, "xyz+rot", D, plant=plant)
    b = build_goals({"file": str(tmp_path / "q.csv"), "check": "off"}, 6, "xyz+rot", D, plant=plant)
    c = build_goals({"file": str(tmp_path / "bare.txt"), "orientation": "rotvec", "check": "off"}, 6, "xyz+rot", D,
                    plant=plant)
    assert torch.allclose(a, b, atol=1e-12) and torch.equal(a, c)
    assert torch.allclose(a[:, 3:], 0.1 * torch.as_tensor(rot.as_rotvec()))
    with pytest.raises(ConfigError, match="orientation stated"):
        build_goals({"file": str(tmp_path / "bare.txt")}, 6, "xyz+rot", D, plant=plant)
    for deg, why in ((178, "near pi"), (100, "within 90 deg")):
        r = Rotation.from_euler("z", deg, degrees=True).as_rotvec().tolist()
        with pytest.raises(ConfigError, match=why):
            build_goals({"points": [[0.5, 0.1, 0.2, *r]], "orientation": "rotvec", "check": "off"}, 6, "xyz+rot", D,
                        plant=plant)


def test_five_dof_arm_warns_the_axis_it_cannot_reach():
    five = arm_urdf(["0 0 1", "0 1 0", "0 1 0", "0 1 0", "1 0 0"])        # pan, three pitches, roll (an SO-101 shape)
    from gbtorch.spec.plants import build_plant

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        plant = build_plant({"type": "urdf", "urdf_text": five, "ee": "tip", "coords": "xyz+rot",
                             "home": [0.1, 0.3, -0.6, 0.4, 0.2]}, D)
    msgs = [str(m.message) for m in w if issubclass(m.category, pose.PoseDeficitWarning)]
    assert len(msgs) == 1 and "only 5 of 6 directions" in msgs[0]
    assert pose.pose_deficit(plant, "xyz+rot") == ["rz"] and "rz (rotation about its z axis)" in msgs[0]
    planar = UrdfPlant("urdf/planar_5.urdf", "tip", coords="xyz+rot", dtype=D)
    assert sorted(pose.pose_deficit(planar, "xyz+rot")) == ["rx", "ry", "z"]


def cfg_small():
    cfg = load_preset("robots/planar5_pose.toml")
    cfg["run"].update(trials=2, movements=6, eval_every=2)
    return cfg


def test_pose_run_writes_units_and_resumes_bit_identical(tmp_path):
    full = tmp_path / "full"
    T.train(cfg_small(), full, quiet=True, plots=False)
    head = (full / "metrics.csv").read_text().splitlines()[0].split(",")
    assert head[-6:] == T.POSE_HEADER
    s = json.loads((full / "summary.json").read_text())
    assert s["pose_unreachable"] == [] and s["angle_deg_final_median"] > 0 and s["pos_final_median"] > 0
    part = tmp_path / "part"
    T.train(cfg_small(), part, quiet=True, plots=False, stop=lambda loop: loop.t >= 77)
    ck = load_checkpoint(part / "checkpoint.pt")
    T.train(ck["config"], part, quiet=True, plots=False, resume=ck)
    assert (part / "metrics.csv").read_bytes() == (full / "metrics.csv").read_bytes()
    sa, sb = (load_checkpoint(d / "checkpoint.pt")["learner_state"] for d in (full, part))
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    sj = json.loads((part / "summary.json").read_text())
    assert {k: v for k, v in sj.items() if k not in ("seconds", "interrupted")} == \
        {k: v for k, v in s.items() if k not in ("seconds", "interrupted")}
    # the sweep report of a pose cell: position and angle columns from summary.json (a position-only sweep has none)
    from gbtorch.sweep import cell as sweep_cell
    from gbtorch.sweep import report
    spec = {"grid": {}, "at": [], "seeds": [0]}
    row = sweep_cell.cell_row(spec, {}, full)
    assert [row[k] for k in report.POSE_COLS] == [s[k] for k in report.POSE_COLS]
    assert set(report.POSE_COLS) <= set(report.columns(spec, [row]))
    assert not set(report.POSE_COLS) & set(report.columns(spec, [{"dx_final_median": 0.1}]))
    table = report.format_table([row], spec)
    assert "angle final [deg]" in table and f"{1000 * s['pos_final_median']:.2f}" in table


def test_pose_eval_table_and_frames_figure(tmp_path):
    from gbtorch.eval import evaluate_checkpoint, format_table
    from gbtorch.outputs import write_plots

    T.train(cfg_small(), tmp_path, quiet=True, plots=False)
    res = evaluate_checkpoint(tmp_path / "checkpoint.pt")
    assert res["position"]["median"] > 0 and 0 < res["angle_deg"]["median"] < 180
    text = format_table(res)
    assert "angle, per-trial mean" in text and "position, trials x goals" in text
    r = res["_tensors"]
    files = write_plots(tmp_path, r[0], r[1], r[2])
    assert any(f.name == "reach_pose.png" and f.stat().st_size > 0 for f in files)
