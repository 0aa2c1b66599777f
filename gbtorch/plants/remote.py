"""RemotePlant: a robot in another process or on another machine, over ZeroMQ (optional extra [remote]: pyzmq).

step(q_cmd) sends the command to a robot server (`gbtorch serve`, or a driver speaking gbtorch.plants.wire)
and returns the executed q and the outcome x the server reports; the learner learns that q. forward(q) is
the served robot's kinematic model, built here from the section the server's hello carries.
[choice] Evaluation (D^X) runs on that local model, not over the wire: D^X needs B x K reaches per
evaluation, which on a real robot would be K physical movements per trial, and with the same model a remote
run's metrics are bit-identical to the in-process run's. A driver must therefore send a model (e.g. a urdf
section with urdf_text).

Faults: a lost reply is sent again with the same sequence number on a fresh socket (ZeroMQ's "lazy pirate":
a REQ socket that lost its reply is stuck), the server answers a repeated number from its cache, so a command
is never executed twice; after `retries` resends step() raises PlantStopped (the run stops as on SIGTERM).
A malformed reply, NaN readings and refused trials come back as NaN, which the loop skips and counts. A new
session id means the server restarted: hello again (same robot, else stop) and go on from what it reports.
Session, sequence number and the fault counts are this plant's state (state_dict's extra state).
"""
from __future__ import annotations

import math
import sys
import uuid

import torch

from . import wire
from .base import Plant, PlantStopped

DEFAULTS = {"timeout": 1.0, "retries": 3}
COUNTS = ("retries", "restarts", "malformed", "refused", "nan", "limited")


class RemoteError(ValueError):
    """A remote plant that cannot start: no server, a server for another robot, a bad address or setting."""


def log(msg: str) -> None:
    print(f"remote plant: {msg}", file=sys.stderr, flush=True)


class Link:
    """A REQ socket to one address with the lazy-pirate retry: on a timeout the socket is closed (linger 0) and a
    new one sends the same bytes again; `lost` counts the tries that got no reply."""

    def __init__(self, address: str, timeout: float):
        try:
            import zmq
        except ImportError:
            raise RemoteError("a remote plant needs pyzmq: pip install -e '.[remote]' (make installs it)") from None
        self.zmq, self.ctx, self.address = zmq, zmq.Context.instance(), address
        self.timeout_ms, self.sock, self.lost = max(1, int(timeout * 1000)), None, 0

    def _open(self):
        sock = self.ctx.socket(self.zmq.REQ)
        sock.setsockopt(self.zmq.LINGER, 0)
        try:
            sock.connect(self.address)
        except self.zmq.ZMQError as e:
            sock.close(0)
            raise RemoteError(f"plant.address {self.address!r} is not a ZeroMQ address such as "
                              f"tcp://127.0.0.1:5555 ({e})") from None
        self.sock = sock

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close(0)
            self.sock = None

    def request(self, data: bytes, tries: int) -> bytes | None:
        """Send and wait up to the timeout, `tries` times; the reply's bytes, or None if none came."""
        for _ in range(tries):
            if self.sock is None:
                self._open()
            self.sock.send(data)
            if self.sock.poll(self.timeout_ms, self.zmq.POLLIN):
                return self.sock.recv()
            self.close()
            self.lost += 1
        return None


def hello(link: Link, client: str, dtype, tries: int = 1) -> dict | None:
    """The hello exchange: the server's reply (dims, joints, limits, home, rate, model, session) or None."""
    raw = link.request(wire.encode({"op": "hello", "client": client, "dtype": str(dtype).replace("torch.", "")}), tries)
    return None if raw is None else wire.decode(raw)


def connect(sec: dict, dtype, build_model, misfit) -> RemotePlant:
    """A [plant] type = "remote" section -> RemotePlant: hello (one try of `timeout`), the served model built by
    `build_model(section, dtype)`, and the server's answer checked against the section (model, home, joints,
    coords where given; `misfit(a, b)` compares two plant sections)."""
    address = sec.get("address")
    if not address:
        raise RemoteError("plant.address is required for a remote plant, e.g. address = \"tcp://127.0.0.1:5555\"")
    timeout, retries, max_step = float(sec.get("timeout", 1.0)), int(sec.get("retries", 3)), sec.get("max_step")
    if not (math.isfinite(timeout) and timeout > 0) or retries < 0:
        raise RemoteError(f"plant.timeout must be > 0 seconds and plant.retries >= 0, got {timeout} and {retries}")
    if max_step is not None and not max_step > 0:
        raise RemoteError(f"plant.max_step must be > 0 (largest joint change per sample, URDF units), got {max_step}")
    link, client = Link(address, timeout), uuid.uuid4().hex
    rep = hello(link, client, dtype)
    if rep is None:
        link.close()
        raise RemoteError(f"no robot server answers at {address} (waited {timeout:g} s); start one with: "
                          f"gbtorch serve PRESET --bind {address}")
    model_sec = rep.get("model") if rep.get("ok") is True else None
    model_sec = wire.section(model_sec) if isinstance(model_sec, dict) else None
    if model_sec is None:
        raise RemoteError(f"the robot server at {address} sent no usable hello (a kinematic model in hello.model "
                          f"is required): {str(rep.get('error', rep))[:200]}")
    if isinstance(sec.get("model"), dict) and misfit(model_sec, sec["model"]):
        raise RemoteError(f"the robot server at {address} serves another robot than plant.model: "
                          f"{misfit(model_sec, sec['model'])}")
    model = build_model(model_sec, dtype)
    check_hello(sec, rep, model, address)
    return RemotePlant(link, client, rep, model, address, timeout, retries, max_step, misfit)


