"""Parameter sweeps as Ray Tune experiments: one gbtorch run (train.py's `train()`, B trials batched) per cell.

    python -m gbtorch.sweep robots/sweeps/lr.toml                       # local Ray instance, all cores
    python -m gbtorch.sweep robots/sweeps/lr.toml --trials 2 --movements 20 --out runs/try
    python -m gbtorch.sweep robots/sweeps/lr.toml --full                 # the thesis's size ([full] table)
    python -m gbtorch.sweep SWEEP.toml --address ray://HEAD:10001        # a Ray cluster (or RAY_ADDRESS)

A sweep file (TOML):

    name = "lr"
    preset = "planar5"                 # base preset: a name in robots/ or a path
    trials = 10                        # B trials per cell, batched in one run
    movements = 3000
    seeds = 1                          # K seeds 0..K-1 per cell, or an explicit list [0, 7]
    eval_every = 10                    # optional; checkpoint_every, at = [100, 1000], x = "babbling.lr"
    [grid]                             # one list per parameter path; the cells are their product
    preset = ["planar5", "planar20"]
    babbling.lr = [0.01, 0.1, 0.5]
    [full]                             # --full: these replace the top-level sizes
    trials = 100

Each cell writes `OUT/cells/CELL/` (train.py's metrics.csv, summary.json, checkpoint.pt, plus cell.json: its
sweep.csv row, and log.txt: one line per start, resume or skip) and TensorBoard curves under
`OUT/tensorboard/CELL/`. Ray Tune keeps the experiment state under `OUT/ray/`; re-running the same command
restores it (`Tuner.restore`): finished cells are not run again, interrupted ones resume from their own
checkpoint.pt (bit-identical to an uninterrupted cell). At the end `OUT/sweep.csv` and the figures.

The package: spec (the sweep file and its cells), cell (one cell as a Ray Tune trainable), driver (Ray, the
experiment, signals), report (sweep.csv, table, figures); this module is the command line.
"""
from __future__ import annotations

import argparse
import os
import sys

from .. import config as C
from .cell import STOP_FILE, CellInterrupted, cell_row, run_cell  # noqa: F401
from .driver import IDENTITY, INSTALL, check_address, check_out, progress_callback, run_sweep  # noqa: F401
from .report import QNAMES, QS, columns, format_table, write_csv, write_plots  # noqa: F401
from .spec import REPO, SIZE_KEYS, TOP_KEYS, cell_config, cell_id, load_sweep, resolve_preset  # noqa: F401


def parse_args(argv=None, prog: str = "gbtorch-sweep"):
    ap = argparse.ArgumentParser(prog=prog, description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweep", help="sweep file (TOML), e.g. robots/sweeps/lr.toml")
    ap.add_argument("--trials", type=int, help="trials per cell (overrides the sweep file)")
    ap.add_argument("--movements", type=int, help="movements per cell")
    ap.add_argument("--seeds", type=int, help="K seeds 0..K-1 per cell")
    ap.add_argument("--full", action="store_true", help="the thesis's size (the sweep file's [full] table)")
    ap.add_argument("--out", help="output directory (default runs/sweeps/NAME)")
    ap.add_argument("--address", help="Ray cluster, e.g. ray://HEAD:10001 (default: RAY_ADDRESS, else a local Ray)")
    ap.add_argument("--max-concurrent", type=int, help="cells at once (default: the cluster's CPUs)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--quiet", action="store_true")
    return ap.parse_args(argv)


def main(argv=None, prog: str = "gbtorch-sweep") -> int:
    """`gbtorch sweep ...` / gbtorch-sweep: exit 0, 130 when interrupted, 2 with one line for a user error."""
    args = parse_args(argv, prog)
    try:
        for flag in ("trials", "movements", "seeds", "max_concurrent"):
            v = getattr(args, flag)
            if v is not None and v < 1:
                raise C.ConfigError(f"--{flag.replace('_', '-')} must be a positive number, got {v}")
        spec = load_sweep(args.sweep, trials=args.trials, movements=args.movements, seeds=args.seeds,
                          full=args.full, out=args.out)
        spec["slow"] = float(os.environ.get("GBTORCH_SWEEP_SLOW", "0") or 0)
        address = args.address or os.environ.get("RAY_ADDRESS") or None
        return run_sweep(spec, address, args.max_concurrent, plots=not args.no_plots, quiet=args.quiet)
    except C.ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sweep interrupted before the cells started; re-run the same command", file=sys.stderr)
        return 130
