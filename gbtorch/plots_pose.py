"""The reach figure of a pose run (issue 25): goal frames and reached effector frames drawn as short axes
(x red, y green, z blue; goals solid, reached dashed) in 3D, or for x-y-theta the tip directions as arrows."""
from __future__ import annotations

from pathlib import Path

import torch

from .plants.pose import frames_of


def reach_pose(plant, goals: torch.Tensor, reached: torch.Tensor, path, title: str | None = None,
               length: float | None = None) -> Path:
    """Goal frames and reached frames of one trial (goals, reached (K, n) in outcome units) as axes of
    `length` (default 1/8 of the goals' position extent)."""
    from .plots import _figure, _np, _save

    pg, Rg = frames_of(plant, goals)
    px, Rx = frames_of(plant, reached)
    k = plant.pose_layout.npos
    extent = float((goals[:, :k].max(0).values - goals[:, :k].min(0).values).max())
    length = length or max(extent, 0.05) / 8
    pg, Rg, px, Rx = _np(pg), _np(Rg), _np(px), _np(Rx)
    planar = plant.pose_layout.kind == "theta"
    fig = _figure(6.0, 5.5)
    ax = fig.add_subplot() if planar else fig.add_subplot(projection="3d")
    axes = [0] if planar else [0, 1, 2]
    colors = ("tab:red", "tab:green", "tab:blue")
    for p, R, ls, lw in ((pg, Rg, "-", 1.4), (px, Rx, "--", 1.0)):
        for i in axes:
            tip = p + length * R[:, :, i]
            for a, b in zip(p, tip):
                if planar:
                    ax.plot([a[0], b[0]], [a[1], b[1]], ls, color="tab:blue" if ls == "-" else "tab:red", lw=lw)
                else:
                    ax.plot([a[0], b[0]], [a[1], b[1]], [a[2], b[2]], ls, color=colors[i], lw=lw)
    if planar:
        ax.scatter(pg[:, 0], pg[:, 1], s=30, facecolors="none", edgecolors="tab:blue", label="goal poses")
        ax.scatter(px[:, 0], px[:, 1], s=18, marker="x", color="tab:red", label="reached poses")
        ax.set_aspect("equal", adjustable="datalim")
    else:
        ax.scatter(pg[:, 0], pg[:, 1], pg[:, 2], s=14, facecolors="none", edgecolors="k", label="goal frames (solid)")
        ax.scatter(px[:, 0], px[:, 1], px[:, 2], s=10, marker="x", color="0.4", label="reached frames (dashed)")
        ax.set_zlabel("z [m]")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or "goal vs reached effector frames")
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)
