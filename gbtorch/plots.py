"""Figures, headless (matplotlib's Agg canvas; pyplot and the user's backend are never touched).

- learning_curve: median D^X over movements with 10-90% and 25-75% bands over trials (thesis Fig. 6.4)
- reach_grid: target grid vs reached grid, with a few overlaid arm postures for planar arms (Fig. 6.3, 5.7)
- reach_3d: targets vs reached for 3D tasks
- error_histogram: per-goal errors ||f(g(x*)) - x*|| over all trials and goals
- reach_figures: the right reach figure(s) for a plant; joint_chain: link positions for postures

Every function writes one PNG and returns its path.
"""
from __future__ import annotations

from pathlib import Path

import torch

from .evaluate import reach


def _figure(w=6.0, h=4.5):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    return path


def _np(t):
    return torch.as_tensor(t).detach().to(torch.float64).cpu().numpy()


def learning_curve(movements, dx, path, title: str | None = None, log_x: bool | None = None) -> Path:
    """dx (R, B): D^X per evaluation and trial at `movements` (R,). Median, 25-75% and 10-90% bands."""
    import numpy as np

    r = np.asarray(list(movements), dtype=float)
    d = _np(dx).reshape(len(r), -1)
    q = np.quantile(d, [0.1, 0.25, 0.5, 0.75, 0.9], axis=1)
    fig = _figure()
    ax = fig.add_subplot()
    if d.shape[1] > 1:
        ax.fill_between(r, q[0], q[4], color="tab:blue", alpha=0.18, lw=0, label="10-90%")
        ax.fill_between(r, q[1], q[3], color="tab:blue", alpha=0.35, lw=0, label="25-75%")
    ax.plot(r, q[2], color="tab:blue", lw=1.8, label="median" if d.shape[1] > 1 else "D^X")
    if log_x is None:
        log_x = r.max() > 100 * max(r[r > 0].min(), 1) if (r > 0).any() else False
    if log_x:
        ax.set_xscale("symlog", linthresh=max(1.0, float(r[r > 0].min())) if (r > 0).any() else 1.0)
    if np.all(d[np.isfinite(d)] > 0):
        ax.set_yscale("log")
    ax.set_xlabel("movements r")
    ax.set_ylabel("$D^X_r$ [m]")
    ax.set_title(title or f"D^X over movements ({d.shape[1]} trials)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def joint_chain(plant, q: torch.Tensor) -> torch.Tensor | None:
    """Positions of the base, every link on the effector's branch and the effector, (N, links, n), for
    postures q (N, m) (the plant's link_positions in its observed coordinates); None where the plant has
    no notion of links (e.g. the BHA)."""
    from .plants.planar import PlanarArm
    from .plants.urdf import UrdfPlant

    inner = plant.unwrapped
    if not isinstance(inner, (PlanarArm, UrdfPlant)):
        return None
    with torch.no_grad():
        pts = inner.link_positions(q)
    return pts[..., ["xyz".index(c) for c in inner.coords]]


def reach_grid(goals, reached, path, postures=None, title: str | None = None, lengths=None) -> Path:
    """2D: targets (K, 2) as circles, reached points (K, 2) as crosses joined to their targets, and
    optional postures (P, J, 2) as grey polylines."""
    g, x = _np(goals), _np(reached)
    fig = _figure(5.5, 5.5)
    ax = fig.add_subplot()
    if postures is not None:
        for i, p in enumerate(_np(postures)):
            ax.plot(p[:, 0], p[:, 1], "-o", color="0.55", ms=2.5, lw=1.0, alpha=0.8,
                    label="postures g(x*)" if i == 0 else None)
    for a, b in zip(g, x):
        ax.plot([a[0], b[0]], [a[1], b[1]], color="tab:red", lw=0.8, alpha=0.7)
    ax.scatter(g[:, 0], g[:, 1], s=36, facecolors="none", edgecolors="tab:blue", label="targets x*")
    ax.scatter(x[:, 0], x[:, 1], s=22, marker="x", color="tab:red", label="reached f(g(x*))")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or "targets vs reached")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def reach_3d(goals, reached, path, title: str | None = None) -> Path:
    """3D: targets (K, 3) and reached points (K, 3) joined by error segments."""
    g, x = _np(goals), _np(reached)
    fig = _figure(6.0, 5.5)
    ax = fig.add_subplot(projection="3d")
    for a, b in zip(g, x):
        ax.plot([a[0], b[0]], [a[1], b[1]], [a[2], b[2]], color="tab:red", lw=0.8, alpha=0.7)
    ax.scatter(g[:, 0], g[:, 1], g[:, 2], s=20, facecolors="none", edgecolors="tab:blue", label="targets x*")
    ax.scatter(x[:, 0], x[:, 1], x[:, 2], s=14, marker="x", color="tab:red", label="reached")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title or "targets vs reached")
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def error_histogram(errors, path, title: str | None = None, bins: int = 30) -> Path:
    """Histogram of per-goal errors (any shape, e.g. (B, K)); mean and median marked."""
    import numpy as np

    e = _np(errors).ravel()
    e = e[np.isfinite(e)]
    fig = _figure()
    ax = fig.add_subplot()
    ax.hist(e * 1000, bins=bins, color="tab:blue", alpha=0.75)
    if e.size:
        ax.axvline(np.median(e) * 1000, color="k", lw=1.2, label=f"median {np.median(e) * 1000:.1f} mm")
        ax.axvline(e.mean() * 1000, color="tab:red", lw=1.2, ls="--", label=f"mean {e.mean() * 1000:.1f} mm")
        ax.legend(fontsize=8)
    ax.set_xlabel("||f(g(x*)) - x*|| [mm]")
    ax.set_ylabel("goals (all trials)")
    ax.set_title(title or f"per-goal errors ({e.size})")
    ax.grid(True, alpha=0.3)
    return _save(fig, path)


