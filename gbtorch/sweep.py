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
"""
from __future__ import annotations

import argparse
import csv
import importlib.util
import itertools
import json
import os
import re
import signal
import socket
import sys
import time
from pathlib import Path

from . import config as C

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]
INSTALL = 'gbtorch sweep needs Ray Tune: pip install -e ".[sweep]"  (ray[tune]==2.60.0, tensorboard)'
TOP_KEYS = ("name", "description", "preset", "trials", "movements", "seeds", "eval_every", "checkpoint_every",
            "at", "x", "max_concurrent", "grid", "full")
SIZE_KEYS = ("trials", "movements", "seeds", "eval_every", "checkpoint_every", "at")
QS = (0.1, 0.25, 0.5, 0.75, 0.9)
QNAMES = ("q10", "q25", "median", "q75", "q90")


# -- the sweep file --------------------------------------------------------------------------------
def _flatten(tree: dict, prefix: str = "") -> dict:
    """[grid] with TOML dotted keys (babbling.lr = [...]) -> {"babbling.lr": [...]}, in file order."""
    flat = {}
    for k, v in tree.items():
        path = f"{prefix}{k}"
        if isinstance(v, dict):
            flat.update(_flatten(v, path + "."))
        else:
            flat[path] = v
    return flat


def resolve_preset(name: str, base: Path | None = None) -> Path:
    """'planar5' -> REPO/robots/planar5.toml; a path is taken relative to `base` (the sweep file), the repo,
    or the working directory."""
    p = Path(name)
    cands = [REPO / "robots" / f"{name}.toml"] if p.suffix != ".toml" and len(p.parts) == 1 else []
    if p.is_absolute():
        cands = [p]
    else:
        cands += [c / p for c in ([base] if base else []) + [REPO, Path.cwd()]]
    for c in cands:
        if c.is_file():
            return c.resolve()
    raise C.ConfigError(f"preset {name!r} not found (looked for {', '.join(str(c) for c in cands)})")


def _portable(path: Path) -> str:
    """A preset path as workers find it: relative to the repository when inside it (a cluster ships the repo)."""
    try:
        return str(path.resolve().relative_to(REPO))
    except ValueError:
        return str(path.resolve())


def _check_value(src: str, path: str, v) -> None:
    if path == "preset":
        if not isinstance(v, str):
            raise C.ConfigError(f"{src}: grid preset values must be preset names or paths (strings), "
                                f"got {type(v).__name__} {v!r}")
        return
    sec, key = path.split(".")
    t = C.SCHEMA[sec][key]
    if isinstance(v, bool) or not isinstance(v, t):
        raise C.ConfigError(f"{src}: grid {path} values must be {C._typename(t)}, got {type(v).__name__} {v!r}")


def _check_path(src: str, path: str) -> None:
    if path == "preset":
        return
    if path in ("run.seed", "run.trials", "run.movements", "run.eval_every"):
        raise C.ConfigError(f"{src}: grid {path}: set it with the top-level seeds / trials / movements / eval_every")
    sec, _, key = path.partition(".")
    spec = C.SCHEMA.get(sec)
    if not isinstance(spec, dict) or not key or "." in key:
        sections = [s for s, v in C.SCHEMA.items() if isinstance(v, dict)]
        raise C.ConfigError(f"{src}: unknown parameter path {path!r}; use preset or SECTION.KEY with SECTION one of "
                            f"{', '.join(sections)}")
    if key not in spec:
        raise C.ConfigError(f"{src}: unknown parameter path {path!r}; known in [{sec}]: {', '.join(spec)}")


def load_sweep(path, *, trials=None, movements=None, seeds=None, full=False, out=None) -> dict:
    """Read and validate a sweep file, apply the command-line sizes; returns the spec with its cells.
    Every cell's config is built and validated here, so bad input fails before anything is written."""
    p = Path(path)
    if not p.is_file():
        raise C.ConfigError(f"sweep file not found: {p}")
    try:
        raw = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise C.ConfigError(f"{p}: not valid TOML: {e}") from None
    src = str(p)
    for k in raw:
        if k not in TOP_KEYS:
            raise C.ConfigError(f"{src}: unknown key {k!r}; known: {', '.join(TOP_KEYS)}")
    size = {k: raw[k] for k in SIZE_KEYS if k in raw}
    if full:
        if "full" not in raw:
            raise C.ConfigError(f"{src}: --full needs a [full] table with the thesis's sizes")
        bad = sorted(set(raw["full"]) - set(SIZE_KEYS))
        if bad:
            raise C.ConfigError(f"{src}: unknown key full.{bad[0]!r}; known in [full]: {', '.join(SIZE_KEYS)}")
        size.update(raw["full"])
    for k, v in (("trials", trials), ("movements", movements), ("seeds", seeds)):
        if v is not None:
            size[k] = v
    for k in ("trials", "movements", "eval_every", "checkpoint_every"):
        v = size.get(k)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise C.ConfigError(f"{src}: {k} must be a positive int, got {v!r}")
    seeds_v = size.get("seeds", 1)
    if isinstance(seeds_v, int) and not isinstance(seeds_v, bool) and seeds_v >= 1:
        seed_list = list(range(seeds_v))
    elif isinstance(seeds_v, list) and seeds_v and all(isinstance(s, int) and not isinstance(s, bool) for s in seeds_v):
        seed_list = list(seeds_v)
    else:
        raise C.ConfigError(f"{src}: seeds must be a positive int K (seeds 0..K-1) or a non-empty list of ints, "
                            f"got {seeds_v!r}")
    at = size.get("at", [100, 1000])
    if not isinstance(at, list) or not all(isinstance(a, int) and not isinstance(a, bool) and a >= 0 for a in at):
        raise C.ConfigError(f"{src}: at must be a list of movement counts, got {at!r}")
    grid_raw = raw.get("grid", {})
    if not isinstance(grid_raw, dict):
        raise C.ConfigError(f"{src}: [grid] must be a table")
    grid = _flatten(grid_raw)
    for gpath, values in grid.items():
        _check_path(src, gpath)
        if not isinstance(values, list):
            raise C.ConfigError(f"{src}: grid {gpath} must be a list of values, got {type(values).__name__} {values!r}")
        if not values:
            raise C.ConfigError(f"{src}: grid {gpath} is empty: give at least one value")
        for v in values:
            _check_value(src, gpath, v)
        if len(set(map(repr, values))) != len(values):
            raise C.ConfigError(f"{src}: grid {gpath} repeats a value: {values!r}")
    if "preset" not in raw and "preset" not in grid:
        raise C.ConfigError(f"{src}: name a base preset (preset = \"planar5\") or a grid over preset")
    base = p.resolve().parent
    if "preset" in raw:
        if not isinstance(raw["preset"], str):
            raise C.ConfigError(f"{src}: preset must be a preset name or path (string), got {raw['preset']!r}")
    presets = {name: _portable(resolve_preset(name, base)) for name in grid.get("preset", [raw.get("preset")])
               if name is not None}
    if "preset" in raw:
        presets.setdefault(raw["preset"], _portable(resolve_preset(raw["preset"], base)))
    x = raw.get("x")
    numeric = [g for g, vs in grid.items() if g != "preset" and all(isinstance(v, (int, float)) for v in vs)]
    if x is None:
        x = numeric[0] if numeric else "m"
    if x != "m" and x not in numeric:
        raise C.ConfigError(f"{src}: x = {x!r} must be a numeric grid parameter or 'm' (the number of actions)")
    name = raw.get("name", p.stem)
    spec = {
        "name": name, "file": str(p.resolve()), "preset": raw.get("preset"), "presets": presets,
        "grid": grid, "seeds": seed_list, "trials": size.get("trials"), "movements": size.get("movements"),
        "eval_every": size.get("eval_every"), "checkpoint_every": size.get("checkpoint_every"),
        "at": at, "x": x, "max_concurrent": raw.get("max_concurrent"),
        "out": str(Path(out or Path("runs") / "sweeps" / name).resolve()),
    }
    spec["cells"] = [dict(zip(list(grid) + ["seed"], combo))
                     for combo in itertools.product(*grid.values(), seed_list)]
    ids = [cell_id(c) for c in spec["cells"]]
    if len(set(ids)) != len(ids):
        raise C.ConfigError(f"{src}: two cells get the same name ({ids}); make the grid values distinct")
    for cell in spec["cells"]:
        cfg = cell_config(spec, cell, src=f"{src} cell {cell_id(cell)}", repo=REPO)
        C.build_params(cfg.get("babbling", {}))
    return spec