def check_hello(sec: dict, rep: dict, model, address: str) -> None:
    """The server's dims, joints, limits and home against its own model and the preset's keys where given."""
    where = f"the robot server at {address}"
    if (rep.get("action_dim"), rep.get("outcome_dim")) != (model.action_dim, model.outcome_dim):
        raise RemoteError(f"{where} says {rep.get('action_dim')} actions and {rep.get('outcome_dim')} coordinates, "
                          f"its model has {model.action_dim} and {model.outcome_dim}")
    for key, mine in (("home", model.home), ("lower", model.lower), ("upper", model.upper)):
        fill = -math.inf if key == "lower" else math.inf
        theirs = torch.tensor(wire.limits(rep.get(key) or [], fill), dtype=torch.float64)
        if theirs.shape != mine.shape or not torch.allclose(theirs, mine.double(), atol=1e-6, equal_nan=True):
            raise RemoteError(f"{where} reports {key} {rep.get(key)}, its model {mine.tolist()}")
    model_sec = rep["model"]
    for key in ("home", "joints", "coords"):
        if key not in sec:
            continue
        theirs = rep.get("joints") if key == "joints" else model_sec.get(key)
        same = theirs == sec[key] if key != "home" else (
            isinstance(theirs, list) and len(theirs) == len(sec[key])
            and all(abs(a - b) <= 1e-6 for a, b in zip(theirs, sec[key])))
        if not same:
            raise RemoteError(f"{where} has {key} {theirs}, the preset's plant.{key} is {sec[key]}")


