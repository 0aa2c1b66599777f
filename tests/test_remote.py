"""A robot in another process (issue 26): RemotePlant against real `gbtorch serve` processes on loopback.

Every server a test starts is killed by the `servers` fixture; every wait is bounded. The reference is the
in-process planar5 run with the same settings: a remote run without faults (and with lost replies, which are
resent and answered from the server's cache) must write the same metrics.csv byte for byte.
"""
from __future__ import annotations

import json
import os
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch

zmq = pytest.importorskip("zmq")

from gbtorch import config as C  # noqa: E402
from gbtorch.checkpoint import load_checkpoint  # noqa: E402
from gbtorch.errors import ConfigError  # noqa: E402
from gbtorch.plants import wire  # noqa: E402
from gbtorch.spec.plants import build_plant  # noqa: E402
from gbtorch.train import train  # noqa: E402
from gbtorch.train_cli import main as train_main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RUN = {"trials": 2, "movements": 8, "eval_every": 2}          # 200 samples
SAMPLES = 8 * 25
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Servers:
    """Starts `gbtorch serve` processes (loopback only) and kills every one at the end."""

    def __init__(self):
        self.procs = []

    def start(self, *flags, bind="tcp://127.0.0.1:*", preset="robots/planar5.toml"):
        proc = subprocess.Popen([sys.executable, "-m", "gbtorch", "serve", str(ROOT / preset), "--bind", bind,
                                 "--quiet", *flags], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                cwd=ROOT, env=ENV)
        self.procs.append(proc)
        return proc

    @staticmethod
    def endpoint(proc, timeout=90.0) -> str:
        ready, _, _ = select.select([proc.stdout], [], [], timeout)
        assert ready, "the server did not announce itself in time"
        line = proc.stdout.readline()
        m = re.search(r" on (tcp://\S+) \(session", line)
        assert m, f"no endpoint in {line!r}; stderr: {proc.stderr.read() if proc.poll() is not None else ''}"
        return m.group(1)

    @staticmethod
    def stats(proc, timeout=30.0) -> dict:
        """Stop the server (SIGTERM) if it runs; its `stats:` line."""
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=timeout)
        line = [ln for ln in err.splitlines() if ln.startswith("stats: ")]
        assert line, err
        return json.loads(line[-1][len("stats: "):])

    def close(self):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            try:
                p.communicate(timeout=10)
            except (subprocess.TimeoutExpired, ValueError):
                pass


@pytest.fixture
def servers():
    s = Servers()
    yield s
    s.close()


POOL = {"plain": (), "drop": ("--drop", "0.05", "--fault-seed", "1"), "nan": ("--nan", "0.03"),
        "refused": ("--refuse", "0.03"), "garbled": ("--garble", "0.03"), "stop": ("--stop-after", "50")}


@pytest.fixture(scope="module")
def pool():
    """The servers with fixed faults, started at once (their start-up overlaps): name -> (process, endpoint)."""
    s = Servers()
    procs = {name: s.start(*flags) for name, flags in POOL.items()}
    try:
        yield {name: (p, s.endpoint(p)) for name, p in procs.items()}
    finally:
        s.close()


def remote_cfg(address: str, **plant) -> dict:
    cfg = C.load_preset(ROOT / "robots" / "remote.toml")
    cfg["plant"].update(address=address, **plant)
    cfg["run"].update(RUN)
    return cfg


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> bytes:
    """metrics.csv of the in-process planar5 run."""
    cfg = C.load_preset(ROOT / "robots" / "planar5.toml")
    cfg["run"].update(RUN)
    out = tmp_path_factory.mktemp("inproc")
    train(cfg, out, quiet=True, plots=False)
    return (out / "metrics.csv").read_bytes()


def test_wire_round_trip_is_exact():
    t = torch.randn(7, 5, dtype=torch.float32) * 3
    t[2, 1] = float("nan")
    back = wire.tensor(json.loads(json.dumps(wire.rows(t))), (7, 5), torch.float32)
    assert torch.equal(back.view(torch.int32)[torch.isfinite(t)], t.view(torch.int32)[torch.isfinite(t)])
    assert torch.isnan(back[2, 1]) and wire.rows(t)[2][1] is None
    assert wire.tensor([[1.0, 2.0]], (1, 3), torch.float32) is None          # wrong shape: malformed
    assert torch.isnan(wire.tensor([None, [1.0, None]], (2, 2), torch.float32)).tolist() == [[True, True], [False, True]]
    assert wire.decode(b"\x00 garbled") is None and wire.decode(b'{"v": 99}') is None


