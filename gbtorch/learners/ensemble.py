"""An ordinary single-trial network as a learner: B independent copies, run at once with torch.func.

`Ensemble(net, trials, in_dim, out_dim, home=q_home, x_home=x_home)` builds trial b's copy of `net` (an
import path "package.module:function", or a callable, returning an nn.Module that maps (N, n) -> (N, m))
under a seed of its own, stacks the copies' parameters (`torch.func.stack_module_state`) and evaluates
them with `vmap(functional_call)`, so trial b's numbers do not depend on B. The model is
g(x) = q_home + net((x - x_home) / input_scale); the last module with parameters starts at zero, so
g = q_home before learning (thesis Sec. 6.2: learning starts at the home posture).

Online learning (`learn`, Algorithm 2's per-sample step): the sample joins a bounded replay of the last
`replay` weighted samples per trial, and one `torch.optim.Adam` step is taken on the weighted action error
sum w ||q - g(x)||^2 averaged over a minibatch of `batch` samples (the newest plus uniform draws from the
replay, per-trial counter-based streams). The rate is lr / (1 + t / lr_decay) after t samples: a constant
rate leaves Adam's noise floor (planar 5 DOF, 10 trials: median D^X 11.7 mm after 1000 movements at a
constant 3e-3, 8.0 mm with lr_decay 5000, 5.0 mm after 3000). The loop's eta does not apply here: the
optimizer's own rate does. Replay memory: replay * (n + m + 1) * 4 bytes per trial in float32 (planar 5 DOF:
64 kB, 20 DOF: 184 kB at the default 2000).

Issue 29, all off by default (the constructor's behaviour is the old one, so old checkpoints resume as they were):
- `late_batch`, `late_after`: the minibatch is `batch` for a trial's first `late_after` samples (bootstrapping),
  then batch * late_after / (t + 1), down to `late_batch` (a step down at once stalls the learning: Adam's second
  moments, fitted to the large batch's gradients, take ~1000 steps to follow the noisier small ones); step t's
  draws are the first ones of the (batch,) uniforms at t. `late_every` k: once the minibatch is down to `late_batch`
  (from sample t_f = floor_at()), the steps (and the average's update) follow every k-th sample only (t - t_f a
  multiple of k; halving the steps earlier cost the bootstrap: planar 20, S50 25 instead of 20). The schedule is a
  function of the sample count, the same for every trial, so it is state by construction (`seen`) and nothing
  passes between trials.
- `average`, `average_after`: the model that acts and is evaluated (forward, `_stacked`, exports) is a moving
  average of the trained parameters p (`_raw`, what Adam trains), a <- a + (1 - d) (p - a) after every step,
  d = min(average, (1 + k) / (10 + k)) at k = t - average_after samples, a = p before (an average lags: from
  the start it cost the bootstrap, planar 20: S50 40 instead of 20). Buffers a0, a1, ...: checkpoints carry them.
- `weighted_replay`: the minibatch's draws (all but the newest sample) pick replay slot i with probability
  w_i / sum w (inverse CDF of the same uniforms) and each counts with the replay's mean weight, so the loss has
  the uniform draw's expectation with less variance where weights differ.
"""
from __future__ import annotations

import copy
import importlib
import inspect
import os
import sys

import torch
from torch import nn
from torch.func import functional_call, stack_module_state, vmap

from ..rng import TrialRNG, trial_generator
from .base import Learner


def resolve_factory(net):
    """'package.module:function' (or 'package.module.function') -> the callable; callables pass through.
    The current directory is searched too, so a file mynet.py beside the run is found as 'mynet:make_net'."""
    if callable(net):
        return net
    if not isinstance(net, str) or not net.strip():
        raise ValueError(f"a network is given as 'package.module:function' or a callable, got {net!r}")
    mod, sep, name = net.partition(":") if ":" in net else net.rpartition(".")
    if not mod or not name:
        raise ValueError(f"network {net!r}: expected 'package.module:function'")
    if os.getcwd() not in sys.path:          # a user's module next to where train.py / gbtorch-eval run
        sys.path.append(os.getcwd())
    try:
        obj = importlib.import_module(mod)
    except ImportError as e:
        raise ValueError(f"network {net!r}: cannot import module {mod!r} ({e})") from None
    for part in name.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"network {net!r}: module {mod!r} has no {name!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ValueError(f"network {net!r} is not callable")
    return obj


