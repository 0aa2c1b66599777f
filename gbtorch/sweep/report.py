"""A sweep's outputs: sweep.csv, the terminal table and the thesis-style figures."""
from __future__ import annotations

import csv
import os
import sys
from pathlib import Path

from .spec import _fmt

QS = (0.1, 0.25, 0.5, 0.75, 0.9)
QNAMES = ("q10", "q25", "median", "q75", "q90")
# how the cell ran, not what it computed: where, how often it was started, the checkpoint it resumed from
RUN_COLS = ("node_id", "node_host", "attempts", "resumed_from")


# pose runs (issue 25): position [m] and geodesic angle [deg] at the end, from summary.json; only in a sweep that
# has a pose cell, so the columns of position-only sweeps stay as they were
POSE_COLS = ("pos_final_median", "pos_final_q90", "angle_deg_final_median", "angle_deg_final_q90")


def pose_columns(rows: list) -> list:
    return [c for c in POSE_COLS if any(r.get(c) is not None for r in rows)]


def columns(spec: dict, rows: list = ()) -> list:
    cols = ["cell", *spec["grid"], "seed", "m", "lr", "trials", "movements", "S10", "S25", "S50", "S75", "S90",
            "dx0_median"]
    cols += [f"dx{r}_{q}" for r in spec["at"] for q in QNAMES]
    return cols + ["dx_final_median", "dx_final_mean", *pose_columns(rows), "home_final_median", "units_final_median",
                   "seconds", "samples_per_s", "error", *RUN_COLS]


def write_csv(path: Path, rows: list, spec: dict) -> None:
    cols = columns(spec, rows)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else (_fmt(r[c]) if isinstance(r.get(c), list) else r[c]) for c in cols])
    os.replace(tmp, path)


def format_table(rows: list, spec: dict) -> str:
    keys = [*spec["grid"], "seed"] if len(spec["seeds"]) > 1 else list(spec["grid"])
    r0 = [r for r in spec["at"]]
    pose = bool(pose_columns(rows))
    head = [*keys, "m", "S10", "S50", "S90", *[f"D^X@{r}" for r in r0], "D^X final",
            *(["pos final [mm]", "angle final [deg]"] if pose else []), "D^home", "s", "samples/s"]
    lines = []
    for r in rows:
        vals = [_fmt(r.get(k)) for k in keys] + [r.get("m")]
        if r.get("error"):
            lines.append(vals + ["error: " + r["error"]])
            continue
        f = (lambda v: "" if v is None else f"{v:.4f}")
        g = (lambda v, k: "" if v is None else f"{k * v:.2f}")
        vals += [r.get("S10"), r.get("S50"), r.get("S90"), *[f(r.get(f"dx{a}_median")) for a in r0],
                 f(r.get("dx_final_median")),
                 *([g(r.get("pos_final_median"), 1000), g(r.get("angle_deg_final_median"), 1)] if pose else []),
                 f(r.get("home_final_median")), r.get("seconds"), r.get("samples_per_s")]
        lines.append(["-" if v is None else v for v in vals])
    table = [head] + [[str(v) for v in ln] for ln in lines]
    w = [max(len(t[i]) for t in table if i < len(t)) for i in range(len(head))]
    return "\n".join("  ".join(c.rjust(w[i]) if i < len(w) else c for i, c in enumerate(t)) for t in table)


def write_plots(out: Path, rows: list, spec: dict) -> list:
    """Thesis-style figures (Fig. 6.5 / 6.9): S(Q, 0.1 D0) vs x, final D^X and D^home vs x, all median curves."""
    try:
        from .. import plots
    except ImportError:
        return []
    try:
        ok = [r for r in rows if not r.get("error")]
        curves = {}
        for r in ok:
            with open(out / "cells" / r["cell"] / "metrics.csv") as f:
                m = list(csv.DictReader(f))
            curves[r["cell"]] = ([float(x["movement"]) for x in m], [float(x["dx_median"]) for x in m])
        others = [k for k in spec["grid"] if k != spec["x"] and not (spec["x"] == "m" and k == "preset")]
        return plots.sweep_figures(ok, curves, spec["x"], others, out, title=spec["name"])
    except Exception as e:  # noqa: BLE001 - figures are optional, the table is the result
        print(f"warning: sweep plots not written ({type(e).__name__}: {e})", file=sys.stderr)
        return []