def _posture_goals(goals: torch.Tensor, count: int) -> list[int]:
    """Indices of a few spread-out goals: the corners of the set's bounding box and its centre."""
    K = goals.shape[0]
    if K <= count:
        return list(range(K))
    lo, hi = goals.min(0).values, goals.max(0).values
    picks = []
    anchors = [lo, hi, torch.stack((lo[0], hi[1])) if goals.shape[1] == 2 else hi,
               torch.stack((hi[0], lo[1])) if goals.shape[1] == 2 else lo, (lo + hi) / 2]
    for a in anchors[:count]:
        k = int((goals - a).norm(dim=-1).argmin())
        if k not in picks:
            picks.append(k)
    return picks


def reach_figures(plant, learner, goals, out_dir, trial: int = 0, title: str = "", postures: int = 5) -> list[Path]:
    """reach_grid (2D, with postures for arms) or reach_3d (3D) of one trial into out_dir; [] for 1D."""
    out_dir = Path(out_dir)
    q, x = reach(plant, learner, goals)
    q, x = q[trial], x[trial]
    n = goals.shape[-1]
    label = f"{title + ': ' if title else ''}trial {trial}"
    if getattr(plant.unwrapped, "pose_layout", None) is not None:       # pose goals: frames (issue 25)
        from .plots_pose import reach_pose

        return [reach_pose(plant.unwrapped, goals, x, out_dir / "reach_pose.png", title=f"{label}: goal vs reached frames")]
    if n == 2:
        chain = None
        try:
            chain = joint_chain(plant, q[_posture_goals(goals, postures)]) if postures else None
        except Exception:  # noqa: BLE001 - postures are decoration
            chain = None
        return [reach_grid(goals, x, out_dir / "reach_grid.png", chain, title=f"{label}: targets vs reached")]
    if n == 3:
        return [reach_3d(goals, x, out_dir / "reach_3d.png", title=f"{label}: targets vs reached")]
    return []


# -- sweeps (gbtorch.sweep) ---------------------------------------------------------------------------
def _groups(rows, x: str, others: list) -> dict:
    """{label of the other parameters: {x value: [rows (one per seed)]}}, in row order."""
    out = {}
    for r in rows:
        label = ", ".join(f"{k}={r.get(k)}" for k in others) or "all"
        out.setdefault(label, {}).setdefault(r["m"] if x == "m" else r[x], []).append(r)
    return out


