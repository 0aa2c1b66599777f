"""The sweep driver: Ray (a local instance or a cluster), Ray Tune's experiment (restored when it exists),
progress on stderr, Ctrl-C/SIGTERM handling, and the outputs at the end."""
from __future__ import annotations

import json
import os
import re
import signal
import socket
import sys
import time
from pathlib import Path

from .. import config as C
from .cell import FAILED, STOP_FILE, _train_module, _write_json, run_cell
from .cluster import check_storage, head_lost_exit, watch_head
from .report import format_table, write_csv, write_plots
from .spec import REPO, cell_id

RETRIES = 3  # Ray Tune restarts a cell this often (a lost node); it resumes from its own checkpoint.pt
INSTALL = 'gbtorch sweep needs Ray Tune: pip install -e ".[sweep]"  (ray[tune]==2.60.0, tensorboard)'


def _import_ray():
    try:
        import ray
        from ray import tune
    except ImportError:
        raise C.ConfigError(INSTALL) from None
    try:
        from ..tblog import CurveLogger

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
    existed = out.exists()
    T = _train_module()
    T.check_writable(out)
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    os.environ.setdefault("RAY_IGNORE_UNHANDLED_ERRORS", "1")  # a cell stopped by our signal, after Tune let go
    os.environ["TUNE_DISABLE_SIGINT_HANDLER"] = "1"  # ours (in _fit) stops the cells first, then Tune
    import logging

    if address:  # a cluster: ship this repository (gbtorch, train.py, robots/, urdf/) to the workers
        env = {"working_dir": str(REPO), "excludes": [".git", ".venv", "runs", "*.pt", "__pycache__", "*.egg-info"],
               "env_vars": {"OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}}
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
    watch = None
    try:
        try:
            check_storage(ray, out)
        except C.ConfigError:
            if not existed and out.is_dir() and not any(out.iterdir()):
                out.rmdir()  # bad input leaves nothing behind
            raise
        if address:
            watch = watch_head(address, head_lost_exit(address, out, lambda: _write_rows(spec)))
        return _fit(spec, ray, tune, max_concurrent, plots, quiet)
    finally:
        if watch is not None:
            watch.set()
        ray.shutdown()
        signal.signal(signal.SIGTERM, old_term)


def _write_rows(spec) -> list:
    """sweep.csv of the cells finished so far (their cell.json); returns every cell's row, None if unfinished."""
    out = Path(spec["out"])
    files = [out / "cells" / cell_id(c) / "cell.json" for c in spec["cells"]]
    rows = [json.loads(f.read_text()) if f.is_file() else None for f in files]
    write_csv(out / "sweep.csv", [r for r in rows if r is not None], spec)
    return rows


def _fit(spec, ray, tune, max_concurrent, plots, quiet) -> int:
    out = Path(spec["out"])
    _write_json(out / "sweep.json", {k: v for k, v in spec.items() if k != "slow"})
    cells = spec["cells"]
    ids = [cell_id(c) for c in cells]
    done0 = sum((out / "cells" / i / "cell.json").is_file() for i in ids)
    for i in ids:  # a new command retries the cells that failed in the last one
        (out / "cells" / i / FAILED).unlink(missing_ok=True)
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
                                      failure_config=tune.FailureConfig(max_failures=RETRIES)))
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
    rows = _write_rows(spec)
    finished = [r for r in rows if r is not None]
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
