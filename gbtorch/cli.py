"""The front door: `gbtorch train ...`, `gbtorch eval ...`, `gbtorch info ...` (console script `gbtorch`, also
`python -m gbtorch`). `python train.py` and `gbtorch-eval` are the same commands under their old names."""
from __future__ import annotations

import sys

from . import eval as evaluation
from . import export_cli, info, serve, train_cli


def _sweep(argv, prog):
    from .sweep import main  # imports Ray only when a sweep runs

    return main(argv, prog=prog)


COMMANDS = {
    "train": ("train an inverse model by online goal babbling (preset, URDF or robot name)", train_cli.main),
    "eval": ("evaluate a checkpoint on its goals or held-out ones", evaluation.main),
    "info": ("what gbtorch sees of a robot: links, joints, home, reach, auto goals", info.main),
    "export": ("one trial of a run as a TorchScript or ONNX file that runs without gbtorch", export_cli.main),
    "sweep": ("a parameter study as a Ray Tune experiment, locally or on a cluster (gbtorch-sweep)", _sweep),
    "serve": ("serve a preset's plant to remote training over ZeroMQ (a robot server; fault injection)", serve.main),
}


def usage() -> str:
    lines = [f"usage: gbtorch {{{','.join(COMMANDS)}}} ...", ""]
    lines += [f"  {name:<6} {what}" for name, (what, _) in COMMANDS.items()]
    return "\n".join(lines + ["", "gbtorch COMMAND --help for its flags"])


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    if argv[0] not in COMMANDS:
        print(f"error: unknown command {argv[0]!r}; use one of {', '.join(COMMANDS)} (gbtorch --help)", file=sys.stderr)
        return 2
    return COMMANDS[argv[0]][1](argv[1:], prog=f"gbtorch {argv[0]}")


if __name__ == "__main__":
    sys.exit(main())
