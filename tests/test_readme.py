"""The README's Python examples run as written, and the tour's number is what it says."""
import re
from pathlib import Path

import torch

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_blocks_run(monkeypatch):
    monkeypatch.chdir(README.parent)
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) >= 2
    env = {}
    for code in blocks:
        exec(compile(code, "README.md", "exec"), env)
    from gbtorch.evaluate import measures

    dx = measures(env["plant"], env["learner"], env["planar_grid_goals"]())["dx"].median()
    assert dx < 0.05  # the tour says about 0.03 m after 100 movements
    assert all(torch.isfinite(p).all() for p in env["loop"].learner.parameters())