def _fmt(v) -> str:
    if isinstance(v, list):
        return "-".join(map(_fmt, v))
    if isinstance(v, float):
        return repr(v)
    s = str(v)
    return Path(s).stem if s.endswith(".toml") else s


def cell_id(cell: dict) -> str:
    """A cell's directory name from its parameter values, e.g. preset=planar5,babbling.lr=0.1,seed=0."""
    name = ",".join(f"{k}={_fmt(v)}" for k, v in cell.items())
    return re.sub(r"[^A-Za-z0-9._=,+-]", "_", name)


def cell_config(spec: dict, cell: dict, src: str = "cell", repo: Path = REPO) -> dict:
    """The gbtorch config of one cell: its preset with the cell's values and the sweep's run sizes."""
    preset_name = cell.get("preset", spec["preset"])
    ppath = Path(spec["presets"][preset_name])
    cfg = C.load_preset(ppath if ppath.is_absolute() else repo / ppath)
    learner_type = cell.get("learner.type")
    if learner_type is not None and learner_type != cfg.get("learner", {}).get("type", "llm"):
        # as train.py --learner: another type drops the preset's learner settings (they belong to its type)
        cfg["learner"] = {k: v for k, v in cfg.get("learner", {}).items() if k == "coords"}
    for path, v in cell.items():
        if path in ("preset", "seed"):
            continue
        sec, key = path.split(".")
        cfg.setdefault(sec, {})[key] = v
    run = cfg.setdefault("run", {})
    run["seed"] = cell["seed"]
    for k in ("trials", "movements", "eval_every"):
        if spec.get(k) is not None:
            run[k] = spec[k]
    cfg["name"] = f"{spec['name']}/{cell_id(cell)}"
    return C.validate(cfg, src)


