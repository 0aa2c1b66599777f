#!/usr/bin/env python
"""A robot in another process (issue 26): the loop's rate with the plant behind `gbtorch serve` on loopback
against the same plant in process, in the same run; and a faulted run that must lose nothing.

Rates: for planar5 and UR5, B = 1 and 20, server latency 0 and 5 ms: loop steps/s (one step = B trial-samples)
of `loop.run_movements(M)` (no evaluation) in process and remote, and whether the two runs' learners end
bit-identical. Faulted: robots/remote.toml (planar5, 50 trials, 1000 movements) against a server with
--drop 0.01 --nan 0.01 --die-after N, restarted on the same port when it dies; checks that the run finishes
with every metrics row (0, 10, ..., 1000), skipped_samples == the NaNs both servers injected, no command
executed twice (steps of both servers == samples), and its final median D^X within 10 % of the in-process run's.

    OMP_NUM_THREADS=1 nice python benchmarks/remote.py                       # all of it
    OMP_NUM_THREADS=1 nice python benchmarks/remote.py --movements 1000 --latency-movements 100 --skip-faults
    OMP_NUM_THREADS=1 nice python benchmarks/remote.py --only-faults
"""
from __future__ import annotations

import argparse
import json
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gbtorch import config as C  # noqa: E402
from gbtorch.spec.build import build  # noqa: E402
from gbtorch.train import train  # noqa: E402

PRESETS = {"planar5": "robots/planar5.toml", "ur5": "robots/ur5.toml"}


def start(preset: str, bind: str, *flags) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "gbtorch", "serve", str(ROOT / preset), "--bind", bind, "--quiet",
                             *flags], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    line = proc.stdout.readline()
    m = re.search(r" on (tcp://\S+) \(session", line)
    if not m:
        proc.kill()
        raise SystemExit(f"server did not start: {line!r} {proc.stderr.read()}")
    return proc, m.group(1)


def stats(proc: subprocess.Popen) -> dict:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    return json.loads([ln for ln in err.splitlines() if ln.startswith("stats: ")][-1][len("stats: "):])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def timed_run(cfg: dict, movements: int):
    run = build(cfg)
    t0 = time.perf_counter()
    run.loop.run_movements(movements)
    return time.perf_counter() - t0, run


def rates(movements: int, latency_movements: int, robots, trials) -> list[dict]:
    rows = []
    for name in robots:
        base = C.load_preset(ROOT / PRESETS[name])
        for latency in (0, 5):
            M = movements if latency == 0 else latency_movements
            proc, ep = start(PRESETS[name], "tcp://127.0.0.1:*", "--latency", str(latency))
            try:
                for B in trials:
                    cfg = {**base, "run": {**base.get("run", {}), "trials": B}}
                    s_in, r_in = timed_run(cfg, M)
                    remote = {**cfg, "plant": {"type": "remote", "address": ep, "timeout": 5.0}}
                    s_re, r_re = timed_run(remote, M)
                    same = all(torch.equal(a, b) for a, b in zip(r_in.model.state_dict().values(),
                                                                 r_re.model.state_dict().values()))
                    steps = M * r_in.loop.params.L
                    rows.append({"robot": name, "B": B, "latency_ms": latency, "movements": M,
                                 "in_process_steps_s": steps / s_in, "remote_steps_s": steps / s_re,
                                 "ratio": s_in / s_re, "remote_trial_samples_s": steps * B / s_re,
                                 "identical": same})
                    r_re.plant.close()
                    print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
            finally:
                stats(proc)
    return rows


def faulted(movements: int, die_after: int, timeout: float, trials: int) -> dict:
    """The faulted remote run against the in-process run of the same preset."""
    out = Path(tempfile.mkdtemp(prefix="gb_remote_"))
    cfg = C.load_preset(ROOT / "robots" / "planar5.toml")
    cfg["run"].update(movements=movements, trials=trials)
    t0 = time.perf_counter()
    ref = train(cfg, out / "inproc", quiet=True, plots=False)
    t_in = time.perf_counter() - t0
    bind = f"tcp://127.0.0.1:{free_port()}"
    faults = ("--drop", "0.01", "--nan", "0.01")
    first, ep = start("robots/planar5.toml", bind, *faults, "--die-after", str(die_after))
    lives = [first]

    def restart():
        first.wait()
        lives.append(start("robots/planar5.toml", ep, *faults, "--fault-seed", "1")[0])
    threading.Thread(target=restart, daemon=True).start()
    rcfg = C.load_preset(ROOT / "robots" / "remote.toml")
    rcfg["plant"].update(address=ep, timeout=timeout, retries=600)
    rcfg["run"].update(movements=movements, trials=trials)
    t0 = time.perf_counter()
    got = train(rcfg, out / "remote", quiet=True, plots=False)
    t_re = time.perf_counter() - t0
    st = [stats(p) for p in lives]
    marks = [int(line.split(",")[0]) for line in (out / "remote" / "metrics.csv").read_text().splitlines()[1:]]
    every = cfg["run"]["eval_every"]
    result = {"movements": movements, "trials": got["trials"], "server_lives": len(st),
              "steps_per_life": [s["steps"] for s in st], "samples": got["samples"],
              "dropped": sum(s["dropped"] for s in st), "answered_from_cache": sum(s["repeats"] for s in st),
              "nan_injected": sum(s["nan"] for s in st), "skipped_samples": got["skipped_samples"],
              "rows_continuous": marks == list(range(0, movements + 1, every)),
              "never_twice": sum(s["steps"] for s in st) == got["samples"],
              "dx_in_process": ref["dx_final_median"], "dx_remote": got["dx_final_median"],
              "dx_ratio": got["dx_final_median"] / ref["dx_final_median"], "seconds_in": t_in, "seconds_remote": t_re}
    result["nothing_lost"] = (result["rows_continuous"] and result["never_twice"] and not got["interrupted"]
                              and result["skipped_samples"] == result["nan_injected"])
    return result


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--movements", type=int, default=1000, help="movements per rate run at latency 0")
    ap.add_argument("--latency-movements", type=int, default=100, help="movements per rate run at 5 ms "
                    "(1000 would be 125 s of sleeping per B = 1 run)")
    ap.add_argument("--robots", default="planar5,ur5")
    ap.add_argument("--trials", default="1,20")
    ap.add_argument("--skip-faults", action="store_true")
    ap.add_argument("--only-faults", action="store_true")
    ap.add_argument("--fault-movements", type=int, default=1000)
    ap.add_argument("--fault-trials", type=int, default=50, help="trials of the faulted run (D^X is a median over "
                    "them: 10 trials' median moves by 25 %% between runs that differ in one skipped sample)")
    ap.add_argument("--timeout", type=float, default=0.1, help="client timeout of the faulted run (s)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if not args.only_faults:
        rows = rates(args.movements, args.latency_movements, args.robots.split(","),
                     [int(b) for b in args.trials.split(",")])
        print("| robot | B | server latency | movements | in process steps/s | remote steps/s | remote / in process "
              "| remote trial-samples/s | learners bit-identical |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['robot']} | {r['B']} | {r['latency_ms']} ms | {r['movements']} | {r['in_process_steps_s']:.0f} "
                  f"| {r['remote_steps_s']:.0f} | {r['ratio']:.2f} | {r['remote_trial_samples_s']:.0f} "
                  f"| {'yes' if r['identical'] else 'NO'} |")
    if not args.skip_faults:
        f = faulted(args.fault_movements, die_after=args.fault_movements * 25 // 2, timeout=args.timeout,
                    trials=args.fault_trials)
        print(json.dumps(f, indent=2))


if __name__ == "__main__":
    main()
