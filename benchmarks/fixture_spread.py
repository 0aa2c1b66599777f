"""How far the stored fixtures move under other CPU kernels (issue 21): each fixture's command rerun under every
ATen kernel set this CPU offers (ATEN_CPU_CAPABILITY) and MKL code path (MKL_CBWR), with the largest relative
deviation from the stored file per fixture and configuration. tests/fixture_compare.RTOL is set from the table.

    python benchmarks/fixture_spread.py            # every fixture: about 15 minutes on 2 cores
    python benchmarks/fixture_spread.py float64/planar5_metrics.csv planar5_checkpoint.pt   # only these
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import fixture_compare as fc  # noqa: E402

MKL = (None, "COMPATIBLE", "AVX2")


def capabilities() -> list[str]:
    """The ATen kernel sets this CPU runs: default always, avx2 / avx512 where the CPU has them."""
    import torch

    best = torch.backends.cpu.get_cpu_capability().lower()
    order = ["default", "avx2", "avx512"]
    return order[: order.index(best) + 1] if best in order else ["default"]


def run(argv, env, cwd=ROOT) -> str:
    p = subprocess.run([sys.executable, *argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(p.stderr)
    return p.stdout


def spread(env, only=()) -> dict:
    """{fixture: largest relative deviation} for one kernel configuration (only: these fixtures)."""
    out = {}
    pick = lambda cases: {k: v for k, v in cases.items() if not only or k in only}  # noqa: E731
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in pick(fc.TRAIN).items():
            d = Path(tmp) / name
            run(["train.py", *args, "--quiet", "--no-plots", "--out", str(d)], env)
            out[name] = fc.largest_deviation(fc.rows((d / "metrics.csv").read_text()), fc.rows(fc.fixture(name).read_text()))
        for name, (ckpt, movements) in pick(fc.RESUME).items():
            d = Path(tmp) / f"resume_{name}"
            d.mkdir()
            shutil.copy(fc.FIX / ckpt, d / "checkpoint.pt")
            run(["train.py", "--resume", str(d / "checkpoint.pt"), "--movements", str(movements), "--quiet", "--no-plots"], env)
            out[name] = fc.largest_deviation(fc.rows((d / "metrics.csv").read_text()), fc.rows(fc.fixture(name).read_text()),
                                             whole=False)
        for ckpt, metrics in pick(fc.EVAL).items():
            got = [fc.eval_row(json.loads(run(["-m", "gbtorch", "eval", str(fc.FIX / ckpt), "--json"], env)))]
            out[f"eval {ckpt}"] = fc.largest_deviation(got, fc.last_row(metrics, got[0]))
    return out


def main(only=()):
    configs = [(cap, mkl) for cap in capabilities() for mkl in MKL]
    table, names = {}, None
    for cap, mkl in configs:
        env = {**os.environ, "ATEN_CPU_CAPABILITY": cap, "OMP_NUM_THREADS": "1"}
        env.pop("MKL_CBWR", None)
        if mkl:
            env["MKL_CBWR"] = mkl
        table[(cap, mkl)] = spread(env, only)
        names = list(table[(cap, mkl)])
        print(f"  {cap} / MKL_CBWR={mkl or 'unset'}: " + ", ".join(f"{v:.1e}" for v in table[(cap, mkl)].values()),
              file=sys.stderr, flush=True)
    print("| fixture | " + " | ".join(f"{c} / {m or 'unset'}" for c, m in configs) + " | largest | RTOL |")
    print("|---|" + "---|" * (len(configs) + 2))
    for name in names:
        vals = [table[c][name] for c in configs]
        key = name.split(" ")[0] if not name.startswith("eval") else "eval"
        print(f"| {name} | " + " | ".join(f"{v:.1e}" for v in vals) + f" | {max(vals):.1e} | {fc.RTOL[key]:.0e} |")


if __name__ == "__main__":
    main(sys.argv[1:])
