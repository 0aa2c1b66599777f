"""`gbtorch info` / `train.py --info`: one screen with what gbtorch sees of a robot (issue 14)."""
import re
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train as T  # noqa: E402
from gbtorch import config as C  # noqa: E402
from gbtorch import info as I  # noqa: E402
from gbtorch.babbling.goals import chain_reach  # noqa: E402
from tests.test_auto_home import straight_chain  # noqa: E402


def _numbers(line: str) -> list[float]:
    return [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", line.split("=", 1)[-1].split(";")[0])]


def test_info_shows_joints_home_effector_reach_and_goals(tmp_path, capsys):
    p = tmp_path / "straight.urdf"
    p.write_text(straight_chain())
    assert I.main(["info", str(p), "--ee", "tip", "--coords", "xy"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert "links (6): base, l0, l1, l2, l3, tip" in out
    assert "leaf links (effector candidates): tip" in out
    joint_rows = [l for l in lines if l.startswith(" * j")]
    assert len(joint_rows) == 4 and all("revolute   [-2, 2]  home" in l for l in joint_rows)
    plant = C.build_plant({"urdf": str(p), "ee": "tip", "coords": "xy", "home": "auto"}, torch.float64)
    fx = next(l for l in lines if l.startswith("f(q_home) = "))
    assert _numbers(fx) == pytest.approx(plant.home_outcome().tolist(), abs=1e-4)
    reach = next(l for l in lines if l.startswith("reach "))
    assert float(reach.split(":")[1].split()[0]) == pytest.approx(chain_reach(plant), rel=1e-3)
    assert float(reach.split("= ")[1].split()[0]) == pytest.approx(C.auto_radius(plant), rel=1e-3)
    goals = C.build_goals({"auto": True}, 2, "xy", torch.float64, plant=plant)
    g = next(l for l in lines if l.startswith("goals (auto): "))
    assert g.startswith(f"goals (auto): {goals.shape[0]} in the box")
    assert "ur5" in out and "shipped robots (offline)" in out
    assert len(lines) <= 40                                              # one screen


def test_info_without_ee_lists_links_and_asks_for_it(tmp_path, capsys):
    p = tmp_path / "straight.urdf"
    p.write_text(straight_chain())
    assert T.main([str(p), "--info"]) == 0
    out = capsys.readouterr().out
    assert "give --ee LINK" in out and "home" not in out.split("give --ee")[0].split("actuated")[1]
    assert sum(l.startswith("   j") for l in out.splitlines()) == 4      # joints listed, none an action yet


def test_info_lists_shipped_robots_and_rejects_unknown(capsys):
    assert I.main(["info"]) == 0
    out = capsys.readouterr().out
    from gbtorch.plants.robots import ROBOTS

    listed = set(re.findall(r"[a-z0-9_]+", out.split(":", 1)[1]))
    assert set(ROBOTS) <= listed | {"pip", "install", "e", "robots", "not", "installed"}
    assert I.main(["info", "no_such_robot"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: unknown robot 'no_such_robot'") and len(err.splitlines()) == 1


def test_train_info_uses_the_flags(tmp_path, capsys):
    p = tmp_path / "straight.urdf"
    p.write_text(straight_chain())
    assert T.main([str(p), "--ee", "tip", "--coords", "xy", "--home", "mid", "--goals", "auto:0.1", "--info"]) == 0
    out = capsys.readouterr().out
    assert "home (mid): [0, 0, 0, 0]" in out
    assert "f(q_home) = [1, 0] m; conditioning sigma_min(J)/reach = 0.000 (0 = singular)" in out   # stretched
    assert "goals: not usable: auto goals: no box around the home effector [1.0, 0.0] is reachable" in out
    assert not (tmp_path / "runs").exists()


def test_info_of_every_auto_arm_and_of_tiago_and_icub_raises_no_runtime_warning():
    """Issue 21: `info tiago --ee arm_tool_link` printed NumPy's `invalid value encountered in divide` (a fixed
    joint's 0 0 0 axis normalised) as one of ours. Every arm robots.py --auto uses, and tiago and icub, run here
    with RuntimeWarnings as errors."""
    import subprocess

    from gbtorch.plants.robots import available

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from robots import AUTO_ARMS

    arms = {**AUTO_ARMS, "tiago": "arm_tool_link", "icub": "r_hand"}
    if not all(available().get(r, False) for r in arms):
        pytest.skip("robots not installed (pip install -e .[robots])")
    code = ("import sys; from gbtorch import cli; "
            f"sys.exit(max(cli.main(['info', r, '--ee', ee]) for r, ee in {sorted(arms.items())!r}))")
    p = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-c", code], cwd=ROOT, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "RuntimeWarning" not in p.stderr and "invalid value" not in p.stdout + p.stderr
    assert p.stdout.count("f(q_home) = ") == len(arms)


def test_warning_lines_are_ours_and_foreign_warnings_keep_their_source(capsys):
    """The one-line form is for gbtorch's own warnings; a warning from elsewhere keeps file, line and category."""
    import warnings

    from gbtorch import errors
    from gbtorch.plants import posture

    errors._warning_line("home posture is nearly singular", UserWarning, posture.__file__, 132)
    errors._warning_line("invalid value encountered in divide", RuntimeWarning, warnings.__file__, 7)
    errors._warning_line("invalid value encountered in divide", RuntimeWarning, posture.__file__, 9)  # NumPy's, in our file
    err = [l for l in capsys.readouterr().err.splitlines() if not l.startswith(" ")]   # less Python's source lines
    assert err[0] == "warning: home posture is nearly singular"
    assert err[1].startswith(f"{warnings.__file__}:7: RuntimeWarning: invalid value encountered in divide")
    assert err[2].startswith(f"{posture.__file__}:9: RuntimeWarning: invalid value encountered in divide")
