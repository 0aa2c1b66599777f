"""Export sizes and per-goal inference time (issue 23): for each learner, a short run is trained and saved, its best
trial taken out (gbtorch.inverse_model) and exported (gbtorch.export) as TorchScript and ONNX; then, in the same
process, one thread, in interleaved blocks, the time per goal of a call on N = 1 and N = 1000 goals (half in the training goals' box,
half outside) of: the checkpoint's learner (all B trials at once, as gbtorch evaluates), the plain module
(inverse_model, eager), the TorchScript file (torch.jit.load) and the ONNX file (onnxruntime). Median over repeats.

    python benchmarks/export.py                          # planar5 llm / poly / mlp and the BHA preset, 5 trials
    python benchmarks/export.py --movements 100 --repeats 50
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gbtorch import config as C  # noqa: E402
from gbtorch import export as E  # noqa: E402
from gbtorch.checkpoint import restore, save_checkpoint  # noqa: E402
from gbtorch.inverse import inverse_model  # noqa: E402
from gbtorch.spec.build import build  # noqa: E402

CASES = {   # name: (preset, [learner] section or None for the preset's, movements scale)
    "llm": ("planar5.toml", {"type": "llm", "radius": 0.1}, 1.0),
    "poly": ("planar5.toml", {"type": "poly"}, 1.0),
    "mlp": ("planar5.toml", {"type": "mlp"}, 0.34),
    "bha (llm, psi)": ("bha.toml", None, 1.0),
}


def median_times(calls: dict, x, repeats: int, rounds: int = 5) -> dict:
    """Median seconds per call of each callable on x: `rounds` rounds, in each a block of repeats / rounds calls of
    every callable in turn (warm within a block, as a controller calling one model; a load change hits all)."""
    for fn in calls.values():
        for _ in range(10):         # TorchScript's profiling executor specialises on the first calls of a shape
            fn(x)
    ts = {k: [] for k in calls}
    for _ in range(rounds):
        for k, fn in calls.items():
            for _ in range(max(1, repeats // rounds)):
                t0 = time.perf_counter()
                fn(x)
                ts[k].append(time.perf_counter() - t0)
    return {k: sorted(v)[len(v) // 2] for k, v in ts.items()}


def goals_for(r, n: int) -> torch.Tensor:
    lo, hi = r.goals.min(0).values, r.goals.max(0).values
    u = torch.rand(n, r.goals.shape[1], generator=torch.Generator().manual_seed(0))
    inside = torch.arange(n)[:, None] < max(1, n // 2)
    return torch.where(inside, lo + (hi - lo) * u, lo - (hi - lo) + 3 * (hi - lo) * u).to(r.goals.dtype)


def size_of(model) -> str:
    core = model.core.inner if hasattr(model.core, "inner") else model.core
    if hasattr(core, "P"):
        return f"{core.P.shape[1]} units"
    return f"{sum(t.numel() for t in (*core.parameters(), *core.buffers()))} numbers"


def one(name, preset, learner, movements, trials, repeats, tmp: Path) -> dict:
    import onnxruntime as ort

    cfg = C.load_preset(ROOT / "robots" / preset)
    cfg = {**cfg, "run": {**cfg["run"], "trials": trials}, **({"learner": learner} if learner else {})}
    run = build(cfg)
    run.loop.run_movements(movements)
    ckpt = save_checkpoint(tmp / f"{name[:4]}.pt", run.loop, cfg)
    model = inverse_model(ckpt, "best", verbose=False)
    files = {fmt: Path(E.export(model, fmt, tmp / f"{name[:4]}.{'onnx' if fmt == 'onnx' else 'ts'}")["file"])
             for fmt in E.FORMATS}
    r = restore(ckpt, "cpu")
    with torch.no_grad():
        ts = torch.jit.load(str(files["torchscript"]))
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(files["onnx"]), opts, providers=["CPUExecutionProvider"])
    calls = {
        "checkpoint": lambda g: r.learner(g.expand(r.learner.trials, -1, -1)),
        "module": model,
        "torchscript": ts,
        "onnx": lambda g: sess.run(None, {"goals": g.numpy()}),
    }
    row = {"learner": name, "size": size_of(model), "trials": trials, "ckpt_kB": ckpt.stat().st_size / 1024,
           "meta_kB": len(json.dumps(model.metadata)) / 1024,
           **{f"{fmt}_kB": f.stat().st_size / 1024 for fmt, f in files.items()}}
    with torch.no_grad():
        for n in (1, 1000):
            g = goals_for(r, n)
            for what, t in median_times(calls, g, repeats if n == 1 else max(5, repeats // 10)).items():
                row[f"{what}@{n}"] = 1e6 * t / n
    return row


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--movements", type=int, default=300, help="for llm, poly and the BHA; mlp trains a third of it")
    ap.add_argument("--repeats", type=int, default=300, help="calls timed at N = 1 (a tenth at N = 1000)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, (preset, learner, scale) in CASES.items():
            rows.append(one(name, preset, learner, max(1, int(args.movements * scale)), args.trials, args.repeats,
                            Path(tmp)))
    print(f"torch {torch.__version__}, one thread; sizes in kB (the metadata, inside each file, in brackets); "
          f"time per goal in microseconds; checkpoint = the learner with all {args.trials} trials")
    print("| learner | model | checkpoint kB | TorchScript kB | ONNX kB | N = 1: checkpoint / module / TorchScript / "
          "ONNX | N = 1000: checkpoint / module / TorchScript / ONNX |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        t = [" / ".join(f"{r[f'{w}@{n}']:.1f}" for w in ("checkpoint", "module", "torchscript", "onnx"))
             for n in (1, 1000)]
        print(f"| {r['learner']} | {r['size']} | {r['ckpt_kB']:.0f} | {r['torchscript_kB']:.1f} ({r['meta_kB']:.1f}) "
              f"| {r['onnx_kB']:.1f} ({r['meta_kB']:.1f}) | {t[0]} | {t[1]} |")


if __name__ == "__main__":
    main()