def test_remote_run_equals_in_process_and_lost_replies_never_execute_twice(pool, reference, tmp_path):
    for name in ("plain", "drop"):
        train(remote_cfg(pool[name][1], timeout=0.3, retries=5), tmp_path / name, quiet=True, plots=False)
        assert (tmp_path / name / "metrics.csv").read_bytes() == reference, name
    d = Servers.stats(pool["drop"][0])
    assert d["dropped"] > 0 and d["steps"] == SAMPLES          # every dropped reply was resent, none executed twice
    assert d["repeats"] >= d["dropped"]


@pytest.mark.parametrize("stat, per", [("nan", 1), ("refused", 1), ("garbled", 2)])
def test_bad_replies_are_skipped_and_counted(pool, tmp_path, stat, per):
    """NaN readings and refused trials: that trial's sample; a malformed reply: all B = 2 trials' samples."""
    proc, ep = pool[stat]
    summary = train(remote_cfg(ep), tmp_path, quiet=True, plots=False)
    st = Servers.stats(proc)
    assert st[stat] > 0 and summary["skipped_samples"] == per * st[stat]
    assert summary["samples"] == SAMPLES and st["steps"] == SAMPLES
    counts = load_checkpoint(tmp_path / "checkpoint.pt")["plant_state"]["_extra_state"]["counts"]
    assert counts[{"garbled": "malformed"}.get(stat, stat)] == per * st[stat]


def test_no_server_is_one_line_within_the_timeout(tmp_path, capfd):
    address = f"tcp://127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=f"no robot server answers at {re.escape(address)}"):
        build_plant({"type": "remote", "address": address, "timeout": 0.4})
    assert time.monotonic() - t0 < 0.4 + 0.5
    assert train_main([str(ROOT / "robots" / "remote.toml"), "--address", address, "--out", str(tmp_path)]) == 2
    assert capfd.readouterr().err.strip().splitlines() == [
        f"error: plant (type remote): no robot server answers at {address} (waited 1 s); start one with: "
        f"gbtorch serve PRESET --bind {address}"]


def test_server_checks_against_the_preset(pool):
    ep = pool["plain"][1]
    with pytest.raises(ConfigError, match="home"):
        build_plant({"type": "remote", "address": ep, "home": [0.0] * 5})
    other = C.load_preset(ROOT / "robots" / "planar20.toml")["plant"]
    with pytest.raises(ConfigError, match="serves another robot than plant.model"):
        build_plant({"type": "remote", "address": ep, "model": other})
    with pytest.raises(ConfigError, match="--address applies to a remote plant"):
        from gbtorch.train_cli import config_from_args, parse_args
        config_from_args(parse_args(["robots/planar5.toml", "--address", ep]))


def test_serve_flags_are_one_line_errors(pool, capfd):
    from gbtorch.serve import main as serve_main

    planar5 = str(ROOT / "robots" / "planar5.toml")
    for flags, line in ((["--drop", "2"], "error: --drop must be a probability in [0, 1], got 2.0"),
                        (["--latency", "-1"], "error: --latency must be a finite number >= 0, got -1.0"),
                        (["--bind", pool["plain"][1]], f"error: cannot bind {pool['plain'][1]} (Address already in use)"),
                        ([], None)):
        if line is None:              # a remote preset cannot be served
            assert serve_main([str(ROOT / "robots" / "remote.toml")]) == 2
            assert "its plant is itself remote" in capfd.readouterr().err
            continue
        assert serve_main([planar5, *flags]) == 2
        err = capfd.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(line), err


def test_max_step_is_enforced_before_sending(pool):
    plant = build_plant({"type": "remote", "address": pool["plain"][1], "max_step": 0.01})
    home = plant.home[None]
    q, x = plant.step(home + torch.tensor([[0.5, -0.5, 0.005, 0.0, 0.2]]))
    want = home + torch.tensor([[0.01, -0.01, 0.005, 0.0, 0.01]])
    assert torch.equal(q, torch.clamp(home + torch.tensor([[0.5, -0.5, 0.005, 0.0, 0.2]]), home - 0.01, home + 0.01))
    assert torch.allclose(q, want) and torch.equal(x, plant.model(q))
    assert plant.counts["limited"] == 1


