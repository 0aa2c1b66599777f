"""One sweep cell as a Ray Tune function trainable: run it (or resume it from its checkpoint.pt) through
train.py and report its sweep.csv row."""
from __future__ import annotations

import csv
import importlib.util
import json
import os
import time
from pathlib import Path

from .. import config as C
from .cluster import here
from .report import POSE_COLS, QNAMES, QS
from .spec import REPO, _fmt, cell_config, cell_id


def _train_module():
    """train.py (the front door) from the repository this module lives in."""
    path = REPO / "train.py"
    if not path.is_file():
        raise C.ConfigError(f"gbtorch sweep runs cells through train.py, not found at {path} (use a source checkout)")
    spec = importlib.util.spec_from_file_location("gbtorch_train_py", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _log(cell_dir: Path, line: str) -> None:
    with open(cell_dir / "log.txt", "a") as f:
        f.write(line + "\n")


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)


def cell_row(spec: dict, cell: dict, cell_dir: Path) -> dict:
    """The sweep.csv row of a finished cell, from its own outputs (summary.json, metrics.csv, checkpoint.pt)."""
    import torch

    from ..checkpoint import load_checkpoint
    from ..evaluate import bootstrap_speed

    summary = json.loads((cell_dir / "summary.json").read_text())
    with open(cell_dir / "metrics.csv") as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    ck = load_checkpoint(cell_dir / "checkpoint.pt")
    hist = ck["history"]
    marks, curve = list(hist["marks"]), hist["curve"]
    count = ck["learner_state"].get("count")
    row = {"cell": cell_id(cell), **{k: _fmt(v) if k == "preset" else v for k, v in cell.items()},
           "m": int((ck.get("learner_config") or {}).get("out_dim") or len(ck["plant"].get("home") or [])),
           "lr": float(ck["loop_params"]["lr"]) if "loop_params" in ck else None,
           "trials": summary["trials"], "movements": summary["movements"]}
    for q in QS:
        key = f"S{int(round(q * 100))}"
        row[key] = summary[key] if key in summary else bootstrap_speed(marks, curve, q)
    row["dx0_median"] = summary["dx0_median"]
    for r in spec["at"]:
        hit = [x for x in rows if x["movement"] <= r]
        ok = r <= summary["movements"] and hit
        for qn in QNAMES:
            row[f"dx{r}_{qn}"] = hit[-1][f"dx_{qn}"] if ok else None
    row["dx_final_median"] = summary["dx_final_median"]
    row["dx_final_mean"] = summary["dx_final_mean"]
    row.update({k: summary[k] for k in POSE_COLS if summary.get(k) is not None})     # pose runs (issue 25)
    row["home_final_median"] = rows[-1]["home_median"]
    row["units_final_median"] = float(torch.as_tensor(count).float().median()) if count is not None else None
    row["seconds"] = summary["seconds"]
    row["samples_per_s"] = round(summary["trials"] * summary["samples"] / max(summary["seconds"], 1e-9), 1)
    row["error"] = ""
    return row


STOP_FILE = ".stop-requested"


def attempts(cell_dir: Path) -> dict:
    """From log.txt: how often the cell was started (a retry after a lost node, or a re-run after Ctrl-C, adds
    one) and the checkpoint its last start resumed from ("" for a cell run in one go)."""
    lines = (cell_dir / "log.txt").read_text().splitlines()
    starts = [ln for ln in lines if ln == "start" or ln.startswith("resume from ")]
    last = starts[-1] if starts else ""
    return {"attempts": len(starts),
            "resumed_from": f"checkpoint.pt at sample {last.split()[-1]}" if last.startswith("resume") else ""}


FAILED = "failed.txt"  # a cell's error in this command; the driver removes it when a command starts


class CellFailed(RuntimeError):
    """A cell that raised earlier in this command: its Ray Tune retry (meant for a lost node) fails at once."""


class CellInterrupted(RuntimeError):
    """A cell stopped by the driver's Ctrl-C/SIGTERM; it resumes from its checkpoint.pt on the next run."""


def run_cell(config: dict, spec: dict) -> None:
    """Ray Tune trainable (function API): run one cell, or resume it from its checkpoint.pt, and report its row."""
    import torch
    from ray import tune

    from ..checkpoint import CheckpointError, load_checkpoint

    torch.set_num_threads(1)
    cell = {k: config[k] for k in list(spec["grid"]) + ["seed"]}
    cid = cell_id(cell)
    cell_dir = Path(spec["out"]) / "cells" / cid
    cell_dir.mkdir(parents=True, exist_ok=True)
    done = cell_dir / "cell.json"
    stop_file = Path(spec["out"]) / STOP_FILE
    if stop_file.exists() and not done.is_file():  # a retry while the driver stops: run it on the next command
        raise CellInterrupted(f"{cid}: not started, the sweep is stopping")
    failed = cell_dir / FAILED
    if failed.is_file():  # this command's earlier start raised (a bug, not a lost node): Tune's retry fails at once
        raise CellFailed(failed.read_text().strip())
    if done.is_file():  # finished in an earlier run whose Ray state was lost: do not run it again
        _log(cell_dir, "skip: finished earlier")
        tune.report(json.loads(done.read_text()))
        return
    cfg = cell_config(spec, cell, src=cid)
    T = _train_module()
    ckpt_path = cell_dir / "checkpoint.pt"
    resume = None
    node = here()
    _log(cell_dir, f"node {node['node_id']} {node['node_host']}")
    if ckpt_path.is_file():
        resume = load_checkpoint(ckpt_path)
        _log(cell_dir, f"resume from checkpoint.pt at sample {int(resume['loop_state']['t'])}")
    else:
        _log(cell_dir, "start")
    slow = float(spec.get("slow") or 0)  # tests: seconds of sleep per movement, so a signal lands mid-cell

    def stop(loop):  # the driver got Ctrl-C/SIGTERM: stop after this sample, checkpoint.pt written by train()
        if loop.t % loop.params.L == 0:
            if slow:
                time.sleep(slow)
            return stop_file.exists()
        return False

    try:
        summary = T.train(cfg, cell_dir, quiet=True, resume=resume, checkpoint_every=spec.get("checkpoint_every"),
                          plots=False, stop=stop, tensorboard=Path(spec["out"]) / "tensorboard" / cid)
        if summary["interrupted"]:  # an error, not a result: Tuner.restore runs the cell again (from checkpoint.pt)
            _log(cell_dir, f"interrupted at sample {summary['samples']}")
            raise CellInterrupted(f"{cid}: interrupted at movement {summary['movements']}")
        row = cell_row(spec, cell, cell_dir)
    except (C.ConfigError, CheckpointError, ValueError) as e:  # e.g. a learner that diverges at this rate
        row = {"cell": cid, **{k: _fmt(v) if k == "preset" else v for k, v in cell.items()},
               "error": str(e).splitlines()[0]}
    except CellInterrupted:
        raise
    except Exception as e:
        failed.write_text(f"{type(e).__name__}: {e}\n")
        raise
    row.update(node, **attempts(cell_dir))
    _write_json(done, row)
    tune.report(row)
