"""A Ray cluster of real nodes on this machine for the cluster tests: a head and workers, one CPU each, each with
its own --temp-dir and ports, started by `ray start --block` in a process group of its own so that every Ray
process of a node is stopped (or killed, as a lost machine) by that group, never by name."""
from __future__ import annotations

import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RAY = str(Path(sys.executable).with_name("ray"))
ENV = {"RAY_AUTH_MODE": "token", "RAY_USAGE_STATS_ENABLED": "0", "OMP_NUM_THREADS": "1"}


def _free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("", port))
        except OSError:
            return False
    return True


def _ports(n: int) -> list:
    """n consecutive free ports (a node's fixed ports, then its workers' range)."""
    for _ in range(200):
        base = random.randrange(20000, 60000 - n)
        if all(_free(p) for p in range(base, base + n)):
            return list(range(base, base + n))
    raise RuntimeError("no free port range")


class Cluster:
    """`start()` the head, `add()` workers; `kill(node)` SIGKILLs a node's process group (a lost machine),
    `kill_raylet(node)` only its raylet; `stop()` ends every group this object started."""

    def __init__(self, cpus: int = 1):
        self.tmp = Path(tempfile.mkdtemp(prefix="gbr", dir="/tmp"))  # short: Ray's socket paths have a limit
        self.cpus, self.nodes, self.port = cpus, {}, None

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    def _start(self, name: str, argv: list, env: dict | None = None, timeout: float = 90) -> None:
        p = _ports(60)
        d = self.tmp / name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir()
        log = open(self.tmp / f"{name}.log", "w")
        cmd = [RAY, "start", "--block", "--node-ip-address=127.0.0.1", f"--num-cpus={self.cpus}",
               f"--temp-dir={d}", f"--node-manager-port={p[1]}", f"--object-manager-port={p[2]}",
               f"--dashboard-agent-listen-port={p[3]}", f"--dashboard-agent-grpc-port={p[4]}",
               f"--metrics-export-port={p[5]}", f"--runtime-env-agent-port={p[6]}", f"--min-worker-port={p[10]}",
               f"--max-worker-port={p[59]}", "--disable-usage-stats", *(argv(p) if callable(argv) else argv)]
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, **ENV, **(env or {})})
        self.nodes[name] = proc
        t0 = time.time()
        while "block forever" not in (self.tmp / f"{name}.log").read_text():
            if proc.poll() is not None or time.time() - t0 > timeout:
                self.stop()
                raise RuntimeError(f"ray start ({name}) failed:\n" + (self.tmp / f"{name}.log").read_text()[-3000:])
            time.sleep(0.2)

    def start(self, port: int | None = None) -> Cluster:
        def head(p):
            self.port = port or self.port or p[0]
            return ["--head", f"--port={self.port}", "--include-dashboard=false", f"--ray-client-server-port={p[7]}"]
        self._start("head", head)
        return self

    def add(self, name: str = "worker", env: dict | None = None) -> None:
        self._start(name, [f"--address={self.address}"], env)

    def node_ids(self, timeout: float = 60) -> list:
        """[(node id, is head)] of the alive nodes, asked of the cluster by a short driver."""
        code = ("import json, ray; from gbtorch.sweep.cluster import nodes; "
                f"ray.init(address={self.address!r}, log_to_driver=False); "
                "print(json.dumps([(n, h) for n, _, h in nodes(ray)]))")
        r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                           env={**os.environ, **ENV})
        return [tuple(x) for x in json.loads(r.stdout.strip().splitlines()[-1])]

    def pids(self, name: str) -> dict:
        """pid -> command name of every process in a node's group."""
        pg, out = self.nodes[name].pid, {}
        for d in Path("/proc").iterdir():
            if d.name.isdigit():
                try:
                    stat = (d / "stat").read_text()
                    f = stat.rsplit(")", 1)[1].split()
                    if int(f[2]) == pg and f[0] != "Z":  # a zombie is already gone
                        out[int(d.name)] = stat[stat.index("(") + 1:stat.rindex(")")]
                except (OSError, ValueError, IndexError):
                    pass
        return out

    def kill_raylet(self, name: str) -> int:
        pid = [p for p, c in self.pids(name).items() if c == "raylet"][0]
        os.kill(pid, signal.SIGKILL)
        return pid

    def kill(self, name: str, sig=signal.SIGKILL, grace: float = 5) -> None:
        proc = self.nodes.pop(name, None)
        if proc is None:
            return
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        self.nodes[name] = proc  # until its group is empty
        t0 = time.time()
        while self.pids(name) and time.time() - t0 < grace:
            time.sleep(0.2)
        if self.pids(name):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            time.sleep(0.5)
        proc.wait(timeout=10)
        del self.nodes[name]

    def stop(self) -> None:
        for name in list(self.nodes):
            self.kill(name, signal.SIGTERM)
        shutil.rmtree(self.tmp, ignore_errors=True)
