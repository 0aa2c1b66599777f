"""Figures render headless to PNG; posture chains end at the effector."""
import math
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gbtorch import plots  # noqa: E402
from gbtorch.learners.llm import LocallyLinearMap  # noqa: E402
from gbtorch.plants.planar import PlanarArm, planar_urdf  # noqa: E402
from gbtorch.plants.urdf import UrdfPlant  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


def is_png(p: Path) -> bool:
    return p.is_file() and p.read_bytes()[:8] == PNG and p.stat().st_size > 5000


def test_learning_curve_bands_and_log_x(tmp_path):
    marks = [0, 10, 100, 1000, 10000]
    dx = torch.rand(5, 20) * torch.tensor([0.4, 0.2, 0.05, 0.01, 0.003])[:, None]
    assert is_png(plots.learning_curve(marks, dx, tmp_path / "lc.png"))
    assert is_png(plots.learning_curve(marks[:3], dx[:3, :1], tmp_path / "one.png"))  # a single trial: no bands


def test_joint_chain_closed_form_and_urdf():
    q = torch.randn(4, 3, dtype=torch.float64)
    for plant in (PlanarArm(3, dtype=torch.float64), UrdfPlant(planar_urdf(3), "tip", coords="xy", dtype=torch.float64)):
        chain = plots.joint_chain(plant, q)
        assert torch.allclose(chain[:, 0], torch.zeros(4, 2, dtype=torch.float64), atol=1e-12)
        assert torch.allclose(chain[:, -1], plant(q), atol=1e-9)
        seg = (chain[:, 1:] - chain[:, :-1]).norm(dim=-1)
        assert torch.allclose(seg.sum(-1), torch.ones(4, dtype=torch.float64), atol=1e-9)  # total length 1 m


def test_reach_grid_with_postures(tmp_path):
    plant = PlanarArm(4)
    learner = LocallyLinearMap(2, 2, 4, plant.home, plant.home_outcome())
    goals = torch.cartesian_prod(torch.linspace(0.1, 0.7, 5), torch.linspace(-0.3, 0.3, 5))
    files = plots.reach_figures(plant, learner, goals, tmp_path, trial=1, title="t")
    assert [f.name for f in files] == ["reach_grid.png"] and is_png(files[0])


def test_reach_3d_and_histogram(tmp_path):
    g = torch.rand(30, 3)
    assert is_png(plots.reach_3d(g, g + 0.01 * torch.randn(30, 3), tmp_path / "r3.png"))
    err = torch.rand(3, 30).abs()
    err[0, 0] = math.inf  # an unreachable goal does not break the histogram
    assert is_png(plots.error_histogram(err, tmp_path / "h.png"))


def test_train_writes_plots(tmp_path):
    import train as T

    T.main(["--trials", "2", "--movements", "2", "--eval-every", "1", "--quiet", "--out", str(tmp_path)])
    for name in ("learning_curve.png", "reach_grid.png", "errors_hist.png"):
        assert is_png(tmp_path / name), name
    T.main(["--trials", "2", "--movements", "1", "--quiet", "--no-plots", "--out", str(tmp_path / "np")])
    assert not list((tmp_path / "np").glob("*.png"))
