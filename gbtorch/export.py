"""Exported inverse models: one trial (gbtorch.inverse) written as TorchScript or ONNX, with its metadata inside
the file (TorchScript `_extra_files["gbtorch.json"]`, ONNX `metadata_props["gbtorch"]`) and as FILE.json beside
it, checked against the model after writing; and read back (`read_export`) for `gbtorch eval --model`.

Both formats carry a dynamic batch axis: goals (N, n) -> actions (N, m) for any N >= 1. TorchScript is
torch.jit.trace of the plain module (a TorchScript file loads with torch alone, without gbtorch); ONNX goes
through torch.onnx.export and needs the optional extra [export] (onnx for the metadata and onnx.checker,
onnxruntime to check the file and to run it). A learner whose forward cannot be captured (a Python value
taken from a tensor, an op without an ONNX translation) is a user error naming the op or the line.
"""
from __future__ import annotations

import io
import json
import re
import warnings
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import torch
from torch import nn

from .errors import ConfigError
from .inverse import FORMAT
from .spec.plants import build_plant

FORMATS = ("torchscript", "onnx")
EXTRA = 'pip install -e ".[export]"'
KEY = "gbtorch"                      # ONNX metadata_props key; TorchScript extra file KEY + ".json"
TOLERANCE = 1e-5                     # relative (max |a - b| / max |b|) of the written file's check


def need_extra(*modules: str):
    """Import the [export] extra's modules, or a one-line ConfigError naming the pip command."""
    import importlib

    try:
        return [importlib.import_module(m) for m in modules]
    except ImportError as e:
        raise ConfigError(f"ONNX export and evaluation need the optional extra [export] ({e.name or e} is not "
                          f"installed): {EXTRA}") from None


def check_format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r} is unknown; use one of {', '.join(FORMATS)}")
    return fmt