# -- one cell: a Ray Tune function trainable --------------------------------------------------------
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

    from .checkpoint import load_checkpoint
    from .evaluate import bootstrap_speed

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
    row["home_final_median"] = rows[-1]["home_median"]
    row["units_final_median"] = float(torch.as_tensor(count).float().median()) if count is not None else None
    row["seconds"] = summary["seconds"]
    row["samples_per_s"] = round(summary["trials"] * summary["samples"] / max(summary["seconds"], 1e-9), 1)
    row["error"] = ""
    return row


STOP_FILE = ".stop-requested"


class CellInterrupted(RuntimeError):
    """A cell stopped by the driver's Ctrl-C/SIGTERM; it resumes from its checkpoint.pt on the next run."""


def run_cell(config: dict, spec: dict) -> None:
    """Ray Tune trainable (function API): run one cell, or resume it from its checkpoint.pt, and report its row."""
    import torch
    from ray import tune

    from .checkpoint import CheckpointError, load_checkpoint

    torch.set_num_threads(1)
    cell = {k: config[k] for k in list(spec["grid"]) + ["seed"]}
    cid = cell_id(cell)
    cell_dir = Path(spec["out"]) / "cells" / cid
    cell_dir.mkdir(parents=True, exist_ok=True)
    done = cell_dir / "cell.json"
    if done.is_file():  # finished in an earlier run whose Ray state was lost: do not run it again
        _log(cell_dir, "skip: finished earlier")
        tune.report(json.loads(done.read_text()))
        return
    cfg = cell_config(spec, cell, src=cid)
    T = _train_module()
    ckpt_path = cell_dir / "checkpoint.pt"
    resume = None
    if ckpt_path.is_file():
        resume = load_checkpoint(ckpt_path)
        _log(cell_dir, f"resume from checkpoint.pt at sample {int(resume['loop_state']['t'])}")
    else:
        _log(cell_dir, "start")
    slow = float(spec.get("slow") or 0)  # tests: seconds of sleep per movement, so a signal lands mid-cell
    stop_file = Path(spec["out"]) / STOP_FILE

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
    _write_json(done, row)
    tune.report(row)


