"""`gbtorch serve PRESET --bind tcp://*:PORT`: a robot server. Serves the plant of any gbtorch preset (planar, URDF,
BHA, MuJoCo, ...) to RemotePlant clients over ZeroMQ, speaking gbtorch.plants.wire (schema in the README, "A robot
in another process"); it is the test double and the template for a real driver.

    gbtorch serve robots/planar5.toml --bind tcp://127.0.0.1:5555
    python train.py robots/remote.toml --address tcp://127.0.0.1:5555

One ROUTER socket, one request at a time. Each client (its hello's id) gets its own sequence numbers; a
repeated number is answered from the cache, so a command is never executed twice; a lower one is stale and
never executed. Each client may send any number B of trials per step (one row each). Fault injection for
tests: --latency/--jitter MS before every reply, --drop P (executed, cached, no reply), --nan P (a trial's
reading is null), --refuse P (a trial refused), --garble P (a reply that is not JSON), --die-after N (exit
with status 3 at the step after N executed), --stop-after N (a safety stop after N). On exit (SIGTERM,
Ctrl-C, --die-after) it prints its counts as one JSON line `stats: {...}` on stderr.
"""
from __future__ import annotations

import argparse
import json
import random
import signal
import sys
import time
import uuid
from collections import OrderedDict

import torch

from . import __version__
from . import config as C
from .errors import ConfigError, guarded
from .plants import wire
from .spec.plants import build_plant, portable, section_of, summary

MAX_CLIENTS = 64          # sessions kept (oldest forgotten first); a forgotten client is asked for hello again
STATS = ("steps", "repeats", "stale", "dropped", "nan", "refused", "garbled", "hellos", "malformed")


class Die(Exception):
    """--die-after: leave mid-run, as a crashing driver would."""


def parse_args(argv, prog=None):
    ap = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("preset", help="preset .toml whose [plant] is served")
    ap.add_argument("--bind", default="tcp://127.0.0.1:5555", help="ZeroMQ endpoint, e.g. tcp://*:5555 (port * = any)")
    ap.add_argument("--rate", type=float, default=0.0, help="steps per second at most (0: as fast as asked)")
    ap.add_argument("--latency", type=float, default=0.0, metavar="MS", help="delay before every reply")
    ap.add_argument("--jitter", type=float, default=0.0, metavar="MS", help="uniform +- jitter on the latency")
    for flag, what in (("drop", "execute but send no reply"), ("nan", "a trial's reading is NaN (null)"),
                       ("refuse", "refuse a trial's command"), ("garble", "a reply that is not JSON")):
        ap.add_argument(f"--{flag}", type=float, default=0.0, metavar="P", help=f"probability to {what}")
    ap.add_argument("--die-after", type=int, metavar="N", help="exit (status 3) at the step after N executed")
    ap.add_argument("--stop-after", type=int, metavar="N", help="safety stop: refuse every step after N executed")
    ap.add_argument("--fault-seed", type=int, default=0, help="seed of the fault draws")
    ap.add_argument("--quiet", action="store_true", help="no line per client")
    args = ap.parse_args(argv)
    for name in ("drop", "nan", "refuse", "garble"):
        if not 0 <= getattr(args, name) <= 1:
            raise ConfigError(f"--{name} must be a probability in [0, 1], got {getattr(args, name)}")
    for name in ("latency", "jitter", "rate"):
        if not 0 <= getattr(args, name) < float("inf"):
            raise ConfigError(f"--{name} must be a finite number >= 0, got {getattr(args, name)}")
    for name in ("die_after", "stop_after"):
        if getattr(args, name) is not None and getattr(args, name) < 0:
            raise ConfigError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    return args


