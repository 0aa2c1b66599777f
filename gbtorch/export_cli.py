"""`gbtorch export` (also python -m gbtorch export): one trial of a run as a file that runs without gbtorch.

    gbtorch export runs/latest --out model.onnx                          # the best trial, ONNX (format from .onnx)
    gbtorch export runs/latest/checkpoint.pt --trial median --format torchscript --out model.pt
    gbtorch export runs/bha --trial 2 --clamp --out bha.onnx             # clamp the actions to the joint limits

Writes FILE (metadata inside: ONNX metadata_props["gbtorch"], TorchScript extra file gbtorch.json) and FILE.json
beside it, reads FILE back and checks it against the model (gbtorch.export); `gbtorch eval --model FILE` then
measures the copy on the plant its metadata names. ONNX needs the extra [export]: pip install -e ".[export]".
"""
from __future__ import annotations

import argparse
import json
import sys

from .errors import ConfigError, guarded

SUFFIXES = {".onnx": "onnx", ".pt": "torchscript", ".ts": "torchscript", ".torchscript": "torchscript"}


def parse_args(argv=None, prog: str = "gbtorch export"):
    ap = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", help="checkpoint.pt (or the run directory holding it)")
    ap.add_argument("--trial", default="best", help="best (default), median (by D^X over the training goals) or an index")
    ap.add_argument("--format", help="torchscript or onnx (default: from --out's suffix, .onnx or .pt)")
    ap.add_argument("--out", help="the file to write (default: model.onnx / model.pt beside the checkpoint)")
    ap.add_argument("--clamp", action="store_true", help="clamp the actions to the joint limits")
    ap.add_argument("--json", action="store_true", help="print what was written as JSON")
    return ap.parse_args(sys.argv[1:] if argv is None else argv)


def command(argv=None, prog: str = "gbtorch export") -> int:
    from pathlib import Path

    from . import export as E
    from .checkpoint import load_checkpoint, restore
    from .inverse import choice, from_restored

    args = parse_args(argv, prog)
    fmt = args.format or (SUFFIXES.get(Path(args.out).suffix.lower()) if args.out else "onnx")
    if fmt is None:
        raise ConfigError(f"--out {args.out}: give --format torchscript or onnx (the suffix says neither)")
    E.check_format(fmt)
    if fmt == "onnx":
        E.need_extra("onnx", "onnxruntime")
    ckpt = load_checkpoint(args.checkpoint)
    out = Path(args.out) if args.out else Path(ckpt["path"]).with_name("model.onnx" if fmt == "onnx" else "model.pt")
    model = from_restored(restore(ckpt, "cpu"), args.trial, args.clamp, verbose=False)
    res = E.export(model, fmt, out)
    if args.json:
        print(json.dumps({**res, "trial": model.metadata["trial"], "dx": model.metadata["dx"]}, indent=2))
    else:
        print(choice(model.metadata))
        print(f"wrote {res['file']} ({fmt}, {res['bytes'] / 1024:.1f} kB; read back: {res['check']:.1e} relative to "
              f"the model) and {res['json']}")
    return 0


def main(argv=None, prog: str = "gbtorch export") -> int:
    """exit 0, or 2 with one line `error: ...` for a user error."""
    return guarded(lambda a: command(a, prog), argv)


if __name__ == "__main__":
    sys.exit(main())