# -- the driver -------------------------------------------------------------------------------------
def _import_ray():
    try:
        import ray
        from ray import tune
    except ImportError:
        raise C.ConfigError(INSTALL) from None
    try:
        from .tblog import CurveLogger

        CurveLogger.check()
    except ImportError:
        raise C.ConfigError(INSTALL) from None
    return ray, tune


def check_address(address: str, timeout: float = 5.0) -> None:
    """Fail fast, in one line, when a Ray cluster address does not answer (ray.init would wait minutes)."""
    if address in ("auto", "local"):
        return
    m = re.fullmatch(r"(?:ray://)?\[?([^\]/]+?)\]?:(\d+)/?", address)
    if not m:
        raise C.ConfigError(f"--address {address!r}: expected ray://HOST:PORT (the head's client port, 10001) "
                            "or HOST:PORT")
    host, port = m.group(1), int(m.group(2))
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as e:
        raise C.ConfigError(f"--address {address}: cannot reach a Ray cluster at {host}:{port} "
                            f"({e.strerror or type(e).__name__}); start one with `ray start --head` "
                            "or check the address") from None


IDENTITY = ("name", "presets", "grid", "seeds", "trials", "movements", "eval_every", "checkpoint_every")


def check_out(spec: dict) -> None:
    """An existing OUT must hold this same sweep (same grid and sizes), else say so and change nothing."""
    out = Path(spec["out"])
    prev = out / "sweep.json"
    if prev.is_file():
        old = json.loads(prev.read_text())
        diff = [k for k in IDENTITY if old.get(k) != json.loads(json.dumps(spec.get(k)))]
        if diff:
            raise C.ConfigError(f"{out} holds another sweep (its {', '.join(diff)} differ); "
                                "re-run with the same sizes, or choose another --out")
    elif out.exists() and any(out.iterdir()):
        raise C.ConfigError(f"{out} exists and is not a sweep's directory; choose another --out")


def progress_callback(out: Path, ids: list, concurrency: int):
    """A Ray Tune callback printing cells done / running / left with an ETA on stderr, one line per change.
    Done counts the cells' cell.json files, so it stays right when Tuner.restore brings back this callback."""
    from ray import tune

    total, conc = len(ids), max(1, concurrency)

    class Progress(tune.Callback):
        def setup(self, **info):
            self.t0, self.running, self.finished = time.time(), set(), 0
            self.done0 = self._done()

        def _done(self):
            return sum((out / "cells" / i / "cell.json").is_file() for i in ids)

        def _show(self):
            done = self._done()
            left = max(0, total - done - len(self.running))
            el = time.time() - self.t0
            eta = "?"
            if done > self.done0:
                per = el / (done - self.done0)  # cells finished in this run, at `conc` at once
                eta = f"{per * (left + len(self.running)) / min(conc, max(1, left + len(self.running))):.0f} s"
            print(f"sweep: {done}/{total} cells done, {len(self.running)} running, {left} left; "
                  f"{el:.0f} s, ETA {eta}", file=sys.stderr, flush=True)

        def on_trial_start(self, iteration, trials, trial, **info):
            self.running.add(trial.trial_id)
            self._show()

        def on_trial_complete(self, iteration, trials, trial, **info):
            self.running.discard(trial.trial_id)
            self._show()

        def on_trial_error(self, iteration, trials, trial, **info):
            self.running.discard(trial.trial_id)
            self._show()

    return Progress()