class Server:
    """The served plant (one per dtype a client asks for), the clients' sequence numbers and cached replies,
    the fault draws and the counts."""

    def __init__(self, cfg: dict, args):
        self.cfg, self.args, self.session = cfg, args, uuid.uuid4().hex
        self.plants: dict = {}
        self.clients: OrderedDict = OrderedDict()
        self.stats = dict.fromkeys(STATS, 0)
        self.rng = random.Random(args.fault_seed)
        self.plant("float32")                               # a preset that does not build fails at start

    def plant(self, dtype: str):
        if dtype not in self.plants:
            self.plants[dtype] = build_plant(self.cfg.get("plant", {}), C.dtype_of(dtype), goals=self.cfg.get("goals", {}),
                                             warn=not self.plants)
        return self.plants[dtype]

    def error(self, code: str, why: str) -> dict:
        return {"ok": False, "session": self.session, "code": code, "error": why}

    def handle(self, raw: bytes) -> bytes | None:
        """One request -> the reply's bytes, or None for no reply (--drop)."""
        msg = wire.decode(raw)
        if msg is None:
            self.stats["malformed"] += 1
            return wire.encode(self.error("malformed", f"not a JSON object with v = {wire.VERSION}"))
        op = msg.get("op")
        if op == "hello":
            return wire.encode(self.hello(msg))
        if op == "stats":
            return wire.encode({"ok": True, "session": self.session, **self.stats})
        if op != "step":
            return wire.encode(self.error("malformed", f"unknown op {op!r}; ops: hello, step, stats"))
        reply = self.step(msg)
        if isinstance(reply, dict):
            reply = wire.encode(reply)
        if self.args.drop and self.rng.random() < self.args.drop:
            self.stats["dropped"] += 1
            return None
        if self.args.garble and self.rng.random() < self.args.garble:
            self.stats["garbled"] += 1
            return b"\x00 garbled"
        return reply

    def hello(self, msg: dict) -> dict:
        client, dtype = msg.get("client"), msg.get("dtype", "float32")
        if not isinstance(client, str) or dtype not in ("float32", "float64"):
            return self.error("malformed", "hello needs a client id (string) and dtype float32 or float64")
        plant = self.plant(dtype)
        known = self.clients.get(client)
        self.clients[client] = known or {"dtype": dtype, "seq": None, "reply": None, "posture": None}
        self.clients.move_to_end(client)
        while len(self.clients) > MAX_CLIENTS:
            self.clients.popitem(last=False)
        self.stats["hellos"] += 1
        if not self.args.quiet:
            print(f"hello from client {client[:8]} ({dtype})", file=sys.stderr, flush=True)
        joints = getattr(plant, "joints", None) or [f"q{i}" for i in range(plant.action_dim)]
        return {"ok": True, "session": self.session, "server": f"gbtorch {__version__}",
                "action_dim": plant.action_dim, "outcome_dim": plant.outcome_dim, "joints": list(joints),
                "lower": wire.vector(plant.lower), "upper": wire.vector(plant.upper), "home": wire.vector(plant.home),
                "rate": self.args.rate, "posture": self.clients[client]["posture"],
                "model": wire.jsonable(portable(section_of(plant)))}

    def step(self, msg: dict):
        c, seq = self.clients.get(msg.get("client")), msg.get("seq")
        if c is None:
            return self.error("hello", "unknown client (this server restarted or forgot it): send hello first")
        if not isinstance(seq, int) or isinstance(seq, bool):
            return self.error("malformed", "step needs an integer seq")
        if c["seq"] is not None and seq == c["seq"]:
            self.stats["repeats"] += 1
            return c["reply"]                               # never executed twice
        if c["seq"] is not None and seq < c["seq"]:
            self.stats["stale"] += 1
            return self.error("stale", f"seq {seq} is older than the last executed {c['seq']}")
        n = self.stats["steps"]
        if self.args.die_after is not None and n >= self.args.die_after:
            raise Die
        if self.args.stop_after is not None and n >= self.args.stop_after:
            return self.error("stop", f"safety stop after {n} steps (--stop-after)")
        plant = self.plant(c["dtype"])
        data = msg.get("q")
        q = wire.tensor(data, (len(data), plant.action_dim), plant.home.dtype) if isinstance(data, list) else None
        if q is None or q.shape[0] == 0:
            self.stats["malformed"] += 1
            return self.error("malformed", f"q must be a list of B >= 1 rows of {plant.action_dim} numbers")
        refused = [] if bool(torch.isfinite(q).all()) else (~torch.isfinite(q).all(-1)).nonzero().flatten().tolist()
        with torch.no_grad():
            qe, x = plant.step(q)
        qr, xr = wire.rows(qe), wire.rows(x)
        for b in range(q.shape[0]):
            if b not in refused and self.args.refuse and self.rng.random() < self.args.refuse:
                refused.append(b)
                self.stats["refused"] += 1
            if b in refused:
                qr[b] = xr[b] = None
            elif self.args.nan and self.rng.random() < self.args.nan:
                xr[b] = None
                self.stats["nan"] += 1
        self.stats["steps"] += 1
        reply = wire.encode({"ok": True, "session": self.session, "seq": seq, "q": qr, "x": xr, "refused": refused})
        c.update(seq=seq, reply=reply, posture=[r if r is not None else p for r, p in
                                                zip(qr, c["posture"] or qr)])
        return reply

    def pause(self) -> None:
        """--latency +- --jitter before a reply; --rate paces the steps."""
        a = self.args
        delay = max(0.0, a.latency + (self.rng.uniform(-a.jitter, a.jitter) if a.jitter else 0.0)) / 1000
        if a.rate:
            now = time.monotonic()
            self._next = max(getattr(self, "_next", now), now)
            delay = max(delay, self._next - now)
            self._next += 1 / a.rate
        if delay:
            time.sleep(delay)


