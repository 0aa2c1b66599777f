"""The robot server's messages (schema version 1): JSON objects, one per ZeroMQ message, UTF-8.

[choice] JSON rather than msgpack: every language has a JSON reader in its standard library (a driver
in C++, Rust, Go or MATLAB needs no extra package), the messages are small (B x m floats), and a float64
written with the shortest round-trip repr (Python's json, JavaScript, Go, Rust's serde) reads back to
the same bits, so float32 and float64 commands and readings cross the wire exactly. JSON has no NaN or
inf: a non-finite reading or limit is `null` (a whole row may be `null`), which the client reads as NaN
(a reading) or as no limit. The README ("A robot in another process") documents the fields.
"""
from __future__ import annotations

import json
import math

import torch

VERSION = 1


def encode(msg: dict) -> bytes:
    """A message as bytes; refuses NaN/inf (they must be null already)."""
    return json.dumps({"v": VERSION, **msg}, allow_nan=False, separators=(",", ":")).encode()


def decode(raw: bytes) -> dict | None:
    """bytes -> the message, or None when it is not a JSON object of this version (malformed)."""
    try:
        msg = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        return None
    return msg if isinstance(msg, dict) and msg.get("v") == VERSION else None


def rows(t: torch.Tensor) -> list:
    """A (B, k) tensor as lists of floats, non-finite values as null (exact: float32 -> float64 is exact)."""
    return [[v if math.isfinite(v) else None for v in row] for row in t.detach().double().cpu().tolist()]


def vector(t) -> list:
    """A (k,) tensor or list as floats, non-finite as null (limits, home)."""
    return [float(v) if math.isfinite(float(v)) else None for v in torch.as_tensor(t).double().tolist()]


def limits(values, fill: float) -> list:
    """A limits list from the wire (null = no limit) as floats, null -> fill (-inf or inf)."""
    return [fill if v is None else float(v) for v in values]


def jsonable(obj):
    """Plain data with every non-finite float as null (a plant section's infinite limits)."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    return None if isinstance(obj, float) and not math.isfinite(obj) else obj


def section(sec: dict) -> dict:
    """A plant section from the wire: null limits back to -inf (lower) and inf (upper), also of an inner plant."""
    out = {k: section(v) if k == "plant" and isinstance(v, dict) else v for k, v in sec.items()}
    for key, fill in (("lower", -math.inf), ("upper", math.inf)):
        if isinstance(out.get(key), list):
            out[key] = limits(out[key], fill)
    return out


def tensor(data, shape: tuple, dtype, device=None) -> torch.Tensor | None:
    """Rows from the wire -> a tensor of `shape` (null -> NaN; a null row -> a NaN row); None if the data
    is not a table of numbers of that shape (a malformed message)."""
    B, k = shape
    if not isinstance(data, list) or len(data) != B:
        return None
    out = []
    for row in data:
        if row is None:
            out.append([math.nan] * k)
            continue
        if not isinstance(row, list) or len(row) != k:
            return None
        if not all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in row):
            return None
        out.append([math.nan if v is None else float(v) for v in row])
    return torch.tensor(out, dtype=torch.float64).to(dtype=dtype, device=device)