def _dirname(trial) -> str:
    return "trial_" + trial.trial_id


def run_sweep(spec: dict, address: str | None = None, max_concurrent: int | None = None, plots: bool = True,
              quiet: bool = False) -> int:
    ray, tune = _import_ray()
    if address:
        check_address(address)
    check_out(spec)
    out = Path(spec["out"])
    T = _train_module()
    T.check_writable(out)
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    os.environ.setdefault("RAY_IGNORE_UNHANDLED_ERRORS", "1")  # a cell stopped by our signal, after Tune let go
    os.environ["TUNE_DISABLE_SIGINT_HANDLER"] = "1"  # ours (in _fit) stops the cells first, then Tune
    import logging

    if address:  # a cluster: ship this repository (gbtorch, train.py, robots/, urdf/) to the workers
        env = {"working_dir": str(REPO), "excludes": [".git", ".venv", "runs", "*.pt", "__pycache__", "*.egg-info"]}
    else:  # local: the workers import this checkout's gbtorch
        pp = os.pathsep.join([str(REPO)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
        env = {"env_vars": {"PYTHONPATH": pp, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}}
    old_term = signal.signal(signal.SIGTERM, signal.default_int_handler)  # as Ctrl-C until _fit's own handler
    try:
        # "local": always a fresh instance here, never a cluster that `ray start` left registered on this machine
        ray.init(address=address or "local", runtime_env=env, include_dashboard=False, logging_level=logging.WARNING,
                 log_to_driver=False, configure_logging=True)
    except (ConnectionError, RuntimeError, ValueError) as e:
        signal.signal(signal.SIGTERM, old_term)
        raise C.ConfigError(f"--address {address}: cannot connect to the Ray cluster ({str(e).splitlines()[0]})") \
            from None
    try:
        return _fit(spec, ray, tune, max_concurrent, plots, quiet)
    finally:
        ray.shutdown()
        signal.signal(signal.SIGTERM, old_term)


def _fit(spec, ray, tune, max_concurrent, plots, quiet) -> int:
    out = Path(spec["out"])
    _write_json(out / "sweep.json", {k: v for k, v in spec.items() if k != "slow"})
    cells = spec["cells"]
    ids = [cell_id(c) for c in cells]
    done0 = sum((out / "cells" / i / "cell.json").is_file() for i in ids)
    conc = max_concurrent or spec.get("max_concurrent") or int(ray.cluster_resources().get("CPU", 1))
    trainable = tune.with_resources(tune.with_parameters(run_cell, spec=spec), {"cpu": 1})
    exp = out / "ray"
    progress = progress_callback(out, ids, conc)
    if tune.Tuner.can_restore(str(exp)):
        if not quiet:
            print(f"sweep: resuming {exp} ({done0}/{len(cells)} cells finished)", file=sys.stderr)
        tuner = tune.Tuner.restore(str(exp), trainable, resume_unfinished=True, restart_errored=True)
    else:
        param_space = {k: tune.grid_search(v) for k, v in spec["grid"].items()}
        param_space["seed"] = tune.grid_search(spec["seeds"])
        tuner = tune.Tuner(
            trainable, param_space=param_space,
            tune_config=tune.TuneConfig(max_concurrent_trials=conc, trial_dirname_creator=_dirname, reuse_actors=True),
            run_config=tune.RunConfig(name="ray", storage_path=str(out), verbose=0,
                                      callbacks=[] if quiet else [progress],
                                      failure_config=tune.FailureConfig(max_failures=0)))
    stop_file = out / STOP_FILE
    stop_file.unlink(missing_ok=True)
    got = []

    def on_signal(signum, frame):
        # first Ctrl-C/SIGTERM: running cells stop after their current sample (checkpoint.pt), and Ray Tune
        # ends the run gracefully, saving its experiment state (SIGUSR1 is Tune's own graceful stop); a second
        # signal aborts at once (cells then resume from their last periodic checkpoint)
        if got:
            raise KeyboardInterrupt
        got.append(signal.Signals(signum).name)
        stop_file.touch()
        if signal.getsignal(signal.SIGUSR1) in (signal.SIG_DFL, None):  # Tune's loop has not started yet
            raise KeyboardInterrupt
        signal.raise_signal(signal.SIGUSR1)

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in old:
        signal.signal(s, on_signal)
    results = None
    try:
        results = tuner.fit()
    except KeyboardInterrupt:
        pass
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        stop_file.unlink(missing_ok=True)
    rows = [json.loads((out / "cells" / i / "cell.json").read_text()) if (out / "cells" / i / "cell.json").is_file()
            else None for i in ids]
    finished = [r for r in rows if r is not None]
    write_csv(out / "sweep.csv", finished, spec)
    missing = [i for i, r in zip(ids, rows) if r is None]
    if missing and not got and results is not None:  # not our signal: cells that raised (a bug, a lost worker)
        for r in results:
            if r.error is not None:
                print(f"error: a cell failed: {str(r.error).strip().splitlines()[-1][:300]}", file=sys.stderr)
        print(f"sweep: {len(missing)}/{len(cells)} cells failed ({out / 'sweep.csv'} has the others); fix the cause "
              f"and re-run the same command to retry them", file=sys.stderr)
        return 1
    if missing:
        print(f"sweep interrupted: {len(finished)}/{len(cells)} cells finished ({out / 'sweep.csv'} has those); "
              f"re-run the same command to resume", file=sys.stderr)
        return 130
    errors = [r for r in finished if r.get("error")]
    for r in errors:
        print(f"warning: cell {r['cell']}: {r['error']}", file=sys.stderr)
    figs = write_plots(out, finished, spec) if plots else []
    if not quiet:
        print(format_table(finished, spec))
        print(f"sweep: {len(cells)} cells in {out / 'sweep.csv'}" + (f"; figures {', '.join(map(str, figs))}" if figs else ""),
              file=sys.stderr)
    return 0


def columns(spec: dict) -> list:
    cols = ["cell", *spec["grid"], "seed", "m", "lr", "trials", "movements", "S10", "S25", "S50", "S75", "S90",
            "dx0_median"]
    cols += [f"dx{r}_{q}" for r in spec["at"] for q in QNAMES]
    return cols + ["dx_final_median", "dx_final_mean", "home_final_median", "units_final_median", "seconds",
                   "samples_per_s", "error"]


def write_csv(path: Path, rows: list, spec: dict) -> None:
    cols = columns(spec)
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
    head = [*keys, "m", "S10", "S50", "S90", *[f"D^X@{r}" for r in r0], "D^X final", "D^home", "s", "samples/s"]
    lines = []
    for r in rows:
        vals = [_fmt(r.get(k)) for k in keys] + [r.get("m")]
        if r.get("error"):
            lines.append(vals + ["error: " + r["error"]])
            continue
        f = (lambda v: "" if v is None else f"{v:.4f}")
        vals += [r.get("S10"), r.get("S50"), r.get("S90"), *[f(r.get(f"dx{a}_median")) for a in r0],
                 f(r.get("dx_final_median")), f(r.get("home_final_median")), r.get("seconds"), r.get("samples_per_s")]
        lines.append(["-" if v is None else v for v in vals])
    table = [head] + [[str(v) for v in ln] for ln in lines]
    w = [max(len(t[i]) for t in table if i < len(t)) for i in range(len(head))]
    return "\n".join("  ".join(c.rjust(w[i]) if i < len(w) else c for i, c in enumerate(t)) for t in table)


def write_plots(out: Path, rows: list, spec: dict) -> list:
    """Thesis-style figures (Fig. 6.5 / 6.9): S(Q, 0.1 D0) vs x, final D^X and D^home vs x, all median curves."""
    try:
        from . import plots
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


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="gbtorch-sweep", description=__doc__,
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


def main(argv=None) -> int:
    args = parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