def serve(cfg: dict, args) -> int:
    """Bind, announce `serving ... on ENDPOINT (session S)` on stdout, answer until SIGTERM / Ctrl-C / --die-after."""
    try:
        import zmq
    except ImportError:
        raise ConfigError("gbtorch serve needs pyzmq: pip install -e '.[remote]' (make installs it)") from None
    server = Server(cfg, args)
    sock = zmq.Context.instance().socket(zmq.ROUTER)
    sock.setsockopt(zmq.LINGER, 0)
    try:
        sock.bind(args.bind)
    except zmq.ZMQError as e:
        sock.close(0)
        raise ConfigError(f"cannot bind {args.bind} ({zmq.strerror(e.errno)}); give another --bind tcp://HOST:PORT") from None
    stop = []
    old = {s: signal.signal(s, lambda *_: stop.append(1)) for s in (signal.SIGINT, signal.SIGTERM)}
    print(f"serving {summary(section_of(server.plant('float32')))} on {sock.getsockopt_string(zmq.LAST_ENDPOINT)} "
          f"(session {server.session})", flush=True)
    status = 0
    try:
        while not stop:
            if not sock.poll(100, zmq.POLLIN):
                continue
            frames = sock.recv_multipart()
            try:
                reply = server.handle(frames[-1])
            except Die:
                status = 3
                break
            if reply is not None:
                server.pause()
                sock.send_multipart([*frames[:-1], reply])
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sock.close(0)
        print(f"stats: {json.dumps({'session': server.session, **server.stats})}", file=sys.stderr, flush=True)
    return status


def command(argv=None, prog=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv, prog)
    cfg = C.load_preset(args.preset)
    if cfg.get("plant", {}).get("type") == "remote":
        raise ConfigError(f"{args.preset}: its plant is itself remote; serve the preset of the robot (e.g. planar5.toml)")
    torch.set_num_threads(1)
    return serve(cfg, args)


def main(argv=None, prog: str | None = None) -> int:
    """`gbtorch serve ...`: exit 0 on SIGTERM / Ctrl-C, 3 after --die-after, 2 with `error: ...` for a user error."""
    return guarded(lambda a: command(a, prog), argv)