class RemotePlant(Plant):
    """A plant served by a robot server; `model` is its kinematic model (forward, execute), `link` the socket."""

    def __init__(self, link: Link, client: str, rep: dict, model: Plant, address: str, timeout: float = 1.0,
                 retries: int = 3, max_step: float | None = None, misfit=None):
        super().__init__(model.action_dim, model.outcome_dim, model.home, model.lower, model.upper, model.home.dtype)
        self.model, self.link, self.client, self.address, self.misfit = model, link, client, address, misfit
        self.timeout, self.retries, self.max_step = float(timeout), int(retries), max_step
        self.homogeneous = model.homogeneous
        self.model_section, self.joint_names, self.rate = wire.section(rep["model"]), rep.get("joints"), rep.get("rate", 0)
        self.session, self.seq = rep.get("session"), 0
        self.counts = dict.fromkeys(COUNTS, 0)
        self._posture = self._rows_or_none(rep.get("posture"))

    # -- the kinematic model: evaluation, clamping, plots -------------------------------------------------
    def forward(self, q: torch.Tensor) -> torch.Tensor:
        return self.model(q)

    def execute(self, q_cmd: torch.Tensor) -> torch.Tensor:
        return self.model.execute(q_cmd)

    def describe(self) -> dict:
        return {"type": "RemotePlant", "address": self.address, "timeout": self.timeout, "retries": self.retries,
                "max_step": self.max_step, "coords": self.model_section.get("coords"), "model": self.model_section}

    # -- one sample over the wire ---------------------------------------------------------------------------
    def step(self, q_cmd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        shape, m = q_cmd.shape, self.action_dim
        cmd = self._limited(q_cmd.reshape(-1, m))
        q, x = self._exchange(cmd)
        ok = torch.isfinite(q).all(-1, keepdim=True)
        self._posture = q if self._posture is None or self._posture.shape != q.shape else torch.where(ok, q, self._posture)
        return q.reshape(shape), x.reshape(*shape[:-1], self.outcome_dim)

    def _limited(self, cmd: torch.Tensor) -> torch.Tensor:
        """Client-side safety: no joint moves more than max_step (URDF units) from the last reported posture."""
        if self.max_step is None:
            return cmd
        prev = self._posture if self._posture is not None and self._posture.shape == cmd.shape else \
            self.home.expand_as(cmd)
        to_j, from_j = (getattr(self.model, "to_joint", None), getattr(self.model, "from_joint", None))
        j, jp = (to_j(cmd), to_j(prev)) if to_j else (cmd, prev)
        s = float(self.max_step)
        over = (j - jp).abs() > s
        if not bool(over.any()):
            return cmd
        lim = torch.clamp(j, jp - s, jp + s)
        self.counts["limited"] += int(over.any(-1).sum())
        return torch.where(over, from_j(lim) if from_j else lim, cmd)

    def _skip(self, B: int, why: str):
        self.counts[why] += B
        nan = torch.full((B, 1), math.nan, dtype=self.home.dtype, device=self.home.device)
        return nan.expand(B, self.action_dim), nan.expand(B, self.outcome_dim)

    def _exchange(self, cmd: torch.Tensor):
        B = cmd.shape[0]
        self.seq += 1
        data = wire.encode({"op": "step", "client": self.client, "seq": self.seq, "q": wire.rows(cmd)})
        for _ in range(3):                                  # a restarted server asks for hello first
            lost = self.link.lost
            raw = self.link.request(data, self.retries + 1)
            self.counts["retries"] += self.link.lost - lost - (raw is None)
            if raw is None:
                raise PlantStopped(f"the robot server at {self.address} did not answer {self.retries + 1} tries of "
                                   f"{self.timeout:g} s; the run stops as on SIGTERM (resume with --resume when it is back)")
            rep = wire.decode(raw)
            if rep is None:
                return self._skip(B, "malformed")
            if rep.get("session") != self.session and rep.get("session") is not None:
                self._restarted(rep["session"])
            if rep.get("ok") is True:
                return self._readings(rep, B)
            code = rep.get("code")
            if code == "stop":
                raise PlantStopped(f"the robot server at {self.address} stopped: {rep.get('error', 'no reason given')}")
            if code == "refused":
                return self._skip(B, "refused")
            if code != "hello":
                return self._skip(B, "malformed")
            self._hello_again()
        raise PlantStopped(f"the robot server at {self.address} keeps asking for hello")

    def _readings(self, rep: dict, B: int):
        if rep.get("seq") != self.seq:
            return self._skip(B, "malformed")
        dt, dev = self.home.dtype, self.home.device
        q = wire.tensor(rep.get("q"), (B, self.action_dim), dt, dev)
        x = wire.tensor(rep.get("x"), (B, self.outcome_dim), dt, dev)
        refused = rep.get("refused") or []
        if q is None or x is None or not all(isinstance(i, int) and 0 <= i < B for i in refused):
            return self._skip(B, "malformed")
        bad = set((~(torch.isfinite(q).all(-1) & torch.isfinite(x).all(-1))).nonzero().flatten().tolist())
        self.counts["refused"] += len(set(refused))
        self.counts["nan"] += len(bad - set(refused))
        return q, x

    def _restarted(self, session: str) -> None:
        self.counts["restarts"] += 1
        log(f"the server at {self.address} restarted (session {str(self.session)[:8]} -> {session[:8]}); going on "
            "from the posture it reports")
        self.session = session

    def _hello_again(self) -> None:
        """After a restart: hello again; the same robot (else stop), and go on from the posture it reports."""
        rep = hello(self.link, self.client, self.home.dtype, self.retries + 1)
        if rep is None or rep.get("ok") is not True or not isinstance(rep.get("model"), dict):
            raise PlantStopped(f"the robot server at {self.address} asked for hello again and then did not answer it")
        model = wire.section(rep["model"])
        why = self.misfit(model, self.model_section) if self.misfit else \
            ("" if model == self.model_section else "its model differs")
        if why:
            raise PlantStopped(f"the robot server at {self.address} restarted serving another robot: {why}")
        if rep.get("session") != self.session:
            self._restarted(rep["session"])
        posture = self._rows_or_none(rep.get("posture"))
        if posture is not None:
            self._posture = posture

    def _rows_or_none(self, data):
        if data is None:
            return None
        return wire.tensor(data, (len(data), self.action_dim), self.home.dtype) if isinstance(data, list) else None

    # -- state: session, sequence number, fault counts -----------------------------------------------------
    def get_extra_state(self) -> dict:
        return {"session": self.session, "seq": self.seq, "counts": dict(self.counts)}

    def set_extra_state(self, state: dict) -> None:
        self.seq = int(state.get("seq", 0))
        self.counts.update({k: int(v) for k, v in state.get("counts", {}).items() if k in self.counts})
        if state.get("session") not in (None, self.session):
            log(f"the server at {self.address} is not the session this run last talked to (session "
                f"{str(state['session'])[:8]} -> {str(self.session)[:8]}): it restarted; going on from the posture it reports")

    def close(self) -> None:
        self.link.close()