def check_goals(model: nn.Module, n: int = 257, seed: int = 0) -> torch.Tensor:
    """The training goals and n goals uniform in three times their box (so mostly outside it), for checks."""
    goals = torch.as_tensor(model.metadata["goals"], dtype=model.lower.dtype)
    lo, hi = goals.min(0).values, goals.max(0).values
    span = torch.where(hi > lo, hi - lo, torch.full_like(hi, 0.1))
    u = torch.rand(n, goals.shape[1], generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return torch.cat((goals, (lo - span + 3 * span * u).to(goals.dtype)))


def relative_error(out: torch.Tensor, ref: torch.Tensor) -> float:
    """max |out - ref| / max |ref| (inf where out is not finite but ref is)."""
    out, ref = torch.as_tensor(out).double(), torch.as_tensor(ref).double()
    return float((out - ref).abs().max() / ref.abs().max().clamp_min(1e-30))


def _what(model) -> str:
    return model.metadata.get("learner", "?").rsplit(".", 1)[-1]


def _op_of(e: BaseException) -> str:
    msg = str(e)
    op = re.search(r"operator '?([\w:.]+)'?", msg) or re.search(r"(aten::\w+|aten\.\w+(?:\.\w+)?)", msg)
    first = msg.strip().splitlines()[0][:200] if msg.strip() else type(e).__name__
    return f"op {op.group(1)}" if op else first


def _untraceable(model, fmt: str, why: str) -> ConfigError:
    fmt = {"torchscript": "TorchScript", "onnx": "ONNX"}.get(fmt, fmt)
    return ConfigError(f"the {_what(model)} learner cannot be exported to {fmt}: {why}; its forward must be plain "
                       "tensor ops (no Python values taken from tensors, no ops without a translation)")


def trace(model: nn.Module, goals: torch.Tensor):
    """torch.jit.trace of the model, with the TracerWarnings it raised (they name what was frozen)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            ts = torch.jit.trace(model, (goals,), check_trace=False)
        except Exception as e:  # noqa: BLE001 - whatever the learner's forward does that tracing cannot follow
            raise _untraceable(model, "TorchScript", _op_of(e)) from None
    return ts, [w for w in caught if issubclass(w.category, torch.jit.TracerWarning)]


def _frozen(model, fmt: str, err: float, tracer: list) -> ConfigError | None:
    """The error for a written file that does not compute the model (a trace froze a Python value), or None."""
    if err <= TOLERANCE:
        return None
    w = tracer[0] if tracer else None
    where = f"{str(w.message).splitlines()[0][:160]} (at {Path(w.filename).name}:{w.lineno})" if w else "no trace warning"
    return _untraceable(model, fmt, f"the traced file differs from the learner by {err:.1e} relative: {where}")


def write_torchscript(model: nn.Module, out: Path, goals: torch.Tensor, meta: dict) -> list:
    ts, tracer = trace(model, goals[: max(2, goals.shape[0] // 2)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)        # torch.jit is deprecated in torch 2.13, still there
        torch.jit.save(ts, str(out), _extra_files={KEY + ".json": json.dumps(meta)})
    return tracer


def write_onnx(model: nn.Module, out: Path, goals: torch.Tensor, meta: dict, opset: int = 17) -> list:
    """torch.onnx.export (the TorchScript-based exporter: see README "Using the learned model" for the measured
    choice), a dynamic batch axis N, metadata_props["gbtorch"], then onnx.checker."""
    onnx, _ = need_extra("onnx", "onnxruntime")
    example = goals[: max(2, goals.shape[0] // 2)]
    with warnings.catch_warnings(record=True) as caught, redirect_stdout(io.StringIO()), redirect_stderr(io.StringIO()):
        warnings.simplefilter("always")
        try:
            torch.onnx.export(model, (example,), str(out), input_names=["goals"], output_names=["actions"],
                              dynamic_axes={"goals": {0: "N"}, "actions": {0: "N"}}, opset_version=opset,
                              dynamo=False)
        except Exception as e:  # noqa: BLE001 - an op without an ONNX translation, or an untraceable forward
            raise _untraceable(model, "ONNX", _op_of(e)) from None
    proto = onnx.load(str(out))
    entry = proto.metadata_props.add()
    entry.key, entry.value = KEY, json.dumps(meta)
    proto.producer_name = "gbtorch"
    onnx.checker.check_model(proto, full_check=True)
    onnx.save(proto, str(out))
    return [w for w in caught if issubclass(w.category, torch.jit.TracerWarning)]


def export(model: nn.Module, fmt: str, out) -> dict:
    """Write `model` (gbtorch.inverse.InverseModel) as `fmt` to `out` and its metadata to out + ".json"; read the
    file back and compare it with the model on the training goals and 257 goals mostly outside their box (all at
    once, the first alone and the second half: a trace that froze a Python value differs on some of them).
    Returns {"file", "json", "format", "bytes", "check": relative error}."""
    check_format(fmt)
    out = Path(out)
    if out.parent and not out.parent.exists():
        raise ConfigError(f"--out {out}: directory {out.parent} does not exist")
    goals, meta = check_goals(model), {**model.metadata, "file_format": fmt}
    model = model.eval()
    with torch.no_grad():
        tracer = (write_torchscript if fmt == "torchscript" else write_onnx)(model, out, goals, meta)
        run, _ = read_export(out)
        err = max(relative_error(run(g), model(g)) for g in (goals, goals[:1], goals[goals.shape[0] // 2:]))
    bad = _frozen(model, fmt, err, tracer)
    if bad is not None:
        out.unlink(missing_ok=True)
        raise bad
    side = out.with_name(out.name + ".json")
    side.write_text(json.dumps(meta, indent=1) + "\n")
    return {"file": str(out), "json": str(side), "format": fmt, "bytes": out.stat().st_size, "check": err}


def _not_export(path: Path, why: str) -> ConfigError:
    return ConfigError(f"{path} is not a gbtorch export ({why}); write one with: gbtorch export RUN --out FILE")


def read_export(path):
    """An exported file -> (run(goals (N, n) tensor) -> actions (N, m) tensor, metadata); a file that is not a
    gbtorch export is a ConfigError."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"model file not found: {p}")
    with p.open("rb") as f:
        head = f.read(4)
    if head[:2] == b"PK":                                       # a zip: TorchScript (or a checkpoint, or other)
        extra = {KEY + ".json": ""}
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                ts = torch.jit.load(str(p), map_location="cpu", _extra_files=extra)
        except Exception:  # noqa: BLE001 - any zip torch.jit cannot load is not an export
            raise _not_export(p, "a zip file but not TorchScript; a checkpoint is evaluated with gbtorch eval CKPT") from None
        meta = _metadata(p, extra[KEY + ".json"], "TorchScript")
        return (lambda g: ts(g)), meta
    ort, = need_extra("onnxruntime")
    try:
        sess = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"])
    except Exception:  # noqa: BLE001 - not a model onnxruntime can read
        raise _not_export(p, "neither TorchScript nor ONNX") from None
    meta = _metadata(p, sess.get_modelmeta().custom_metadata_map.get(KEY, ""), "ONNX")
    name = sess.get_inputs()[0].name

    def run(g):
        return torch.from_numpy(sess.run(None, {name: g.detach().cpu().numpy()})[0])

    return run, meta


def _metadata(p: Path, text, kind: str) -> dict:
    try:
        meta = json.loads(text.decode() if isinstance(text, bytes) else text) if text else None
    except ValueError:
        meta = None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise _not_export(p, f"a {kind} file without gbtorch metadata")
    return meta


class ExportedLearner(nn.Module):
    """An exported file as a one-trial learner for gbtorch.evaluate: goals (1, K, n) -> actions (1, K, m) in the
    plant's action units (normalised actions converted back from joint units)."""

    trials = 1

    def __init__(self, run, meta: dict, plant):
        super().__init__()
        self.run, self.meta, self.plant = run, meta, plant
        self.in_dim, self.out_dim = plant.outcome_dim, plant.action_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        dtype = getattr(torch, self.meta["inputs"]["dtype"])
        q = self.run(x.reshape(-1, self.in_dim).to(dtype)).to(x.dtype)
        if self.meta.get("actions") == "normalized":
            q = self.plant.unwrapped.from_joint(q)
        return q.reshape(*x.shape[:-1], self.out_dim)


def plant_of(meta: dict):
    """The plant an export's metadata names (its resolved [plant] section, the URDF text embedded)."""
    return build_plant(meta["plant_section"], getattr(torch, meta["inputs"]["dtype"]), warn=False)
