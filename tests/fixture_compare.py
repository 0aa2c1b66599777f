"""Comparing numbers against files written on another machine: within a measured tolerance, never by bytes.

Other CPUs (AVX2, AVX-512, scalar kernels, other MKL code paths) round float32 differently, and a learning run
compounds that. `benchmarks/fixture_spread.py` reruns every fixture's command under each kernel set and MKL
path this machine offers and prints the largest relative deviation per fixture; `RTOL` below is 10x or more
of the largest one seen there (issue 21), and still far below what any behaviour change moves (the mutants in
the README's "Numbers on another machine" section all fail these comparisons).
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

FIXTURES = Path(__file__).resolve().parent / "fixtures"
FIX = FIXTURES / "main_5fd1412"      # written by main at 5fd1412 (float32)

# the fixtures' commands: train.py arguments -> metrics.csv, a checkpoint resumed to N movements -> the rows an
# uninterrupted run wrote then, and a checkpoint evaluated -> its last row
TRAIN = {
    # the presets as they were at 5fd1412, with the LLM rule of then ("local"; the run default is now "blend",
    # and robots/bha.toml has changed its LLM radius): this pins the code, not the presets
    "planar5_metrics.csv": [str(FIX / "planar5.toml"), "--trials", "4", "--movements", "50", "--seed", "1"],
    "bha_metrics.csv": [str(FIX / "bha.toml"), "--trials", "2", "--movements", "20"],
    # float32 spreads to 1e-4 over CPUs in these runs; float64 pins the same code about 10^6 times tighter
    "float64/planar5_metrics.csv": [str(FIX / "planar5.toml"), "--trials", "4", "--movements", "50", "--seed", "1",
                                    "--dtype", "float64"],
    "float64/bha_metrics.csv": [str(FIX / "bha.toml"), "--trials", "2", "--movements", "20", "--dtype", "float64"],
}
RESUME = {"planar5_metrics_60.csv": ("planar5_checkpoint.pt", 60), "bha_metrics_30.csv": ("bha_checkpoint.pt", 30),
          "mlp_metrics_30.csv": ("mlp_checkpoint.pt", 30)}
EVAL = {"planar5_checkpoint.pt": "planar5_metrics.csv", "bha_checkpoint.pt": "bha_metrics.csv"}

# the largest relative deviation measured per fixture (benchmarks/fixture_spread.py, 2026-12-19) times >= 10
RTOL = {
    "planar5_metrics.csv": 3e-4,              # largest seen 2.4e-5 (default kernels)
    "bha_metrics.csv": 2e-3,                  # 1.2e-4 (avx2, MKL_CBWR unset)
    "float64/planar5_metrics.csv": 1e-12,     # 5.2e-14
    "float64/bha_metrics.csv": 1e-10,         # 9.5e-12
    "planar5_metrics_60.csv": 1e-5,           # 5.7e-7
    "bha_metrics_30.csv": 1e-5,               # 8.2e-7
    "mlp_metrics_30.csv": 6e-5,               # 5.9e-6 (default kernels, MKL_CBWR=COMPATIBLE)
    "eval": 2e-6,                             # 1.1e-7
}
ATOL = 1e-9   # metres: for values that are exactly 0 in the fixture (home_median at movement 0)


def fixture(name: str) -> Path:
    """A fixture file by its key: a bare name in main_5fd1412/, or a path under tests/fixtures/ (float64/: the
    two training runs in float64, written by main on 2026-12-19 with the same code)."""
    return FIXTURES / name if "/" in name else FIX / name


def rows(text: str) -> list[dict]:
    """metrics.csv text -> its rows as {column: float} (movement as a number too)."""
    return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(io.StringIO(text))]


def deviation(got: float, want: float) -> float:
    """|got - want| relative to |want| (absolute where want is 0)."""
    return abs(got - want) / abs(want) if want else abs(got - want)


def _matched(got: list[dict], want: list[dict], whole: bool) -> list[tuple[dict, dict]] | None:
    """Pairs (got row, fixture row) by movement, or None when the tables are not the same run's: a fixture
    movement missing, a different last movement, or (whole) a different number of rows. A resumed file may hold
    an extra row where the old run stopped, so `whole=False` matches each fixture row to got's row of the same
    movement (the last such)."""
    by_movement = {g["movement"]: g for g in got}
    if (whole and len(got) != len(want)) or not got or got[-1]["movement"] != want[-1]["movement"]:
        return None
    if any(w["movement"] not in by_movement or by_movement[w["movement"]].keys() != w.keys() for w in want):
        return None
    return [(by_movement[w["movement"]], w) for w in want]


def largest_deviation(got: list[dict], want: list[dict], whole: bool = True) -> float:
    """The largest deviation() over every cell of the fixture; inf when the tables are not the same run's."""
    pairs = _matched(got, want, whole)
    if pairs is None:
        return math.inf
    return max((deviation(g[k], w[k]) for g, w in pairs for k in w), default=0.0)


def assert_rows_close(got: list[dict], want: list[dict], rtol: float, what: str = "", whole: bool = True):
    """Every fixture cell matched within rtol (relative; ATOL where the fixture holds 0) by got's row of the
    same movement; whole: the same rows, else got may hold extra rows (see _matched)."""
    pairs = _matched(got, want, whole)
    assert pairs is not None, f"{what}: movements {[g['movement'] for g in got]}, fixture {[w['movement'] for w in want]}"
    for g, w in pairs:
        for k in w:
            tol = rtol * abs(w[k]) if w[k] else ATOL
            assert abs(g[k] - w[k]) <= tol, (f"{what}: movement {int(w['movement'])} {k} = {g[k]!r}, fixture {w[k]!r} "
                                             f"(relative {deviation(g[k], w[k]):.2e} > {rtol:.0e})")


def eval_row(res: dict) -> dict:
    """`gbtorch eval CKPT --json` as the metrics.csv columns it reproduces (movement, dx_median, dx_q90 and
    home_median: metrics.csv's is torch's lower median over trials, eval's "median" the interpolated one)."""
    home = sorted(res["home"]["per_trial"])
    return {"movement": float(res["movements"]), "dx_median": res["dx"]["median"], "dx_q90": res["dx"]["q90"],
            "home_median": float(home[(len(home) - 1) // 2])}


def last_row(name: str, keys) -> list[dict]:
    """The fixture's last row, restricted to keys (what eval_row gives)."""
    row = rows((FIX / name).read_text())[-1]
    return [{k: row[k] for k in keys}]