def _median(vals):
    import numpy as np

    vals = [v for v in vals if v is not None and v == v]
    return float(np.median(vals)) if vals else float("nan")


def _grid_ticks(ax, values) -> None:
    """Ticks at the swept values themselves (0.001, 0.01, ... or 2, 5, 10, ...), no minor labels."""
    from matplotlib.ticker import NullFormatter

    ax.set_xticks(list(values), [f"{v:g}" for v in values])
    ax.xaxis.set_minor_formatter(NullFormatter())


def sweep_figures(rows, curves: dict, x: str, others: list, out_dir, title: str = "") -> list[Path]:
    """A sweep's figures in the thesis's style (Fig. 6.5, 6.9); rows are sweep.csv rows (seeds: median over them).
    - sweep_speed.png: S(Q, 0.1 D0) for Q = 10/25/50/75/90 % against x, one panel per value of the other parameters
    - sweep_final.png: final median D^X and D^home against x, one line per value of the other parameters
    - sweep_curves.png: every cell's median D^X over movements (curves: {cell: (movements, medians)})"""
    import numpy as np

    out_dir = Path(out_dir)
    groups = _groups(rows, x, [k for k in others if k != "seed"])
    xs_all = sorted({v for g in groups.values() for v in g})
    log_x = all(isinstance(v, (int, float)) and v > 0 for v in xs_all) and \
        len(xs_all) > 2 and max(xs_all) / min(xs_all) >= 20
    files = []
    fig = _figure(4.2 * len(groups), 4.0)
    for i, (label, g) in enumerate(groups.items()):
        ax = fig.add_subplot(1, len(groups), i + 1)
        xs, reached = sorted(g), False
        for q, color in zip((10, 25, 50, 75, 90), ("#9ecae1", "#4292c6", "#08306b", "#fd8d3c", "#a63603")):
            ys = [_median([r.get(f"S{q}") for r in g[v]]) for v in xs]
            reached |= any(y == y and y > 0 for y in ys)
            ax.plot(xs, ys, marker="o", color=color, lw=2.2 if q == 50 else 1.2, label=f"Q = {q}%")
        if log_x:
            ax.set_xscale("log")
            ax.set_xlim(min(xs_all) / 1.5, max(xs_all) * 1.5)  # grid values never reached stay on the axis
            _grid_ticks(ax, xs_all)
        if reached:
            ax.set_yscale("log")
        else:
            ax.text(0.5, 0.5, "0.1 D0 not reached", transform=ax.transAxes, ha="center")
        ax.set_xlabel(x)
        ax.set_ylabel("S(Q, 0.1 D0) [movements]")
        ax.set_title(label, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        if i == 0:
            ax.legend(fontsize=7)
    fig.suptitle(f"{title}: bootstrapping speed (missing points: not reached)", fontsize=10)
    files.append(_save(fig, out_dir / "sweep_speed.png"))
    fig = _figure(9.0, 4.0)
    for j, (key, name) in enumerate((("dx_final_median", "final median $D^X$ [m]"),
                                     ("home_final_median", "final median $D^{home}$ [rad]"))):
        ax = fig.add_subplot(1, 2, j + 1)
        for label, g in groups.items():
            xs = sorted(g)
            ax.plot(xs, [_median([r.get(key) for r in g[v]]) for v in xs], "o-", label=label)
        if log_x:
            ax.set_xscale("log")
            _grid_ticks(ax, xs_all)
        ax.set_yscale("log")
        ax.set_xlabel(x)
        ax.set_ylabel(name)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{title}: accuracy at the end", fontsize=10)
    files.append(_save(fig, out_dir / "sweep_final.png"))
    fig = _figure(7.5, 5.0)
    ax = fig.add_subplot()
    for cell, (mv, med) in curves.items():
        mv, med = np.asarray(mv, float), np.asarray(med, float)
        ax.plot(np.maximum(mv, 1), med, lw=1.2, label=cell)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("movements r (0 drawn at 1)")
    ax.set_ylabel("median $D^X_r$ [m]")
    ax.set_title(f"{title}: median learning curves of all cells", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, ncol=2 if len(curves) > 8 else 1)
    files.append(_save(fig, out_dir / "sweep_curves.png"))
    return files