def run_train(*args) -> int:
    """`python train.py ARGS --quiet --no-plots` in this process (the command's exit status)."""
    return train_main([*args, "--quiet", "--no-plots"])


def preset_file(tmp_path, address, **plant) -> str:
    """robots/remote.toml with other plant settings and the test's run sizes, as a file."""
    text = (ROOT / "robots" / "remote.toml").read_text().replace("tcp://127.0.0.1:5555", address)
    for k, v in plant.items():
        text = re.sub(rf"^{k} = .*$", f"{k} = {v}", text, flags=re.M)
    for k, v in RUN.items():
        text = re.sub(rf"^{k} = .*$", f"{k} = {v}", text, flags=re.M)
    path = tmp_path / "remote.toml"
    path.write_text(text)
    return str(path)


def test_lost_server_stops_as_sigterm_and_resume_continues(servers, reference, tmp_path, capfd):
    first = servers.start("--die-after", "100", bind=f"tcp://127.0.0.1:{free_port()}")
    ep = servers.endpoint(first)
    out = tmp_path / "run"
    assert run_train(preset_file(tmp_path, ep, timeout=0.5, retries=2), "--out", str(out)) == 130
    io = capfd.readouterr()
    assert f"stop: the robot server at {ep} did not answer 3 tries of 0.5 s" in io.err
    assert json.loads(io.out)["samples"] == 100 and (out / "checkpoint.pt").is_file()
    assert servers.stats(first)["steps"] == 100
    second = servers.start()                           # back, on another port: --address moves the resumed run
    assert run_train("--resume", str(out), "--address", servers.endpoint(second)) == 0
    assert (out / "metrics.csv").read_bytes() == reference
    assert servers.stats(second)["steps"] == SAMPLES - 100


def test_server_restart_mid_run_loses_nothing(servers, reference, tmp_path, capfd):
    first = servers.start("--die-after", "60", bind=f"tcp://127.0.0.1:{free_port()}")
    ep = servers.endpoint(first)
    started = []

    def restart():
        first.wait(timeout=120)
        started.append(servers.start(bind=ep))
    watcher = threading.Thread(target=restart, daemon=True)
    watcher.start()
    summary = train(remote_cfg(ep, timeout=0.5, retries=120), tmp_path, quiet=True, plots=False)
    watcher.join(timeout=10)
    assert (tmp_path / "metrics.csv").read_bytes() == reference and summary["skipped_samples"] == 0
    assert f"the server at {ep} restarted" in capfd.readouterr().err
    assert servers.stats(first)["steps"] == 60 and servers.stats(started[0])["steps"] == SAMPLES - 60


def test_server_side_stop_ends_the_run_as_sigterm(pool, tmp_path, capfd):
    ep = pool["stop"][1]
    summary = train(remote_cfg(ep), tmp_path, quiet=True, plots=False)
    assert summary["interrupted"] and summary["samples"] == 50
    assert f"stop: the robot server at {ep} stopped: safety stop after 50 steps" in capfd.readouterr().err
    assert load_checkpoint(tmp_path / "checkpoint.pt")["loop_state"]["t"] == 50


def test_killed_training_resumes_against_the_running_server(servers, reference, tmp_path):
    proc = servers.start("--latency", "2")
    ep = servers.endpoint(proc)
    out = tmp_path / "run"
    train_proc = subprocess.Popen([sys.executable, "train.py", preset_file(tmp_path, ep), "--out", str(out),
                                   "--checkpoint-every", "2", "--quiet", "--no-plots"], cwd=ROOT, env=ENV,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (out / "checkpoint.pt").is_file() and time.monotonic() < deadline and train_proc.poll() is None:
            time.sleep(0.02)
        train_proc.kill()
    finally:
        train_proc.wait(timeout=30)
    assert train_proc.returncode == -signal.SIGKILL       # killed mid-run, not finished
    assert run_train("--resume", str(out)) == 0
    assert (out / "metrics.csv").read_bytes() == reference
    st = servers.stats(proc)
    assert st["hellos"] == 2 and SAMPLES <= st["steps"] < 2 * SAMPLES