def import_path(fn) -> str | None:
    """'module:qualname' of an importable function or class, None for lambdas, locals and partials."""
    mod, qual = getattr(fn, "__module__", None), getattr(fn, "__qualname__", None)
    if not mod or not qual or "<" in qual or mod == "__main__":
        return None
    return f"{mod}:{qual}"


def _build(factory, in_dim: int, out_dim: int) -> nn.Module:
    takes = [p for p in inspect.signature(factory).parameters.values()
             if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    net = factory(in_dim, out_dim) if len(takes) >= 2 else factory()
    if not isinstance(net, nn.Module):
        raise ValueError(f"the network factory returned {type(net).__name__}, not an nn.Module")
    return net


class Ensemble(Learner):
    """B copies of a single-trial network, stacked along dim 0; see the module docstring."""

    ADAM_OPTIONS: dict = {}   # noqa: RUF012 (read only) torch.optim.Adam's options; MLP's manual kernel: foreach
    def __init__(self, net, trials: int, in_dim: int, out_dim: int, home=None, x_home=None,
                 input_scale: float = 0.25, lr: float = 3e-3, lr_decay: float | None = 5000.0, replay: int = 2000,
                 batch: int = 64, seed: int = 0, steps: int = 1, output_scale: float = 1.0, weight_decay: float = 0.0,
                 late_batch: int | None = None, late_after: int = 0, average: float | None = None,
                 average_after: int = 0, weighted_replay: bool = False, late_every: int = 1, dtype=torch.float32):
        super().__init__(trials, in_dim, out_dim)
        if not ((late_batch is None or late_batch >= 1) and late_after >= 0 and (average is None or 0 < average < 1)
                and average_after >= 0 and late_every >= 1):
            raise ValueError(f"Ensemble needs late_batch >= 1, late_after >= 0, 0 < average < 1, average_after >= 0 and "
                             f"late_every >= 1; got {late_batch}, {late_after}, {average}, {average_after}, {late_every}")
        if not (input_scale > 0 and lr > 0 and replay >= 1 and batch >= 1 and steps >= 1 and output_scale > 0
                and weight_decay >= 0):
            raise ValueError(f"Ensemble needs input_scale > 0, lr > 0, replay >= 1, batch >= 1, steps >= 1, "
                             f"output_scale > 0, weight_decay >= 0; got {input_scale}, {lr}, {replay}, {batch}, {steps}, "
                             f"{output_scale}, {weight_decay}")
        factory = resolve_factory(net)
        copies = []
        for b in range(self.trials):
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(torch.randint(2**62, (1,), generator=trial_generator(seed, b, "ensemble"))))
                copies.append(_build(factory, self.in_dim, self.out_dim).to(dtype))
        self._check_shape(copies[0], dtype)
        for c in copies:                      # zero the last parameterised layer: g = q_home before learning
            layers = [m for m in c.modules() if next(m.parameters(recurse=False), None) is not None]
            if not layers:
                raise ValueError("the network has no parameters to learn")
            with torch.no_grad():
                for p in layers[-1].parameters(recurse=False):
                    p.zero_()
        params, buffers = stack_module_state(copies)
        self._names = list(params)
        self._bnames = list(buffers)
        for i, k in enumerate(self._names):
            self.register_parameter(f"p{i}", nn.Parameter(params[k].detach().clone()))
        for i, k in enumerate(self._bnames):
            self.register_buffer(f"b{i}", buffers[k].detach().clone())
        object.__setattr__(self, "_skeleton", copy.deepcopy(copies[0]).to("meta"))
        home = torch.zeros(self.out_dim) if home is None else torch.as_tensor(home)
        x_home = torch.zeros(self.in_dim) if x_home is None else torch.as_tensor(x_home)
        self.register_buffer("home", home.to(dtype).reshape(self.out_dim).clone())
        self.register_buffer("x_home", x_home.to(dtype).reshape(self.in_dim).clone())
        self.input_scale, self.replay, self.batch, self.seed = float(input_scale), int(replay), int(batch), int(seed)
        self.lr, self.lr_decay = float(lr), None if lr_decay is None else float(lr_decay)
        self.steps, self.output_scale = int(steps), float(output_scale)
        B = self.trials
        self.register_buffer("rx", torch.zeros(B, self.replay, self.in_dim, dtype=dtype))
        self.register_buffer("rq", torch.zeros(B, self.replay, self.out_dim, dtype=dtype))
        self.register_buffer("rw", torch.zeros(B, self.replay, dtype=dtype))
        self.register_buffer("seen", torch.zeros((), dtype=torch.long))
        self.late_batch, self.late_after = None if late_batch is None else int(late_batch), int(late_after)
        self.average, self.average_after = None if average is None else float(average), int(average_after)
        self.weighted_replay, self.late_every = bool(weighted_replay), int(late_every)
        if self.average is not None:          # the acting model: starts equal to the trained one
            for i in range(len(self._names)):
                self.register_buffer(f"a{i}", getattr(self, f"p{i}").detach().clone())
        object.__setattr__(self, "_train_view", False)
        object.__setattr__(self, "_opt", torch.optim.Adam(list(self.parameters()), lr=float(lr),
                                                          weight_decay=float(weight_decay), **self.ADAM_OPTIONS))
        object.__setattr__(self, "_rng", TrialRNG(self.seed, B, dtype=dtype))

    def _check_shape(self, net, dtype):
        try:
            out = net(torch.zeros(3, self.in_dim, dtype=dtype))
        except Exception as e:  # the user's module cannot take (N, n) inputs
            raise ValueError(f"the network does not accept inputs of shape (N, {self.in_dim}): {e}") from None
        if tuple(out.shape) != (3, self.out_dim):
            raise ValueError(f"the network maps (3, {self.in_dim}) to {tuple(out.shape)}, expected (3, {self.out_dim})")

    def config(self) -> dict:
        cfg = super().config()
        if "net" in cfg and not isinstance(cfg["net"], str):
            path = import_path(cfg["net"])
            if path is None:
                raise ValueError("this Ensemble's network cannot be saved: give it as 'package.module:function' "
                                 "(a lambda, partial or local function has no import path)")
            cfg["net"] = path
        return cfg

    def _raw(self):
        """The trained parameters (and buffers) by the network's names."""
        return ({k: getattr(self, f"p{i}") for i, k in enumerate(self._names)},
                {k: getattr(self, f"b{i}") for i, k in enumerate(self._bnames)})

    def _stacked(self):
        """The parameters of the model that acts: the averages with `average`, else the trained ones."""
        params, buffers = self._raw()
        if self.average is None or self._train_view:
            return params, buffers
        return {k: getattr(self, f"a{i}") for i, k in enumerate(self._names)}, buffers

    def _update_average(self, t: int) -> None:
        if self.average is not None:
            k = t - self.average_after        # samples since averaging began; before: a = p
            d = 0.0 if k < 0 else min(self.average, (1.0 + k) / (10.0 + k))
            with torch.no_grad():
                torch._foreach_lerp_([getattr(self, f"a{i}") for i in range(len(self._names))],
                                     [getattr(self, f"p{i}") for i in range(len(self._names))], 1.0 - d)

    def batch_at(self, t: int) -> int:
        """The minibatch of the step after sample t (0-based): `batch` up to `late_after`, then falling as
        batch * late_after / (t + 1) (the data seen grows, so the steps' draws may shrink) down to `late_batch`."""
        if self.late_batch is None or t < self.late_after:
            return self.batch
        return max(min(self.late_batch, self.batch), min(self.batch, self.batch * self.late_after // (t + 1)))

    def floor_at(self) -> int | None:
        """The first sample whose step has the schedule's floor `late_batch` (None without a schedule)."""
        if self.late_batch is None:
            return None
        if self.late_batch >= self.batch:
            return self.late_after
        return max(self.late_after, self.batch * self.late_after // (self.late_batch + 1))

    def gradient_step(self, x, q, w, lr) -> None:
        """Learner.gradient_step on the trained parameters, then the average follows (with `average`)."""
        object.__setattr__(self, "_train_view", True)
        try:
            super().gradient_step(x, q, w, lr)
        finally:
            object.__setattr__(self, "_train_view", False)
        self._update_average(int(self.seen))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, ..., n) -> (B, ..., m): q_home + net_b((x - x_home) / input_scale) for each trial b."""
        B, lead = x.shape[0], x.shape[:-1]
        xs = (x.reshape(B, -1, self.in_dim) - self.x_home) / self.input_scale
        return (self.home + self._net(xs)).reshape(*lead, self.out_dim)

    def _net(self, xs: torch.Tensor) -> torch.Tensor:
        """output_scale * net_b(xs) for scaled inputs xs (B, N, n), with the acting parameters."""
        skeleton = self._skeleton

        def one(p, bufs, xb):
            return functional_call(skeleton, (p, bufs), (xb,))

        y = vmap(one)(*self._stacked(), xs)
        return self.output_scale * y if self.output_scale != 1.0 else y

    def learn(self, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr=None) -> None:
        """Store (x, q, w) in the replay, then `steps` Adam steps, each on a minibatch of it (the newest sample
        included)."""
        t = int(self.seen)
        slot = t % self.replay
        self.rx[:, slot], self.rq[:, slot], self.rw[:, slot] = x, q, w
        self.seen += 1
        filled = min(t + 1, self.replay)
        opt = self._opt
        if self.lr_decay is not None:         # lr / (1 + t / lr_decay): Adam's noise floor falls as data accumulate
            opt.param_groups[0]["lr"] = self.lr / (1.0 + t / self.lr_decay)
        batch = self.batch_at(t)
        floor = self.floor_at()
        if floor is not None and t >= floor and (t - floor) % self.late_every:
            return                            # at the schedule's floor: steps on every late_every-th sample only
        B, R = self.trials, self.replay
        base = (torch.arange(B, device=self.rx.device) * R).unsqueeze(1)
        object.__setattr__(self, "_train_view", True)
        try:
            for s in range(self.steps):
                u = self._rng.uniform("ensemble/replay", t * self.steps + s, (self.batch,))
                u = (u if batch == self.batch else u[:, :batch]).to(self.rx.device)   # a schedule: the first draws
                if self.weighted_replay:
                    cum = self.rw[:, :filled].cumsum(1)
                    idx = torch.searchsorted(cum, u * cum[:, -1:], right=True).clamp_max(filled - 1)
                else:
                    idx = (u * filled).long().clamp_max(filled - 1)
                idx[:, 0] = slot
                flat = (idx + base).reshape(-1)          # the same values as a gather along dim 1, one copy each
                X = self.rx.view(B * R, self.in_dim).index_select(0, flat).view(B, batch, self.in_dim)
                Q = self.rq.view(B * R, self.out_dim).index_select(0, flat).view(B, batch, self.out_dim)
                W = self.rw.view(B * R).index_select(0, flat).view(B, batch)
                if self.weighted_replay:     # drawn by weight: each draw stands for the replay's mean weight
                    W = torch.cat([W[:, :1], (cum[:, -1:] / filled).expand(-1, batch - 1)], 1)
                self._step(X, Q, W, batch)
        finally:
            object.__setattr__(self, "_train_view", False)
        self._update_average(t)

    def _step(self, X, Q, W, batch: int) -> None:
        """One Adam step on sum w ||q - g(x)||^2 / batch over the minibatch (X, Q, W), by autograd."""
        opt = self._opt
        opt.zero_grad(set_to_none=True)
        with torch.enable_grad():
            err = Q - self(X)
            ((W * (err * err).sum(-1)).sum() / batch).backward()
        opt.step()
        opt.zero_grad(set_to_none=True)

    def get_extra_state(self):
        return {"adam": self._opt.state_dict()}

    def set_extra_state(self, state) -> None:
        self._opt.load_state_dict(state["adam"])

    def _apply(self, fn, *args, **kwargs):
        """Module.to / .double move the optimizer's moments along with the parameters."""
        super()._apply(fn, *args, **kwargs)
        opt = self.__dict__.get("_opt")
        if opt is not None:
            for st in opt.state.values():
                for k, v in st.items():
                    if torch.is_tensor(v) and k != "step":
                        st[k] = fn(v)
        return self
