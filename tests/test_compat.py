"""Behaviour pinned across redesigns: files written by main at 5fd1412 (tests/fixtures/main_5fd1412/).

metrics.csv of two short runs must stay byte-identical, and checkpoints written by that main must
load and resume to the same rows as an uninterrupted run made then.
"""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "tests" / "fixtures" / "main_5fd1412"


def _train(*args, cwd=ROOT):
    p = subprocess.run([sys.executable, "train.py", *args, "--quiet", "--no-plots"], cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return p


@pytest.mark.parametrize("args,ref", [
    # the presets as they were at 5fd1412, with the LLM rule of then ("local"; the run default is now "blend",
    # and robots/bha.toml has changed its LLM radius): this pins the code, not the presets
    (["tests/fixtures/main_5fd1412/planar5.toml", "--trials", "4", "--movements", "50", "--seed", "1"],
     "planar5_metrics.csv"),
    (["tests/fixtures/main_5fd1412/bha.toml", "--trials", "2", "--movements", "20"], "bha_metrics.csv"),
])
def test_metrics_byte_identical_to_main_5fd1412(tmp_path, args, ref):
    _train(*args, "--out", str(tmp_path))
    assert (tmp_path / "metrics.csv").read_bytes() == (FIX / ref).read_bytes()


@pytest.mark.parametrize("ckpt,movements,ref", [
    ("planar5_checkpoint.pt", 60, "planar5_metrics_60.csv"),
    ("bha_checkpoint.pt", 30, "bha_metrics_30.csv"),
    ("mlp_checkpoint.pt", 30, "mlp_metrics_30.csv"),
])
def test_old_checkpoint_resumes_to_the_uninterrupted_rows(tmp_path, ckpt, movements, ref):
    shutil.copy(FIX / ckpt, tmp_path / "checkpoint.pt")
    _train("--resume", str(tmp_path / "checkpoint.pt"), "--movements", str(movements))
    got = (tmp_path / "metrics.csv").read_text().splitlines()
    want = (FIX / ref).read_text().splitlines()
    # the resumed file also holds the row written where the old run ended; every uninterrupted row is there
    assert got[-1] == want[-1] and set(want) <= set(got)
